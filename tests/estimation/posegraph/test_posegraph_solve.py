"""Pose-graph solvers: batch optimisers and iSAM2, the iteration hook, robust kernels and GNC."""

from __future__ import annotations

import numpy as np
import pytest
from posegraph_sim import loop_graph, se2

from calgraph import datasets
from calgraph.estimation.posegraph import (
    ate,
    solve_posegraph,
)

# ----------------------------------------------------------------------------- objective and solvers


def test_batch_optimizers_and_isam2_agree():
    g = datasets.load("w100")
    costs = {m: solve_posegraph(g, optimizer=m, init="odometry").final_cost for m in ("lm", "gn", "dogleg", "isam2")}
    for m in ("gn", "dogleg"):
        assert costs[m] == pytest.approx(costs["lm"], rel=1e-9)
    assert costs["isam2"] == pytest.approx(costs["lm"], rel=1e-6)


def test_per_iteration_hook_sees_decreasing_costs():
    seen = []
    sol = solve_posegraph(datasets.load("pose3example-grid"), init="odometry", on_iteration=lambda *a: seen.append(a))
    assert len(seen) == sol.iterations and seen[-1][2] == pytest.approx(sol.final_cost + 0.0, rel=1e-9, abs=1e-12)
    assert all(after <= before + 1e-9 for _, before, after in seen)


# ----------------------------------------------------------------------------- robust kernels and GNC


def test_gnc_flags_planted_wrong_loop_closures():
    g, truth = loop_graph(1)
    rng = np.random.default_rng(5)
    n_true = len(g.edges)
    planted = []
    while len(planted) < 6:
        a, b = sorted(int(x) for x in rng.choice(60, 2, replace=False))
        if b - a < 5:
            continue
        planted.append(len(g.edges))
        g.add_edge(a, b, se2(*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi)), g.edges[0].information)
    sol = solve_posegraph(g, init="odometry", robust="gnc")
    flagged = set(np.flatnonzero(~sol.inliers).tolist())
    assert flagged == set(planted)
    assert sol.inliers[:n_true].all()
    err = ate(sol.poses, truth, align="se3")
    assert err.rmse < 0.1


def test_huber_limits_the_pull_of_a_wrong_closure():
    g, truth = loop_graph(2)
    g.add_edge(5, 50, se2(3.0, -2.0, 1.0), g.edges[0].information)
    plain = ate(solve_posegraph(g, init="odometry").poses, truth).rmse
    for kernel in ("huber", "cauchy"):
        robust = ate(solve_posegraph(g, init="odometry", robust=kernel).poses, truth).rmse
        assert robust < 0.2 * plain, kernel
    # Geman-McClure is non-convex: from odometry it stops in a local minimum, still better than least squares
    assert ate(solve_posegraph(g, init="odometry", robust="gemanmcclure").poses, truth).rmse < plain
