"""g2o / TORO / TUM readers and writers: exactness, agreement with gtsam where gtsam is right, bad input."""

from __future__ import annotations

from pathlib import Path

import gtsam
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calgraph import datasets
from calgraph.datasets.gtsam_data import count_tags, gtsam_data_dir, posegraph_file
from calgraph.datasets.posegraph_io import (
    read_g2o,
    read_posegraph,
    read_toro,
    read_tum,
    write_g2o,
    write_toro,
    write_tum,
)
from calgraph.estimation.errors import InputError
from calgraph.estimation.posegraph import PoseGraph, build_graph, pose_from_matrix, pose_matrix, poses_to_values

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


def _random_graph(seed: int, dim: int, n: int) -> PoseGraph:
    rng = np.random.default_rng(seed)
    g = PoseGraph(dim=dim)
    for v in range(n):
        if dim == 2:
            g.poses[v] = np.concatenate([rng.normal(size=2) * 10, rng.uniform(-np.pi, np.pi, 1)])
        else:
            q = rng.normal(size=4)
            g.poses[v] = np.concatenate([rng.normal(size=3) * 10, q / np.linalg.norm(q)])
    k = 3 if dim == 2 else 6
    for a in range(n):
        for b in ([a + 1] if a + 1 < n else []) + ([int(rng.integers(0, n))] if rng.random() < 0.3 else []):
            if b == a:
                continue
            A = rng.normal(size=(k, k))
            info = A @ A.T + k * np.eye(k)
            Z = pose_from_matrix(np.linalg.inv(pose_matrix(g.poses[a])) @ pose_matrix(g.poses[b]))
            kern = ("huber", float(rng.uniform(0.5, 3))) if rng.random() < 0.3 else None
            g.add_edge(a, b, Z, info, kernel=kern)
    g.fixed = {0}
    return g


def _assert_same(g: PoseGraph, h: PoseGraph) -> None:
    assert g.dim == h.dim and g.fixed == h.fixed
    assert sorted(g.poses) == sorted(h.poses)
    for v in g.poses:
        np.testing.assert_array_equal(g.poses[v], h.poses[v])  # bit-exact
    assert len(g.edges) == len(h.edges)
    for e, f in zip(g.edges, h.edges, strict=True):
        assert (e.i, e.j, e.kernel) == (f.i, f.j, f.kernel)
        np.testing.assert_array_equal(e.measurement, f.measurement)
        np.testing.assert_array_equal(e.information, f.information)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), dim=st.sampled_from([2, 3]), n=st.integers(2, 12))
def test_g2o_round_trip_is_bit_exact(tmp_path_factory, seed, dim, n):
    g = _random_graph(seed, dim, n)
    p = tmp_path_factory.mktemp("rt") / "g.g2o"
    write_g2o(g, p)
    h = read_g2o(p)
    _assert_same(g, h)
    q = p.with_name("again.g2o")
    write_g2o(h, q)
    assert q.read_text() == p.read_text()


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 10))
def test_toro_2d_round_trip_is_bit_exact(tmp_path_factory, seed, n):
    g = _random_graph(seed, 2, n)
    g.fixed = set()
    p = tmp_path_factory.mktemp("rt") / "g.graph"
    write_toro(g, p)
    _assert_same(g, read_toro(p))


def test_toro_3d_round_trip_preserves_rotations_to_machine_precision(tmp_path):
    g = _random_graph(7, 3, 8)
    g.fixed = set()
    write_toro(g, tmp_path / "g.graph")
    h = read_toro(tmp_path / "g.graph")
    for v in g.poses:
        np.testing.assert_allclose(pose_matrix(h.poses[v]), pose_matrix(g.poses[v]), atol=1e-13)
    for e, f in zip(g.edges, h.edges, strict=True):
        np.testing.assert_array_equal(e.information, f.information)


@given(x=finite)
@settings(max_examples=50, deadline=None)
def test_every_double_survives_writing(tmp_path_factory, x):
    g = PoseGraph(dim=2, poses={0: np.array([x, 1.0 / 3.0, 0.1]), 1: np.zeros(3)})
    g.add_edge(0, 1, [x, np.nextafter(1.0, 2.0), -0.0], np.eye(3))
    p = tmp_path_factory.mktemp("d") / "d.g2o"
    write_g2o(g, p)
    h = read_g2o(p)
    assert h.poses[0][0] == x and h.poses[0][1] == 1.0 / 3.0
    assert h.edges[0].measurement[1] == np.nextafter(1.0, 2.0)


# ----------------------------------------------------------------------------- gtsam's known defects


def test_edges_after_fix_are_kept_in_2d(tmp_path):
    p = tmp_path / "fix.g2o"
    p.write_text(
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\n"
        "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nFIX 0\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\nEDGE_SE2 0 2 2 0 0 1 0 0 1 0 1\n"
    )
    g = read_g2o(p)
    assert [(e.i, e.j) for e in g.edges] == [(0, 1), (1, 2), (0, 2)]
    assert g.fixed == {0}


@pytest.mark.parametrize("dim", [2, 3])
def test_gtsam_reads_every_edge_of_a_written_graph_with_fixed_poses(tmp_path, dim):
    g = _random_graph(11, dim, 9)
    g.fixed = {0, 4}
    g.comments = ["# a comment"]
    assert any(e.kernel for e in g.edges)  # kernel comments too
    p = tmp_path / "fixed.g2o"
    write_g2o(g, p)
    lines = p.read_text().splitlines()
    assert lines.index("FIX 0 4") == len(g.poses) + len(g.edges)  # right after the edges
    gg, vv = gtsam.readG2o(str(p), dim == 3)
    assert gg.size() == len(g.edges) and vv.size() == len(g.poses)
    edge_keys = sorted(tuple(sorted((gg.at(k).keys()[0], gg.at(k).keys()[1]))) for k in range(gg.size()))
    assert edge_keys == sorted(tuple(sorted((e.i, e.j))) for e in g.edges)
    # and gtsam's cost at perturbed poses equals ours (kernels aside: gtsam ignores them in 3-D)
    h = read_g2o(p)
    h.edges[:] = [type(e)(e.i, e.j, e.measurement, e.information) for e in h.edges]
    rng = np.random.default_rng(0)
    poses = {v: pose_from_matrix(pose_matrix(q) @ pose_matrix(_small_motion(rng, dim))) for v, q in h.poses.items()}
    gg_plain = gtsam.NonlinearFactorGraph()
    for k in range(gg.size()):
        f = gg.at(k)
        model = f.noiseModel()
        gg_plain.add(f if not isinstance(model, gtsam.noiseModel.Robust) else f.cloneWithNewNoiseModel(model.noise()))
    ours = build_graph(h, poses).edge_graph.error(poses_to_values(dim, poses))
    assert ours == pytest.approx(gg_plain.error(poses_to_values(dim, poses)), rel=1e-12)


def _small_motion(rng: np.random.Generator, dim: int) -> np.ndarray:
    if dim == 2:
        return rng.normal(size=3) * 0.05
    q = np.concatenate([rng.normal(size=3) * 0.02, [1.0]])
    return np.concatenate([rng.normal(size=3) * 0.05, q / np.linalg.norm(q)])


def test_seventeen_significant_digits_are_written(tmp_path):
    g = PoseGraph(dim=3, poses={0: np.array([0.1, 0.2, 0.3, 0, 0, 0, 1.0]), 1: np.array([1 / 3, 0, 0, 0, 0, 0, 1.0])})
    g.add_edge(0, 1, [np.pi, 0, 0, 0, 0, 0, 1.0], np.eye(6))
    write_g2o(g, tmp_path / "p.g2o")
    text = (tmp_path / "p.g2o").read_text()
    assert "0.3333333333333333" in text and "3.141592653589793" in text
    assert read_g2o(tmp_path / "p.g2o").edges[0].measurement[0] == np.pi


def test_robust_kernels_are_written_read_and_used_in_3d(tmp_path):
    g = _random_graph(3, 3, 4)
    g.edges[1] = type(g.edges[1])(
        g.edges[1].i, g.edges[1].j, g.edges[1].measurement, g.edges[1].information, ("cauchy", 0.5)
    )
    write_g2o(g, tmp_path / "k.g2o")
    h = read_g2o(tmp_path / "k.g2o")
    assert h.edges[1].kernel == ("cauchy", 0.5)
    prob = build_graph(h, h.poses)
    model = prob.graph.at(1).noiseModel()
    assert isinstance(model, gtsam.noiseModel.Robust)


def test_kernel_comments_before_their_edge_are_still_read(tmp_path):
    p = _write(tmp_path / "old.g2o", GOOD2.replace("EDGE_SE2", "# calgraph:kernel cauchy 0.5\nEDGE_SE2"))
    assert read_g2o(p).edges[0].kernel == ("cauchy", 0.5)
    q = _write(tmp_path / "bad.g2o", GOOD2 + "# calgraph:kernel edge=1 huber 1.0\n")
    with pytest.raises(InputError, match="names edge 1, but the file has 1 edges") as exc:
        read_g2o(q)
    assert exc.value.line == 4


def test_key_letters_survive_a_round_trip(tmp_path):
    x0, x1, l2 = gtsam.symbol("x", 0), gtsam.symbol("x", 1), gtsam.symbol("l", 2)
    g = PoseGraph(dim=2, poses={x0: np.zeros(3), x1: np.array([1.0, 0, 0]), l2: np.array([2.0, 0, 0])})
    g.add_edge(x0, x1, [1.0, 0, 0], np.eye(3))
    g.add_edge(x1, l2, [1.0, 0, 0], np.eye(3))
    write_g2o(g, tmp_path / "s.g2o")
    h = read_g2o(tmp_path / "s.g2o")
    letters = sorted((gtsam.Symbol(k).chr(), gtsam.Symbol(k).index()) for k in h.poses)
    assert letters == [(ord("l"), 2), (ord("x"), 0), (ord("x"), 1)]


# ----------------------------------------------------------------------------- agreement with gtsam


@pytest.mark.parametrize(
    "name", ["pose2example", "pose3example", "pose3example-offdiagonal", "pose3example-grid", "noisyToyGraph", "Klaus3"]
)
def test_cost_at_file_poses_equals_gtsam_readG2o(name):
    f = posegraph_file(name)
    g = datasets.load(name)
    assert (len(g.poses), len(g.edges)) == count_tags(f.path)
    gg, vv = gtsam.readG2o(str(f.path), g.dim == 3)
    ours = build_graph(g, g.poses).edge_graph.error(poses_to_values(g.dim, g.poses))
    assert ours == pytest.approx(gg.error(vv), rel=1e-12)


def test_toro_edge3_information_is_translation_first_as_the_noise_shows():
    # sphere2500.txt and its ground truth share the edge list: the measurement noise is observable.
    g = datasets.load("sphere2500")
    assert (len(g.poses), len(g.edges)) == (0, 4949)
    gt = read_toro(gtsam_data_dir() / "sphere2500_groundtruth.txt")
    noise = []
    for e, f in zip(g.edges, gt.edges, strict=True):
        dT = np.linalg.inv(pose_matrix(f.measurement)) @ pose_matrix(e.measurement)
        noise.append(np.concatenate([dT[:3, 3], gtsam.Rot3(dT[:3, :3]).xyz()]))
    std = np.std(noise, axis=0)
    info = g.edges[0].information
    # translation noise ~10x the roll/pitch noise, so the smaller information entries are translation's:
    assert std[:3].min() > 5 * std[3:5].max()
    np.testing.assert_array_equal(np.diag(info), [10, 10, 10, 100, 100, 25])
    # gtsam 4.3's readG2o puts the first three entries on rotation for EDGE3 (a defect): costs differ
    gg, _ = gtsam.readG2o(str(posegraph_file("sphere2500").path), True)
    np.testing.assert_allclose(np.diag(gg.at(0).noiseModel().R()) ** 2, [10, 10, 10, 100, 100, 25])
    ours = build_graph(g, {0: np.array([0, 0, 0, 0, 0, 0, 1.0])}).edge_graph.at(0).noiseModel().R()
    np.testing.assert_allclose(np.diag(ours) ** 2, [100, 100, 25, 10, 10, 10])


def test_toro_edge2_uses_toros_information_order():
    # w100.graph: "EDGE2 1 0 dx dy dth 1 0 1 1 0 0" = Ixx Ixy Iyy Itt Ixt Iyt -> identity
    g = datasets.load("w100")
    np.testing.assert_array_equal(g.edges[0].information, np.eye(3))
    assert g.unknown_tags() == {"EQUIV": 40}
    with pytest.raises(RuntimeError):  # gtsam reads it in g2o order and rejects it
        gtsam.readG2o(str(gtsam_data_dir() / "w100.graph"), False)


def test_shared_2d_graph_costs_equal_gtsam(shared_datasets):
    f = shared_datasets / "posegraph" / "intel.g2o"
    g = read_g2o(f)
    gg, vv = gtsam.readG2o(str(f), False)
    assert build_graph(g, g.poses).edge_graph.error(poses_to_values(2, g.poses)) == pytest.approx(
        gg.error(vv), rel=1e-12
    )


def test_registry_returns_parsed_graphs_with_sizes():
    info = datasets.info("pose3example")
    assert info.size == "5 vertices, 6 edges"
    g = datasets.load("pose3example")
    assert isinstance(g, PoseGraph) and g.dim == 3 and len(g.edges) == 6


def test_tum_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    q = rng.normal(size=(5, 4))
    P = np.concatenate([rng.normal(size=(5, 3)), q / np.linalg.norm(q, axis=1, keepdims=True)], axis=1)
    t = np.arange(5) * 0.1 + 1e9
    write_tum(tmp_path / "t.txt", t, P)
    t2, P2 = read_tum(tmp_path / "t.txt")
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_array_equal(P2, P)


# ----------------------------------------------------------------------------- bad input

GOOD2 = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"


@pytest.mark.parametrize(
    "text, line, words",
    [
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n", 2, "truncated"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 nan 1 0 0 1 0 1\n", 3, "not finite"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 -1\n", 3, "positive definite"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 0 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n", 2, "duplicate vertex id 0"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 7 1 0 0 1 0 0 1 0 1\n", 3, "vertex 7"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 x 0 1 0 0 1 0 1\n", 3, "not a number"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 1 1 1 0 0 1 0 0 1 0 1\n", 3, "to itself"),
        ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 2\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n", 1, "quaternion"),
        # negative ids (gtsam keys are unsigned: they used to reach it as a TypeError)
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 -5 1 0 0\nEDGE_SE2 0 -5 1 0 0 1 0 0 1 0 1\n", 2, "vertex id -5 is negative"),
        ("VERTEX_SE3:QUAT -1 0 0 0 0 0 0 1\n", 1, "VERTEX_SE3:QUAT vertex id -1 is negative"),
        (GOOD2.replace("VERTEX_SE2 1 1 0 0\n", "") + "EDGE_SE2 -1 0 1 0 0 1 0 0 1 0 1\n", 3, "EDGE_SE2 vertex id -1"),
        (GOOD2 + "FIX -3\n", 4, "FIX id -3 is negative"),
    ],
)
def test_bad_lines_are_named(tmp_path, text, line, words):
    p = tmp_path / "bad.g2o"
    p.write_text(text)
    with pytest.raises(InputError) as exc:
        read_g2o(p)
    assert exc.value.path == str(p) and exc.value.line == line
    assert words in str(exc.value)


def test_unreadable_files_are_named_input_errors(tmp_path):
    (tmp_path / "adir.g2o").mkdir()
    with pytest.raises(InputError, match="is a directory") as exc:
        read_g2o(tmp_path / "adir.g2o")
    assert exc.value.path == str(tmp_path / "adir.g2o")
    with pytest.raises(InputError, match="file name too long"):
        read_g2o(tmp_path / ("x" * 300 + ".g2o"))
    with pytest.raises(InputError, match="file not found"):
        read_g2o(tmp_path / "nope.g2o")
    (tmp_path / "bin.g2o").write_bytes(GOOD2.encode() + b"\xff\xfe\x00")
    offset = len(GOOD2.encode())  # the byte's offset in the file
    with pytest.raises(InputError, match=rf"not UTF-8 text \(byte 0xff at offset {offset}\)") as exc:
        read_g2o(tmp_path / "bin.g2o")  # read as a stream: the line is named
    assert exc.value.line == 4


def test_disconnected_graph_names_its_components(tmp_path):
    p = tmp_path / "two.g2o"
    p.write_text(GOOD2 + "VERTEX_SE2 5 0 0 0\nVERTEX_SE2 6 1 0 0\nEDGE_SE2 5 6 1 0 0 1 0 0 1 0 1\n")
    with pytest.raises(InputError, match=r"2 components: 2 vertices \[0, 1\]; 2 vertices \[5, 6\]"):
        read_g2o(p)
    assert len(read_g2o(p, check_connected=False).edges) == 2


def test_unknown_tags_are_reported_not_swallowed(tmp_path):
    p = tmp_path / "u.g2o"
    p.write_text(GOOD2 + "PARAMS_SE3OFFSET 0 0 0 0 0 0 0 1\n# a comment\nEQUIV 0 1\nEQUIV 1 0\n")
    g = read_g2o(p)
    assert g.unknown == [(4, "PARAMS_SE3OFFSET"), (6, "EQUIV"), (7, "EQUIV")]
    assert g.unknown_tags() == {"PARAMS_SE3OFFSET": 1, "EQUIV": 2}
    assert g.comments == ["# a comment"]


def test_landmark_lines_are_read_as_landmarks_and_observations(tmp_path):
    p = tmp_path / "l.g2o"
    p.write_text(GOOD2 + "VERTEX_XY 9 1 2\n# a comment\nEDGE_SE2_XY 0 9 1 2 1 0 1\n")
    g = read_g2o(p)
    assert g.unknown == [] and list(g.landmarks) == [9] and len(g.observations) == 1
    o = g.observations[0]
    assert (o.tag, o.pose, o.landmark, o.line, o.values.tolist()) == ("EDGE_SE2_XY", 0, 9, 6, [1, 2, 1, 0, 1])
    city = read_g2o(gtsam_data_dir() / "cityTrees_reduced_1k.g2o")
    assert (len(city.poses), len(city.edges), len(city.observations), city.unknown) == (0, 999, 406, [])
    with pytest.raises(InputError, match=r"SE-Sync objective \(--weights sesync\) is for pose-only graphs"):
        build_graph(city, {v: np.zeros(3) for v in city.vertex_ids()}, weights="sesync")


def test_odometry_lines_carry_a_covariance_as_gtsam_load2d_reads_them(tmp_path):
    p = _write(
        tmp_path / "odo.txt",
        "ODOMETRY 0 1 1 0 0.1 0.0001 0 0 4e-06 0 4e-06\nODOMETRY 1 2 1 0.5 0.1 0.01 0 0 0.04 0 0.09\n"
        "LANDMARK 1 5 11.5 -3.2 0.4 0 0.4\n",
    )
    g = read_toro(p)
    np.testing.assert_allclose(g.edges[0].information, np.diag([1e4, 2.5e5, 2.5e5]), rtol=1e-12)
    assert [(o.tag, o.line) for o in g.observations] == [("LANDMARK", 3)]
    gg, _ = gtsam.load2D(str(p))  # gtsam's reader for victoria_park.txt (noise format detected: covariance)
    poses = {0: np.zeros(3), 1: np.array([0.9, 0.1, 0.05]), 2: np.array([2.0, 0.3, 0.3])}
    g.observations = []  # the pose part alone, to compare the ODOMETRY factors
    ours = build_graph(g, poses).edge_graph.error(poses_to_values(2, poses))
    odo = gtsam.NonlinearFactorGraph()
    for k in range(gg.size()):
        if isinstance(gg.at(k), gtsam.BetweenFactorPose2):
            odo.add(gg.at(k))
    assert odo.size() == 2
    assert ours == pytest.approx(odo.error(poses_to_values(2, poses)), rel=1e-12)
    vp = read_toro(gtsam_data_dir() / "victoria_park.txt")
    assert (len(vp.edges), len(vp.observations)) == (6968, 3640)


def test_missing_file_and_empty_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_posegraph(tmp_path / "nope.g2o")
    (tmp_path / "empty.g2o").write_text("# nothing\n")
    with pytest.raises(InputError, match="no pose-graph lines"):
        read_posegraph(tmp_path / "empty.g2o")


def test_files_are_written_atomically(tmp_path):
    g = read_g2o(_write(tmp_path / "a.g2o", GOOD2))
    target = tmp_path / "out.g2o"
    target.write_text("old")
    write_g2o(g, target)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    assert read_g2o(target).edges[0].i == 0


def _write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


def test_sesync_g2o_copy_of_sphere2500_agrees_with_the_translation_first_reading_of_edge3(shared_datasets):
    toro = datasets.load("sphere2500")
    g2o = read_g2o(shared_datasets / "posegraph" / "sphere2500.g2o")
    by_pair = {(f.i, f.j): f for f in g2o.edges}
    assert len(by_pair) == len(toro.edges) == 4949 and set(by_pair) == {(e.i, e.j) for e in toro.edges}
    for e in toro.edges:
        f = by_pair[(e.i, e.j)]
        np.testing.assert_array_equal(e.information[:3, :3], f.information[:3, :3])  # 10 I on translation
        np.testing.assert_allclose(e.measurement[:3], f.measurement[:3], atol=1e-6)


# ----------------------------------------------------------------------------- EDGE2 order, indefinite blocks


@pytest.mark.parametrize(
    "name, edges, diag", [("w100_30.g2o", 59, [1.0, 1.0, 1.0]), ("w20000.txt", 26831, [3.16228, 3.16228, 5.0])]
)
def test_toro_edge2_lines_in_g2o_order_are_told_apart_and_cost_what_gtsam_says(name, edges, diag):
    from calgraph.estimation.posegraph import initial_estimate

    f = gtsam_data_dir() / name
    g = read_toro(f)
    assert len(g.edges) == edges and g.edge2_g2o_order == edges  # every line is in g2o order
    np.testing.assert_array_equal(g.edges[0].information, np.diag(diag))
    gg, _ = gtsam.readG2o(str(f), False)  # gtsam detects the order too
    poses = g.poses if g.poses else initial_estimate(g, "odometry")[0]
    ours = build_graph(g, poses).edge_graph.error(poses_to_values(2, poses))
    assert gg.size() == edges
    assert ours == pytest.approx(gg.error(poses_to_values(2, poses)), rel=1e-12)


def test_toro_edge2_order_is_decided_per_line(tmp_path):
    p = _write(
        tmp_path / "mixed.graph",
        "EDGE2 0 1 1 0 0 4 0 9 16 0 0\n"  # TORO order: xx=4 xy=0 yy=9 tt=16 xt=0 yt=0
        "EDGE2 1 2 1 0 0 4 0 0 9 0 16\n"  # g2o order: xx=4 xy=0 xt=0 yy=9 yt=0 tt=16
        "EDGE2 2 3 1 0 0 4 1 9 16 0.5 0.25\n",  # full, positive definite in TORO's order: TORO's order kept
    )
    g = read_toro(p)
    np.testing.assert_array_equal(g.edges[0].information, np.diag([4.0, 9, 16]))
    np.testing.assert_array_equal(g.edges[1].information, np.diag([4.0, 9, 16]))
    np.testing.assert_array_equal(g.edges[2].information, [[4, 1, 0.5], [1, 9, 0.25], [0.5, 0.25, 16]])
    assert g.edge2_g2o_order == 1


# 3-D edge whose whole information is indefinite (eigenvalue 1 - 2 = -1) but whose blocks are 1 and 2 I
_INDEFINITE = np.block([[np.eye(3), 2 * np.eye(3)], [2 * np.eye(3), 2 * np.eye(3)]])


def indefinite_file(tmp_path: Path) -> tuple[Path, PoseGraph]:
    """A 3-D graph (seeded, noisy) whose edge 2 (line 9 of the file) has the indefinite information ``_INDEFINITE``."""
    g = _random_graph(5, 3, 6)
    g.fixed = set()
    rng = np.random.default_rng(5)
    g.edges[:] = [
        type(e)(
            e.i, e.j, pose_from_matrix(pose_matrix(e.measurement) @ pose_matrix(_small_motion(rng, 3))), e.information
        )
        for e in g.edges
    ]
    p = tmp_path / "indefinite.g2o"
    write_g2o(g, p)
    text = p.read_text().splitlines()
    row = text[len(g.poses) + 2].split()
    text[len(g.poses) + 2] = " ".join(row[:10] + [repr(x) for x in _INDEFINITE[np.triu_indices(6)].tolist()])
    p.write_text("\n".join(text) + "\n")
    return p, g


def test_indefinite_information_is_read_rejected_for_file_weights_and_solved_with_sesync(tmp_path):
    from calgraph.estimation.posegraph import solve_posegraph

    p, _ = indefinite_file(tmp_path)
    assert np.linalg.eigvalsh(_INDEFINITE)[0] == pytest.approx(1.5 - np.sqrt(4.25))
    g = read_g2o(p)
    np.testing.assert_array_equal(g.edges[2].information, _INDEFINITE)
    with pytest.raises(InputError) as exc:
        solve_posegraph(g, weights="file", init="odometry")
    assert exc.value.path == str(p) and exc.value.line == 9
    assert f"smallest eigenvalue {1.5 - np.sqrt(4.25):.3g}" in str(exc.value) and "--weights sesync" in str(exc.value)
    sol = solve_posegraph(g, weights="sesync", init="odometry")
    # SE-Sync uses only the blocks: the same graph with the off-diagonal blocks removed has the same optimum
    h = read_g2o(p)
    e = h.edges[2]
    h.edges[2] = type(e)(e.i, e.j, e.measurement, np.diag([1.0, 1, 1, 2, 2, 2]), None, e.line)
    ref = solve_posegraph(h, weights="sesync", init="odometry")
    assert sol.final_cost == pytest.approx(ref.final_cost, rel=1e-12)
    assert sol.final_cost < sol.initial_cost


def test_information_with_an_indefinite_block_is_an_error_when_read(tmp_path):
    p = _write(tmp_path / "bad.graph", "EDGE2 0 1 1 0 0 1 2 1 1 0 0\n")  # translation block [[1, 2], [2, 1]]
    with pytest.raises(InputError, match="nor is its translation block") as exc:
        read_toro(p)
    assert exc.value.line == 1


def test_edge3_without_information_reads_as_the_identity():
    f = gtsam_data_dir() / "sphere_smallnoise.graph"
    g = read_toro(f)
    assert (len(g.poses), len(g.edges)) == (2200, 8647)
    assert all(np.array_equal(e.information, np.eye(6)) for e in g.edges)
    gg, _ = gtsam.readG2o(str(f), True)
    assert gg.size() == 1  # gtsam 4.3 stops after the first such line


def test_a_map_without_measurements_is_read_and_not_solved(tmp_path):
    from calgraph.estimation.posegraph import solve_posegraph

    p = _write(tmp_path / "lm.g2o", "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_TRACKXYZ 1 1 2 3\n")
    g = read_g2o(p)
    assert (len(g.poses), list(g.landmarks)) == (1, [1])
    with pytest.raises(InputError, match="nothing to optimise"):
        solve_posegraph(g)
