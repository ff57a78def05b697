"""Trajectory metrics (ATE, RPE) and marginal covariances."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from calgraph.estimation.posegraph import (
    PoseGraph,
    ate,
    marginal_covariances,
    pose_matrix,
    rpe,
    solve_posegraph,
)

# ----------------------------------------------------------------------------- metrics


def test_ate_is_zero_after_alignment_and_rpe_ignores_a_global_motion():
    rng = np.random.default_rng(3)
    gt = []
    for _ in range(20):
        q = rng.normal(size=4)
        gt.append(np.concatenate([rng.normal(size=3) * 5, q / np.linalg.norm(q)]))
    G = np.stack([pose_matrix(p) for p in gt])
    T = gtsam.Pose3(gtsam.Rot3.RzRyRx(0.3, -0.5, 1.0), [4, -2, 1]).matrix()
    E = np.einsum("ab,nbc->nac", T, G)
    assert ate(E, G, align="se3").rmse == pytest.approx(0, abs=1e-9)
    assert ate(E, G, align="none").rmse > 1
    assert rpe(E, G).rmse == pytest.approx(0, abs=1e-9)
    S = E.copy()
    S[:, :3, 3] *= 2.5
    assert ate(S, G, align="sim3").rmse == pytest.approx(0, abs=1e-9)
    assert ate(S, G, align="se3").rmse > 0.1
    # a known error on one pose: RPE sees it in the two relative motions around it
    P = G.copy()
    P[7, :3, 3] += P[7, :3, :3] @ np.array([0.3, 0, 0])
    r = rpe(P, G)
    assert r.max == pytest.approx(0.3, rel=1e-9) and r.rmse == pytest.approx(0.3 * np.sqrt(2 / 19), rel=1e-9)


def test_marginal_of_a_chain_is_the_sum_of_covariances():
    info = np.diag([100.0, 400.0, 2500.0])
    g = PoseGraph(dim=2, poses={0: np.zeros(3), 1: np.array([1.0, 0, 0])})
    g.add_edge(0, 1, [1.0, 0, 0], info)
    sol = solve_posegraph(g)
    cov = marginal_covariances(sol.problem.graph, sol.values, [1])[1]
    # pose 0 is pinned by the gauge prior (sigma 1e-6), so pose 1 carries the edge's covariance
    np.testing.assert_allclose(cov, np.linalg.inv(info), rtol=1e-6, atol=1e-10)
