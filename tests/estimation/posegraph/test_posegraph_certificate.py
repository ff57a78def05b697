"""SE-Sync weights, cost and the certificate of global optimality."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from calgraph import datasets
from calgraph.datasets.posegraph_io import read_g2o
from calgraph.estimation.posegraph import (
    PoseGraph,
    build_graph,
    certify,
    pose_from_matrix,
    pose_matrix,
    poses_to_values,
    sesync_cost,
    sesync_weights,
    solve_posegraph,
)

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


def _perturbed(g: PoseGraph, poses: dict, eps: float, seed: int) -> dict:
    """The rotations of ``poses`` times exp of a seeded random eps-sized rotation each, translations refit
    (exactly optimal for those rotations: the duality gap ``tr(X S X^T)`` is then ~0)."""
    from calgraph.estimation.geometry import so3_exp_batch
    from calgraph.estimation.posegraph import rotations_translations, translations_given_rotations

    ids = sorted(poses)
    R, _ = rotations_translations(g.dim, np.stack([poses[v] for v in ids]))
    rng = np.random.default_rng(seed)
    if g.dim == 2:
        th = rng.normal(size=len(ids)) * eps
        E = np.stack([np.stack([np.cos(th), -np.sin(th)], -1), np.stack([np.sin(th), np.cos(th)], -1)], -2)
    else:
        E = so3_exp_batch(rng.normal(size=(len(ids), 3)) * eps)
    return translations_given_rotations(g, {v: R[k] @ E[k] for k, v in enumerate(ids)})


@pytest.mark.parametrize("seed", range(4))
def test_a_perturbed_optimum_that_passes_the_eigenvalue_and_gap_tests_is_not_certified(seed):
    """The certificate gates on stationarity: a perturbed optimum (0.001 rad, translations refit) has no
    eigenvalue of S below -delta and a duality gap of ~0, but it is not a critical point, and its cost is
    higher than the certified optimum's (by more than 1e-4 relative; Newton from it returns to the optimum)."""
    g = datasets.load("pose3example-grid")
    sol = solve_posegraph(g, init="chordal", weights="sesync", optimizer="newton")
    opt = certify(g, sol.poses)
    assert opt.certified is True and opt.stationarity <= 1e-10
    bad = _perturbed(g, sol.poses, 1e-3, seed)
    cert = certify(g, bad)
    assert cert.negative_eigenvalues == 0 and cert.duality_gap <= 1e-6 * cert.sesync_cost  # would pass without it
    assert cert.certified is False and "not a critical point" in cert.reason
    assert cert.stationarity > 1e-5
    assert sesync_cost(g, bad) > opt.sesync_cost * (1 + 1e-4)
    back = solve_posegraph(g, initial=bad, weights="sesync", optimizer="newton")
    assert back.final_cost == pytest.approx(opt.sesync_cost, rel=1e-10) and certify(g, back.poses).certified is True


def test_a_2d_perturbed_optimum_at_nearly_three_times_the_cost_is_not_certified(shared_datasets):
    """MIT (2-D): a 0.01 rad perturbation with refit translations costs 2.8 times the optimum, yet S has no
    eigenvalue below -delta (delta = 1e-6 max(diag M) is large there) and the gap is ~0: it was certified."""
    g = read_g2o(shared_datasets / "posegraph" / "MIT.g2o")
    sol = solve_posegraph(g, init="chordal", weights="sesync", optimizer="newton")
    bad = _perturbed(g, sol.poses, 1e-2, 0)
    cert = certify(g, bad)
    assert sesync_cost(g, bad) > 2.5 * sol.final_cost
    assert cert.negative_eigenvalues == 0 and abs(cert.duality_gap) <= 1e-6 * cert.sesync_cost
    assert cert.certified is False and "not a critical point" in cert.reason


def test_published_optimum_and_certificate_on_csail(shared_datasets):
    g = read_g2o(shared_datasets / "posegraph" / "CSAIL.g2o")
    sol = solve_posegraph(g, init="chordal", weights="sesync")
    assert float(f"{sol.final_cost:.4g}") == 31.70  # SE-Sync (Rosen et al. 2019), Table 1
    assert certify(g, sol.poses).certified is True


def test_certificate_on_a_zero_cost_graph_and_matrix_edges():
    # a single edge: the optimum has f = 0 exactly; the gap test must not divide by zero
    g = PoseGraph(dim=3)
    g.add_edge(0, 1, gtsam.Pose3(gtsam.Rot3.RzRyRx(0.2, 0.1, -0.3), [1, 2, 3]).matrix(), np.eye(6) * 50)
    sol = solve_posegraph(g, init="odometry", weights="sesync")
    assert sol.final_cost == pytest.approx(0, abs=1e-20)
    assert certify(g, sol.poses).certified is True


def test_an_lm_point_short_of_stationarity_is_polished_by_newton_and_then_certified():
    """LM stopped after 2 iterations: S has no eigenvalue below -delta but the point is not critical, so it is
    not certified; Newton steps from it reach the optimum of a full LM run (certified) and keep the start."""
    from calgraph.estimation.posegraph import polish_and_certify

    g = datasets.load("pose3example-grid")
    short = solve_posegraph(g, init="chordal", weights="sesync", optimizer="lm", max_iterations=2)
    cert = certify(g, short.poses)
    assert cert.certified is False and cert.negative_eigenvalues == 0 and "not a critical point" in cert.reason
    sol, cert2 = polish_and_certify(g, short, cert)
    full = solve_posegraph(g, init="chordal", weights="sesync", optimizer="lm")
    assert cert2.certified is True and sol.optimizer == "lm+newton"
    assert sol.final_cost == pytest.approx(full.final_cost, rel=1e-10) and sol.final_cost < short.final_cost
    assert sol.init_method == "chordal" and sol.initial_cost == short.initial_cost
    assert sol.iterations > short.iterations and sol.costs[: len(short.costs)] == short.costs
    # nothing to polish: a certified point, or Newton's own answer
    assert polish_and_certify(g, sol, cert2)[0] is sol


def test_the_job_polishes_a_short_lm_run_instead_of_restarting_from_shonan():
    from calgraph.estimation.jobs.posegraph import posegraph

    logs: list[str] = []
    r = posegraph(dataset="pose3example-grid", optimizer="lm", certify=True, max_iterations=2, log=logs.append)
    assert r["certified"] is True and r["optimizer"] == "lm+newton" and r["init"] == "chordal"
    assert any("polishing with Riemannian Newton" in m for m in logs) and not any("Shonan" in m for m in logs)
    assert r["final_cost"] == r["sesync_cost"] == pytest.approx(86.96096952572, rel=1e-11)
