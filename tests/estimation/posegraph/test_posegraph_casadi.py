"""The CasADi/IPOPT re-solve agrees with gtsam from the same start."""

from __future__ import annotations

import numpy as np
import pytest

from calgraph import datasets
from calgraph.datasets.posegraph_io import read_g2o
from calgraph.estimation.posegraph import (
    solve_posegraph,
    solve_posegraph_casadi,
)

# ----------------------------------------------------------------------------- objective and solvers


@pytest.mark.parametrize("name", ["pose2example", "pose3example", "noisyToyGraph"])
def test_gtsam_optimum_equals_casadi_from_the_same_start(name):
    g = datasets.load(name)
    sol = solve_posegraph(g, init="file")
    cs = solve_posegraph_casadi(g, sol.initial)
    assert sol.final_cost == pytest.approx(cs.cost, rel=1e-9)
    for v in sol.poses:
        np.testing.assert_allclose(sol.poses[v][:3], cs.poses[v][:3], atol=1e-4)


@pytest.mark.slow
def test_gtsam_optimum_equals_casadi_on_tinygrid3d(shared_datasets):
    g = read_g2o(shared_datasets / "posegraph" / "tinyGrid3D.g2o")
    sol = solve_posegraph(g, init="file")
    cs = solve_posegraph_casadi(g, sol.initial)
    assert sol.final_cost == pytest.approx(cs.cost, rel=1e-9)
    for v in sol.poses:
        np.testing.assert_allclose(sol.poses[v][:3], cs.poses[v][:3], atol=1e-5)
