"""Pose-graph optimisation, initialisation, robust kernels/GNC, SE-Sync cost and certificate, metrics."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from calgraph import datasets
from calgraph.datasets.posegraph_io import PoseGraph, pose_from_matrix, pose_matrix, read_g2o
from calgraph.estimation.certify import certify, sesync_cost, sesync_weights
from calgraph.estimation.metrics import ate, marginal_covariances, rpe
from calgraph.estimation.posegraph import (
    build_graph,
    initial_estimate,
    poses_to_values,
    solve_and_certify,
    solve_posegraph,
)
from calgraph.estimation.posegraph_casadi import solve_posegraph_casadi


def _se2(x: float, y: float, th: float) -> np.ndarray:
    return np.array([x, y, th])


def _loop_graph(seed: int, n: int = 60, sigma_t: float = 0.02, sigma_r: float = 0.01) -> tuple[PoseGraph, dict]:
    """A 2-D robot driving a square-ish loop twice: odometry plus true loop closures, seeded noise."""
    rng = np.random.default_rng(seed)
    truth = {}
    T = np.eye(3)
    for v in range(n):
        truth[v] = pose_from_matrix(T)
        step = pose_matrix(_se2(1.0, 0.0, (np.pi / 2) if (v % 10) == 9 else 0.0))
        T = T @ step
    info = np.diag([1 / sigma_t**2, 1 / sigma_t**2, 1 / sigma_r**2])
    g = PoseGraph(dim=2)

    def noisy(a: int, b: int) -> np.ndarray:
        Z = pose_from_matrix(np.linalg.inv(pose_matrix(truth[a])) @ pose_matrix(truth[b]))
        return Z + rng.normal(size=3) * [sigma_t, sigma_t, sigma_r]

    for v in range(n - 1):
        g.add_edge(v, v + 1, noisy(v, v + 1), info)
    for v in range(40, n):  # second lap revisits the first
        g.add_edge(v - 40, v, noisy(v - 40, v), info)
    return g, truth


# ----------------------------------------------------------------------------- objective and solvers


@pytest.mark.parametrize("name", ["pose2example", "pose3example", "noisyToyGraph"])
def test_gtsam_optimum_equals_casadi_from_the_same_start(name):
    g = datasets.load(name)
    sol = solve_posegraph(g, init="file")
    cs = solve_posegraph_casadi(g, sol.initial)
    assert sol.final_cost == pytest.approx(cs.cost, rel=1e-9)
    for v in sol.poses:
        np.testing.assert_allclose(sol.poses[v][:3], cs.poses[v][:3], atol=1e-4)


def test_3d_information_is_permuted_to_gtsams_rotation_first_tangent():
    # one edge with a coupled information matrix; cost by hand in the file's (translation, rotation) order
    rng = np.random.default_rng(4)
    A = rng.normal(size=(6, 6))
    info = A @ A.T + np.eye(6)
    Ti = pose_from_matrix(gtsam.Pose3(gtsam.Rot3.RzRyRx(0.1, -0.2, 0.3), [1, 2, 3]).matrix())
    Tj = pose_from_matrix(gtsam.Pose3(gtsam.Rot3.RzRyRx(0.3, 0.1, -0.1), [2, 1, 3]).matrix())
    Z = pose_from_matrix(gtsam.Pose3(gtsam.Rot3.RzRyRx(0.25, 0.2, -0.35), [0.5, -1, 0.2]).matrix())
    g = PoseGraph(dim=3, poses={0: Ti, 1: Tj})
    g.add_edge(0, 1, Z, info)
    prob = build_graph(g, g.poses)
    xi = gtsam.Pose3.Logmap(
        gtsam.Pose3(np.linalg.inv(pose_matrix(Z)) @ np.linalg.inv(pose_matrix(Ti)) @ pose_matrix(Tj))
    )
    r_file = np.concatenate([xi[3:], xi[:3]])  # translation first
    assert prob.edge_graph.error(poses_to_values(3, g.poses)) == pytest.approx(0.5 * r_file @ info @ r_file, rel=1e-12)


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


# ----------------------------------------------------------------------------- initialisation


def test_odometry_and_chordal_initialisation_are_exact_without_noise():
    g, truth = _loop_graph(0)
    for e in g.edges:  # replace the measurements by the exact ones
        object.__setattr__(
            e, "measurement", pose_from_matrix(np.linalg.inv(pose_matrix(truth[e.i])) @ pose_matrix(truth[e.j]))
        )
    for method in ("odometry", "chordal"):
        init, used = initial_estimate(g, method)
        assert used == method
        for v in truth:
            np.testing.assert_allclose(pose_matrix(init[v]), pose_matrix(truth[v]), atol=1e-7)


def test_chordal_falls_back_to_odometry_when_gtsam_throws(monkeypatch):
    g = datasets.load("pose3example")

    def boom(_graph):
        raise RuntimeError("InitializePose3: something")

    monkeypatch.setattr(gtsam.InitializePose3, "initialize", boom)
    init, used = initial_estimate(g, "chordal")
    assert used.startswith("odometry (chordal failed")
    assert set(init) == set(g.poses)


# ----------------------------------------------------------------------------- SE-Sync cost and certificate


def test_sesync_cost_in_gtsam_equals_the_closed_form():
    g = datasets.load("pose3example-grid")
    rng = np.random.default_rng(2)
    poses = {}
    for v, p in g.poses.items():
        q = p[3:] + rng.normal(size=4) * 0.1
        poses[v] = np.concatenate([p[:3] + rng.normal(size=3) * 0.2, q / np.linalg.norm(q)])
    prob = build_graph(g, poses, weights="sesync")
    assert prob.edge_graph.error(poses_to_values(3, poses)) == pytest.approx(sesync_cost(g, poses), rel=1e-12)
    tau, kappa = sesync_weights(g)
    info = g.edges[0].information
    assert tau[0] == pytest.approx(3 / np.trace(np.linalg.inv(info[:3, :3])))
    assert kappa[0] == pytest.approx(3 / (2 * np.trace(np.linalg.inv(info[3:, 3:]))))


def test_certificate_true_at_the_optimum_false_elsewhere():
    g = datasets.load("pose3example-grid")
    sol = solve_posegraph(g, init="chordal", weights="sesync")
    cert = certify(g, sol.poses)
    assert cert.certified is True
    assert cert.sesync_cost == pytest.approx(sol.final_cost, rel=1e-10)
    assert cert.duality_gap <= 1e-6 * cert.sesync_cost
    # a non-optimal candidate: one pose rotated by pi about z
    bad = dict(sol.poses)
    v = sorted(bad)[10]
    T = pose_matrix(bad[v])
    T[:3, :3] = T[:3, :3] @ np.diag([-1.0, -1.0, 1.0])
    bad[v] = pose_from_matrix(T)
    cert_bad = certify(g, bad)
    assert cert_bad.certified is False
    assert cert_bad.sesync_cost > cert.sesync_cost


def test_published_optimum_and_certificate_on_csail(shared_datasets):
    g = read_g2o(shared_datasets / "posegraph" / "CSAIL.g2o")
    sol = solve_posegraph(g, init="chordal", weights="sesync")
    assert float(f"{sol.final_cost:.4g}") == 31.70  # SE-Sync (Rosen et al. 2019), Table 1
    assert certify(g, sol.poses).certified is True


# ----------------------------------------------------------------------------- robust kernels and GNC


def test_gnc_flags_planted_wrong_loop_closures():
    g, truth = _loop_graph(1)
    rng = np.random.default_rng(5)
    n_true = len(g.edges)
    planted = []
    while len(planted) < 6:
        a, b = sorted(int(x) for x in rng.choice(60, 2, replace=False))
        if b - a < 5:
            continue
        planted.append(len(g.edges))
        g.add_edge(a, b, _se2(*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi)), g.edges[0].information)
    sol = solve_posegraph(g, init="odometry", robust="gnc")
    flagged = set(np.flatnonzero(~sol.inliers).tolist())
    assert flagged == set(planted)
    assert sol.inliers[:n_true].all()
    err = ate(sol.poses, truth, align="se3")
    assert err.rmse < 0.1


def test_huber_limits_the_pull_of_a_wrong_closure():
    g, truth = _loop_graph(2)
    g.add_edge(5, 50, _se2(3.0, -2.0, 1.0), g.edges[0].information)
    plain = ate(solve_posegraph(g, init="odometry").poses, truth).rmse
    for kernel in ("huber", "cauchy"):
        robust = ate(solve_posegraph(g, init="odometry", robust=kernel).poses, truth).rmse
        assert robust < 0.2 * plain, kernel
    # Geman-McClure is non-convex: from odometry it stops in a local minimum, still better than least squares
    assert ate(solve_posegraph(g, init="odometry", robust="gemanmcclure").poses, truth).rmse < plain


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


def test_certificate_on_a_zero_cost_graph_and_matrix_edges():
    # a single edge: the optimum has f = 0 exactly; the gap test must not divide by zero
    g = PoseGraph(dim=3)
    g.add_edge(0, 1, gtsam.Pose3(gtsam.Rot3.RzRyRx(0.2, 0.1, -0.3), [1, 2, 3]).matrix(), np.eye(6) * 50)
    sol = solve_posegraph(g, init="odometry", weights="sesync")
    assert sol.final_cost == pytest.approx(0, abs=1e-20)
    assert certify(g, sol.poses).certified is True


def test_shonan_initialisation_is_exact_without_noise_and_certifies():
    g, truth = _loop_graph(0)
    for e in g.edges:
        object.__setattr__(
            e, "measurement", pose_from_matrix(np.linalg.inv(pose_matrix(truth[e.i])) @ pose_matrix(truth[e.j]))
        )
    init, used = initial_estimate(g, "shonan")
    assert used == "shonan"
    for v in truth:  # Shonan's inner LM stops at ~1e-5 (an initialiser, refined by the solve)
        np.testing.assert_allclose(pose_matrix(init[v]), pose_matrix(truth[v]), atol=1e-3)
    sol, cert = solve_and_certify(datasets.load("pose3example-grid"), init="shonan")
    assert cert.certified is True and sol.init_method == "shonan"


def test_gtsam_optimum_equals_casadi_on_tinygrid3d(shared_datasets):
    g = read_g2o(shared_datasets / "posegraph" / "tinyGrid3D.g2o")
    sol = solve_posegraph(g, init="file")
    cs = solve_posegraph_casadi(g, sol.initial)
    assert sol.final_cost == pytest.approx(cs.cost, rel=1e-9)
    for v in sol.poses:
        np.testing.assert_allclose(sol.poses[v][:3], cs.poses[v][:3], atol=1e-5)
