"""Pose-graph initialisation: odometry, chordal (and its fallback), Shonan."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from posegraph_sim import loop_graph

from calgraph import datasets
from calgraph.estimation.posegraph import (
    PoseGraph,
    initial_estimate,
    pose_from_matrix,
    pose_matrix,
    solve_and_certify,
)
from calgraph.estimation.posegraph.init import init_fallback_warning


def _exact(g: PoseGraph, truth: dict) -> None:
    for e in g.edges:  # replace the measurements by the exact ones
        object.__setattr__(
            e, "measurement", pose_from_matrix(np.linalg.inv(pose_matrix(truth[e.i])) @ pose_matrix(truth[e.j]))
        )


def sparse_id_loop() -> tuple[PoseGraph, dict]:
    """The noise-free loop graph with ids 0, 3, 6, ...: no two ids are consecutive, which breaks LAGO."""
    g, truth = loop_graph(0)
    _exact(g, truth)
    h = PoseGraph(dim=2)
    for e in g.edges:
        h.add_edge(3 * e.i, 3 * e.j, e.measurement, e.information)
    return h, {3 * v: p for v, p in truth.items()}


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


def test_chordal_falls_back_to_shonan_then_odometry_when_gtsam_throws(monkeypatch):
    g = datasets.load("pose3example")

    def boom(*_args):
        raise RuntimeError("InitializePose3: something")

    monkeypatch.setattr(gtsam.InitializePose3, "initialize", boom)
    init, used = initial_estimate(g, "chordal")
    assert used == (
        "shonan (chordal failed: gtsam InitializePose3.initialize raised RuntimeError: InitializePose3: something)"
    )
    assert set(init) == set(g.poses)
    monkeypatch.setattr(gtsam, "ShonanAveraging3", boom)
    init, used = initial_estimate(g, "chordal")
    assert used.startswith("odometry (chordal failed: gtsam InitializePose3.initialize raised RuntimeError")
    assert "; shonan failed: gtsam ShonanAveraging3 raised RuntimeError" in used
    assert set(init) == set(g.poses)
    assert init_fallback_warning("chordal", used) == f"warning: --init chordal fell back to {used}"
    assert init_fallback_warning("chordal", "chordal") is None


def test_lago_fails_on_non_consecutive_ids_and_chordal_falls_back_to_shonan():
    g, truth = sparse_id_loop()
    # gtsam's own LAGO on this graph (prior on the first pose) throws std::out_of_range
    fg = gtsam.NonlinearFactorGraph()
    for e in g.edges:
        fg.add(gtsam.BetweenFactorPose2(e.i, e.j, gtsam.Pose2(*e.measurement), gtsam.noiseModel.Unit.Create(3)))
    fg.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(), gtsam.noiseModel.Unit.Create(3)))
    with pytest.raises(IndexError, match="map::at"):
        gtsam.lago.initialize(fg)
    init, used = initial_estimate(g, "chordal")
    assert used == "shonan (chordal failed: gtsam lago.initialize raised IndexError: map::at)"
    for v in truth:  # Shonan renumbers the ids itself, and is exact up to its inner LM's tolerance
        np.testing.assert_allclose(pose_matrix(init[v]), pose_matrix(truth[v]), atol=1e-3)


def test_shonan_failure_falls_back_to_exact_odometry(monkeypatch):
    g, truth = sparse_id_loop()

    def boom(*_args):
        raise ValueError("no")

    monkeypatch.setattr(gtsam, "ShonanAveraging2", boom)
    init, used = initial_estimate(g, "chordal")
    assert used == (
        "odometry (chordal failed: gtsam lago.initialize raised IndexError: map::at; "
        "shonan failed: gtsam ShonanAveraging2 raised ValueError: no)"
    )
    for v in truth:  # noise-free measurements: composing along the tree is exact
        np.testing.assert_allclose(pose_matrix(init[v]), pose_matrix(truth[v]), atol=1e-9)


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
