"""Pose-graph initialisation: odometry, chordal (and its fallback), Shonan."""

from __future__ import annotations

import gtsam
import numpy as np
from posegraph_sim import loop_graph

from calgraph import datasets
from calgraph.estimation.posegraph import (
    initial_estimate,
    pose_from_matrix,
    pose_matrix,
    solve_and_certify,
)

# ----------------------------------------------------------------------------- initialisation


def test_odometry_and_chordal_initialisation_are_exact_without_noise():
    g, truth = loop_graph(0)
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


def test_shonan_initialisation_is_exact_without_noise_and_certifies():
    g, truth = loop_graph(0)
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
