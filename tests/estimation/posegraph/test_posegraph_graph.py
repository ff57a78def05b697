"""The pose-graph model: edges built in memory, graph checks, model poses; a leaf module without gtsam."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import calgraph.estimation.posegraph as pg
from calgraph.estimation.errors import InputError
from calgraph.estimation.posegraph.graph import (
    PoseGraph,
    connected_components,
    odometry_edges,
    pose_from_matrix,
    pose_matrix,
    trajectory_positions,
    validate,
)


def test_graph_module_and_file_formats_import_without_gtsam():
    code = (
        "import sys\n"
        "import calgraph.estimation.posegraph, calgraph.estimation.posegraph.graph, calgraph.datasets.posegraph_io\n"
        "print(sorted(m for m in ('gtsam', 'casadi', 'rerun') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ), check=True)
    assert out.stdout.strip() == "[]"


def test_package_reexports_are_the_module_objects():
    from calgraph.estimation.posegraph import certificate, graph, metrics, solve

    assert pg.PoseGraph is graph.PoseGraph
    assert pg.solve_posegraph is solve.solve_posegraph
    assert pg.certify is certificate.certify  # the function, not a module of the same name
    assert pg.ate is metrics.ate
    for name in pg.__all__:
        assert getattr(pg, name) is not None, name
    with pytest.raises(AttributeError):
        _ = pg.no_such_name


def test_add_edge_accepts_a_matrix_and_validates():
    g = PoseGraph(dim=2)
    T = pose_matrix([1.0, 2.0, 0.5])
    e = g.add_edge(0, 1, T, np.eye(3))
    np.testing.assert_allclose(e.measurement, [1.0, 2.0, 0.5], atol=1e-15)
    assert g.vertex_ids() == [0, 1] and e.line == 0
    with pytest.raises(InputError, match="3 entries"):
        g.add_edge(0, 1, [1.0, 2.0], np.eye(3))
    with pytest.raises(InputError, match="3x3"):
        g.add_edge(0, 1, [1.0, 2.0, 0.0], np.eye(6))
    with pytest.raises(InputError, match="positive definite"):
        g.add_edge(0, 1, [1.0, 2.0, 0.0], np.diag([1.0, 1.0, 0.0]))
    with pytest.raises(InputError, match="non-finite"):
        g.add_edge(0, 1, [np.nan, 2.0, 0.0], np.eye(3))


def test_model_poses_round_trip_through_matrices():
    rng = np.random.default_rng(0)
    q = rng.normal(size=4)
    p3 = np.concatenate([rng.normal(size=3), q / np.linalg.norm(q)])
    T = pose_matrix(p3)
    assert T.shape == (4, 4)
    np.testing.assert_allclose(pose_matrix(pose_from_matrix(T)), T, atol=1e-12)
    p2 = np.array([0.3, -1.0, 2.0])
    np.testing.assert_allclose(pose_from_matrix(pose_matrix(p2)), p2, atol=1e-15)
    with pytest.raises(InputError):
        pose_matrix(np.zeros(4))


def test_components_validation_odometry_and_positions():
    assert connected_components([0, 1, 2, 3, 4], [(0, 1), (3, 4), (1, 2)]) == [[0, 1, 2], [3, 4]]
    g = PoseGraph(dim=2, poses={v: np.array([float(v), 0.0, 0.0]) for v in range(4)})
    g.add_edge(0, 1, [1.0, 0, 0], np.eye(3))
    g.add_edge(2, 3, [1.0, 0, 0], np.eye(3))
    with pytest.raises(InputError, match="disconnected: 2 components"):
        validate(g)
    validate(g, check_connected=False)
    g.add_edge(0, 2, [2.0, 0, 0], np.eye(3))
    validate(g)
    assert odometry_edges(g).tolist() == [True, True, False]
    P = trajectory_positions(g, g.poses)
    assert P.shape == (4, 3) and np.all(P[:, 2] == 0) and P[3, 0] == 3.0
    with pytest.raises(InputError, match="no edges"):
        validate(PoseGraph(dim=3))
