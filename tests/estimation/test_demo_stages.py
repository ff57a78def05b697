"""Demo stages on inputs they cannot use: the project's own exception, naming what is missing."""

from __future__ import annotations

import numpy as np
import pytest

from calgraph.datasets.demo_world import DemoConfig, make_demo_world
from calgraph.estimation.demo import AreaMap, clustering_stage
from calgraph.estimation.errors import DegenerateError
from calgraph.estimation.state import SharedState


def _area(name: str, points: np.ndarray) -> AreaMap:
    n_views = 3
    cams = np.tile(np.eye(4), (n_views, 1, 1))
    cams[:, :3, 3] = [[-1.0, 0.0, 0.9], [0.0, -1.0, 0.9], [1.0, 0.0, 0.9]]
    return AreaMap(
        name,
        np.arange(n_views),
        cams,
        points,
        np.arange(len(points)) % n_views,
        np.eye(4),
        np.zeros(0),
        [],
    )


def test_clustering_without_any_object_is_a_degenerate_error_naming_the_area():
    world = make_demo_world(DemoConfig.small(seed=0))
    rng = np.random.default_rng(5)
    # stray range outliers scattered over a room, far too sparse to form the surface of any object
    scatter = rng.uniform([-2.0, -2.0, 0.1], [2.0, 2.0, 0.7], size=(1500, 3))
    with pytest.raises(DegenerateError, match="object map of area A cannot be determined: clustering found no object"):
        clustering_stage(world, [_area("A", scatter), _area("B", scatter)], SharedState())
