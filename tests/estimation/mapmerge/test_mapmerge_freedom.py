from dataclasses import replace

import numpy as np
import pytest

from calgraph.datasets.mapmerge_synth import make_scene
from calgraph.estimation import mapmerge as mm
from calgraph.estimation.errors import DegenerateError


def test_freedom_from_success_closed_form():
    g = np.array([0.1, 0.2, 0.4, 0.8, 1.6, 3.2])
    assert mm.freedom_from_success(g, [0, 1, 1, 1, 0, 1]) == ((0.2, 0.8), pytest.approx(4.0))
    assert mm.freedom_from_success(g, [0, 0, 0, 0, 0, 0]) == (None, 0.0)
    assert mm.freedom_from_success(g, [1, 1, 1, 1, 1, 1])[1] == pytest.approx(32.0)


@pytest.mark.parametrize("final", ["threshold", "gate"])
def test_sweep_equals_brute_force_sweep(final):
    p = make_scene(2, n_points=150)
    grid = np.geomspace(0.02, 3.0, 7)
    cfg = mm.MatchConfig(final=final, evaluation="gradual", threshold="variable")
    sw = mm.threshold_sweep(p.map_a, p.map_b, p.true_matches, cfg, eps_grid_m=grid)
    brute = []
    for eps in grid:
        try:
            m = mm.match_maps(p.map_a, p.map_b, replace(cfg, eps0_m=float(eps)))
            brute.append(mm.is_true_matching(m.matches, p.true_matches))
        except DegenerateError:
            brute.append(False)
    assert sw.success.tolist() == brute
    assert any(brute)
    assert (sw.threshold_range_m, sw.freedom) == mm.freedom_from_success(grid, brute)
