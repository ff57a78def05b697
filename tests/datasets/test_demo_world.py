"""The demo world's layout: every seed places what the configuration promises, objects never closer
than the jittered grid's bound, and a configuration that cannot be placed is refused up front."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calgraph.datasets.demo_world import DemoConfig, _place_objects, make_demo_world
from calgraph.estimation.errors import InputError


def test_every_seed_places_every_object_apart():
    seen_close = 0
    cfg = DemoConfig()
    for seed in range(2000):
        c, area = _place_objects(np.random.default_rng([seed, 8000]), cfg, cfg.split_x_m)
        assert np.bincount(area, minlength=3).tolist() == [
            cfg.objects_per_area,
            cfg.objects_per_area,
            cfg.objects_shared,
        ]
        d = np.linalg.norm(c[:, None, :2] - c[None, :, :2], axis=2) + np.diag(np.full(len(c), np.inf))
        # grid nodes 1.3 m apart, each object moved up to 0.15 m per axis: never closer than 1.0 m
        assert d.min() >= cfg.object_spacing_m - 2 * cfg.object_jitter_m - 1e-12
        seen_close += d.min() < 1.1  # ... and close neighbours do occur (the clustering must separate them)
        shared = c[area == 2]
        assert np.all(np.abs(shared[:, 0] - cfg.split_x_m) <= 0.8 + cfg.object_jitter_m)
    assert seen_close > 200


@pytest.mark.parametrize("small", [False, True])
def test_the_world_holds_the_promised_objects(small):
    for seed in range(5):
        cfg = DemoConfig.small(seed) if small else replace(DemoConfig(), seed=seed)
        w = make_demo_world(cfg)
        assert len(w.objects_center_m) == 2 * cfg.objects_per_area + cfg.objects_shared
        assert np.allclose(w.objects_center_m[:, 2], cfg.object_radius_m)  # standing on the floor


def test_a_layout_that_cannot_be_placed_is_refused_with_the_field_named():
    with pytest.raises(InputError, match="objects_shared must be 0..6") as e:
        make_demo_world(replace(DemoConfig(), objects_shared=7))
    assert e.value.field == "objects_shared"
    with pytest.raises(InputError, match="4 radii"):
        make_demo_world(replace(DemoConfig(), object_spacing_m=1.0))
    with pytest.raises(InputError, match="3 radii"):
        make_demo_world(replace(DemoConfig(), object_jitter_m=0.3))
