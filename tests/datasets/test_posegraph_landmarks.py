"""Landmark graphs, pose priors and multi-hypothesis EDGE2 lines: reading, gtsam's readers agree, round trip, solve."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest

from calgraph.datasets.gtsam_data import gtsam_data_dir
from calgraph.datasets.posegraph_io import read_g2o, read_posegraph, read_toro, write_g2o, write_toro
from calgraph.estimation.errors import InputError
from calgraph.estimation.posegraph import build_graph, certify, poses_to_values, solve_posegraph
from calgraph.estimation.posegraph.build import landmarks_to_values, prior_factor
from calgraph.estimation.posegraph.graph import PoseGraph, landmark_key, observation_model
from calgraph.estimation.posegraph.init import initial_estimate, initial_landmarks

pytestmark = pytest.mark.skipif(gtsam_data_dir() is None, reason="gtsam wheel has no Data/ folder")


def _data(name: str):
    d = gtsam_data_dir()
    assert d is not None
    return d / name


def _factors(graph, cls):
    return [graph.at(k) for k in range(graph.size()) if isinstance(graph.at(k), cls)]


def _same_graph(a: PoseGraph, b: PoseGraph) -> None:
    """Bit-exact equality of everything a round trip must keep."""
    assert a.dim == b.dim and sorted(a.poses) == sorted(b.poses)
    for v in a.poses:
        np.testing.assert_array_equal(a.poses[v], b.poses[v])
    assert len(a.edges) == len(b.edges)
    for e, f in zip(a.edges, b.edges, strict=True):
        assert (e.i, e.j, e.kernel) == (f.i, f.j, f.kernel)
        np.testing.assert_array_equal(e.measurement, f.measurement)
        np.testing.assert_array_equal(e.information, f.information)
    assert sorted(a.landmarks) == sorted(b.landmarks)
    for k in a.landmarks:
        np.testing.assert_array_equal(a.landmarks[k], b.landmarks[k])
    assert [(o.tag, o.pose, o.landmark, o.offset) for o in a.observations] == [
        (o.tag, o.pose, o.landmark, o.offset) for o in b.observations
    ]
    for o, q in zip(a.observations, b.observations, strict=True):
        np.testing.assert_array_equal(o.values, q.values)
    assert [(p.tag, p.pose, p.offset) for p in a.priors] == [(p.tag, p.pose, p.offset) for p in b.priors]
    for p, q in zip(a.priors, b.priors, strict=True):
        np.testing.assert_array_equal(p.measurement, q.measurement)
        np.testing.assert_array_equal(p.information, q.information)
    assert a.offsets.keys() == b.offsets.keys() and a.fixed == b.fixed


# ----------------------------------------------------------------------------- gtsam's readers agree


def test_victoria_park_landmarks_match_gtsam_readg2o():
    f = _data("victoria_park.txt")
    g = read_toro(f)
    gg, gv = gtsam.readG2o(str(f), False)
    br = _factors(gg, gtsam.BearingRangeFactor2D)
    assert (len(g.edges), len(g.observations)) == (len(_factors(gg, gtsam.BetweenFactorPose2)), len(br)) == (6968, 3640)
    assert {landmark_key(k) for k in g.landmark_ids()} == {k for k in gv.keys() if gtsam.Symbol(k).chr() == ord("l")}
    # gtsam turns LANDMARK's (x, y) in the pose frame into bearing and range: the same point
    for o, fac in zip(g.observations, br, strict=True):
        assert (fac.keys()[0], fac.keys()[1]) == (o.pose, landmark_key(o.landmark))
        z = observation_model(o)[1]
        m = fac.measured()
        np.testing.assert_allclose(
            m.range() * np.array([np.cos(m.bearing().theta()), np.sin(m.bearing().theta())]), z, atol=1e-12
        )
    # gtsam's initial values: poses composed along the odometry, each landmark from its first sighting
    poses, _ = initial_estimate(g, "odometry")
    lm = initial_landmarks(g, poses)
    for k, x in lm.items():
        np.testing.assert_allclose(gv.atPoint2(landmark_key(k)), x, atol=1e-6)
    for v in (0, 1000, 6968):
        np.testing.assert_allclose(gv.atPose2(v).translation(), poses[v][:2], atol=1e-6)


def test_bearing_range_lines_cost_what_gtsam_load2d_says():
    f = _data("example.graph")
    g = read_toro(f)
    gg, gv = gtsam.load2D(str(f))
    assert (len(g.edges), len(g.observations), len(g.landmark_ids())) == (94, 422, 24)
    assert len(_factors(gg, gtsam.BearingRangeFactor2D)) == 422
    poses = {v: np.array([gv.atPose2(v).x(), gv.atPose2(v).y(), gv.atPose2(v).theta()]) for v in g.vertex_ids()}
    lms = {k: gv.atPoint2(landmark_key(k)) for k in g.landmark_ids()}
    ours = build_graph(g, poses).edge_graph
    values = landmarks_to_values(poses_to_values(2, poses), lms)
    assert ours.error(values) == pytest.approx(gg.error(gv), rel=1e-12)
    # and both optimise to the same optimum (gtsam: its own reader, graph, gauge prior and LM)
    sol = solve_posegraph(g, init="file")
    gg.add(gtsam.PriorFactorPose2(0, gv.atPose2(0), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    res = gtsam.LevenbergMarquardtOptimizer(gg, gv).optimize()
    assert sol.final_cost == pytest.approx(gg.error(res), rel=1e-6)
    for k in g.landmark_ids()[::7]:
        np.testing.assert_allclose(sol.landmarks[k], res.atPoint2(landmark_key(k)), atol=1e-5)


@pytest.mark.parametrize("name", ["known_landmark_localization_3.g2o", "known_landmark_localization_20.g2o"])
def test_3d_landmark_graphs_match_gtsam_readg2o(name):
    f = _data(name)
    g = read_g2o(f)
    gg, gv = gtsam.readG2o(str(f), True)
    br = _factors(gg, gtsam.BearingRangeFactor3D)
    assert (len(g.edges), len(g.observations)) == (len(_factors(gg, gtsam.BetweenFactorPose3)), len(br))
    for o, fac in zip(g.observations, br, strict=True):
        assert (fac.keys()[0], fac.keys()[1]) == (o.pose, landmark_key(o.landmark))
        m = fac.measured()
        np.testing.assert_allclose(m.range() * m.bearing().point3(), observation_model(o)[1], atol=1e-12)
    for k, x in g.landmarks.items():
        np.testing.assert_array_equal(gv.atPoint3(landmark_key(k)), x)
    for v, p in g.poses.items():
        np.testing.assert_allclose(gv.atPose3(v).translation(), p[:3], atol=0)
    sol = solve_posegraph(g, init="file")
    assert sol.final_cost < sol.initial_cost + 1e-12


def test_map_file_values_match_gtsam():
    f = _data("example_with_vertices.g2o")
    g = read_g2o(f)
    _, gv = gtsam.readG2o(str(f), True)
    assert (len(g.poses), len(g.landmarks), gv.size()) == (8, 8, 16)
    for k, x in g.landmarks.items():
        np.testing.assert_array_equal(gv.atPoint3(landmark_key(k)), x)


# ----------------------------------------------------------------------------- round trips


@pytest.mark.parametrize(
    "name, writer",
    [
        ("victoria_park.txt", write_g2o),
        ("example.graph", write_toro),
        ("cityTrees_reduced_1k.g2o", write_g2o),
        ("known_landmark_localization_20.g2o", write_g2o),
        ("example_with_vertices.g2o", write_g2o),
    ],
)
def test_landmark_round_trip_is_exact(tmp_path, name, writer):
    g = read_posegraph(_data(name))
    out = tmp_path / ("out.graph" if writer is write_toro else "out.g2o")
    writer(g, out)
    h = read_posegraph(out)
    _same_graph(g, h)
    if name == "victoria_park.txt":  # gtsam reads every edge and observation of what was written
        gg, _ = gtsam.readG2o(str(out), False)
        assert (len(_factors(gg, gtsam.BetweenFactorPose2)), len(_factors(gg, gtsam.BearingRangeFactor2D))) == (
            6968,
            3640,
        )


def test_toro_writer_keeps_every_edge_for_gtsam_load2d(tmp_path):
    """Comments, kernels and FIX go after the edges: gtsam's load2D drops the edges after a comment line."""
    g = read_toro(_data("w100.graph"))
    g.comments = ["# a comment"]
    g.fixed = {0}
    e = g.edges[3]
    g.edges[3] = dataclasses.replace(e, kernel=("huber", 1.0))
    writer_out = tmp_path / "w.graph"
    write_toro(g, writer_out)
    gg, _ = gtsam.load2D(str(writer_out))
    assert gg.size() == len(g.edges) == 300
    assert read_toro(writer_out).edges[3].kernel == ("huber", 1.0)


# ----------------------------------------------------------------------------- solving


def _synthetic_3d(tmp_path, noise: float, seed: int):
    """A 3-D chain of 6 poses seeing 4 landmarks through a sensor offset, with a pose prior (seeded)."""
    rng = np.random.default_rng(seed)
    T = [gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(0, 0.5, 3)), rng.normal(0, 2, 3)) for _ in range(6)]
    L = rng.normal(0, 5, (4, 3))
    off = gtsam.Pose3(gtsam.Rot3.Expmap(np.array([0.1, -0.2, 0.3])), np.array([0.2, 0.0, 0.1]))
    lines = ["PARAMS_SE3OFFSET 3 " + _f([*off.translation(), *_q(off)])]
    for i, Ti in enumerate(T):
        P = Ti.retract(rng.normal(0, 0.05, 6))
        lines.append(f"VERTEX_SE3:QUAT {i} " + _f([*P.translation(), *_q(P)]))
    for k, x in enumerate(L):
        lines.append(f"VERTEX_TRACKXYZ {k} " + _f((x + rng.normal(0, 0.1, 3)).tolist()))
    info6 = _f(np.diag([100.0, 100, 100, 400, 400, 400])[np.triu_indices(6)].tolist())
    for i in range(5):
        Z = T[i].between(T[i + 1]).retract(rng.normal(0, noise, 6))
        lines.append(f"EDGE_SE3:QUAT {i} {i + 1} " + _f([*Z.translation(), *_q(Z)]) + " " + info6)
    info3 = _f(np.array([[50.0, 5, 0], [5, 40, 2], [0, 2, 60]])[np.triu_indices(3)].tolist())
    for i in range(6):
        for k in range(4):
            z = (T[i] * off).transformTo(L[k]) + rng.normal(0, noise, 3)
            lines.append(f"EDGE_SE3_TRACKXYZ {i} {k} 3 " + _f(z.tolist()) + " " + info3)
    Zp = (T[0] * off).retract(rng.normal(0, noise, 6))
    lines.append("EDGE_SE3_PRIOR 0 3 " + _f([*Zp.translation(), *_q(Zp)]) + " " + info6)
    p = tmp_path / f"syn{seed}.g2o"
    p.write_text("\n".join(lines) + "\n")
    return p, T, L, off


def _f(xs) -> str:
    return " ".join(repr(float(x)) for x in xs)


def _q(P) -> list[float]:
    q = P.rotation().toQuaternion()
    return [q.x(), q.y(), q.z(), q.w()]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_free_landmark_graph_solves_to_the_truth(tmp_path, seed):
    p, T, L, _ = _synthetic_3d(tmp_path, 0.0, seed)
    g = read_g2o(p)
    assert (len(g.observations), len(g.priors), list(g.offsets)) == (24, 1, [3])
    sol = solve_posegraph(g, init="file")
    assert sol.final_cost < 1e-16
    for i, Ti in enumerate(T):
        np.testing.assert_allclose(sol.poses[i][:3], Ti.translation(), atol=1e-7)
    for k, x in enumerate(L):
        np.testing.assert_allclose(sol.landmarks[k], x, atol=1e-7)


def test_position_and_prior_factors_equal_their_closed_forms(tmp_path):
    p, T, L, off = _synthetic_3d(tmp_path, 0.05, 3)
    g = read_g2o(p)
    rng = np.random.default_rng(9)
    poses = {i: np.array([*P.translation(), *_q(P)]) for i, P in enumerate(t.retract(rng.normal(0, 0.1, 6)) for t in T)}
    lms = {k: x + rng.normal(0, 0.2, 3) for k, x in enumerate(L)}
    values = landmarks_to_values(poses_to_values(3, poses), lms)
    problem = build_graph(g, poses)
    Ts = {i: gtsam.Pose3(gtsam.Rot3.Quaternion(q[6], q[3], q[4], q[5]), q[:3]) for i, q in poses.items()}
    for k, o in enumerate(g.observations):
        _, z, info = observation_model(o)
        S = Ts[o.pose] * off
        r = S.rotation().matrix().T @ (lms[o.landmark] - S.translation()) - z
        assert problem.graph.at(len(g.edges) + k).error(values) == pytest.approx(0.5 * r @ info @ r, rel=1e-12)
    pr = g.priors[0]
    Z = gtsam.Pose3(gtsam.Rot3.Quaternion(*pr.measurement[[6, 3, 4, 5]]), pr.measurement[:3])
    xi = gtsam.Pose3.Logmap(Z.inverse() * Ts[0] * off)  # rotation first
    r = np.concatenate([xi[3:], xi[:3]])  # g2o order: translation first
    assert prior_factor(g, pr).error(values) == pytest.approx(0.5 * r @ pr.information @ r, rel=1e-9)


def test_sesync_and_certificate_refuse_landmark_graphs_clearly(tmp_path):
    p, *_ = _synthetic_3d(tmp_path, 0.01, 4)
    g = read_g2o(p)
    with pytest.raises(InputError, match="SE-Sync certificate is for pose-only graphs.*24 observations.*1 pose priors"):
        certify(g, g.poses)
    with pytest.raises(InputError, match=r"--weights sesync\) is for pose-only graphs"):
        solve_posegraph(g, weights="sesync")
    with pytest.raises(InputError, match="iSAM2"):
        solve_posegraph(g, optimizer="isam2")


def test_bad_landmark_lines_are_named(tmp_path):
    base = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"
    for text, line, words in [
        (base + "LANDMARK2 0 4 1 2 1 0 -1\n", 4, "information is not positive definite"),
        (base + "BR 0 4 0.1 -2 0.1 0.1\n", 4, "range and sigmas must be > 0"),
        (base + "EDGE_SE2_XY 0 4 1 2 1 0\n", 4, "expects 7 fields"),
        (base + "VERTEX_XY 4 0 0\nEDGE_SE2_XY 0 5 1 2 1 0 1\n", 5, "landmark 5, which has no vertex line"),
        (base + "EDGE_SE2_XY 7 5 1 2 1 0 1\n", 4, "pose 7, which has no VERTEX line"),
        ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nEDGE_SE3_TRACKXYZ 0 1 2 1 1 1 1 0 0 1 0 1\n", 2, "PARAMS_SE3OFFSET 2"),
    ]:
        p = tmp_path / "bad.g2o"
        p.write_text(text)
        with pytest.raises(InputError, match=words) as exc:
            read_g2o(p)
        assert exc.value.line == line, text


# ----------------------------------------------------------------------------- multi-hypothesis EDGE2


def test_city10000_multi_hypothesis_edge2_lines_are_read():
    f = _data("T1_city10000_04.txt")
    g = read_toro(f)
    assert (len(g.edges), g.hypotheses_dropped, len(g.vertex_ids())) == (20687, 200, 10000)
    with open(f) as fh:
        first = fh.readline().split()
    e = g.edges[0]
    assert (e.i, e.j) == (int(first[1]), int(first[3]))
    np.testing.assert_array_equal(e.measurement, np.array(first[6:9], dtype=float))
    np.testing.assert_array_equal(e.information, np.diag([900.0, 900.0, 10000.0]))


def test_reading_in_small_blocks_gives_the_same_graph(monkeypatch):
    """The reader streams and parses blocks of lines per tag: block boundaries change nothing."""
    import calgraph.datasets.posegraph_io as io

    for name in ("victoria_park.txt", "example.graph", "known_landmark_localization_20.g2o", "w100_30.g2o"):
        whole = read_posegraph(_data(name))
        monkeypatch.setattr(io, "_CHUNK", 7)
        small = read_posegraph(_data(name))
        monkeypatch.undo()
        _same_graph(whole, small)
        assert [e.line for e in small.edges] == sorted(e.line for e in small.edges)
