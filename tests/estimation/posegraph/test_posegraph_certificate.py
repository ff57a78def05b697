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
