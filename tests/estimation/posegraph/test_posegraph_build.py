"""The gtsam problem: the file objective's information in gtsam's tangent order."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from calgraph.estimation.posegraph import (
    PoseGraph,
    build_graph,
    pose_from_matrix,
    pose_matrix,
    poses_to_values,
)

# ----------------------------------------------------------------------------- objective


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
