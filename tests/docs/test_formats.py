"""docs/formats.md: every fenced example (after an ``<!-- example: NAME -->`` marker) is written to a file and
read by calgraph's own reader, and the values read are checked against the example's text (numbers typed
by hand in the doc, so an independent source); the JSON ones are validated against their schema too."""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calgraph.estimation.schemas import validate_json

REPO = Path(__file__).resolve().parents[2]
FORMATS = REPO / "docs" / "formats.md"
_EXAMPLE = re.compile(r"<!-- example: ([\w-]+) -->\n```(\w+)\n(.*?)\n```", re.S)

S = math.sqrt(0.5)
RZ90 = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
RX90 = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])


def examples() -> dict[str, tuple[str, str]]:
    """name -> (language, text) of every example in docs/formats.md."""
    found = _EXAMPLE.findall(FORMATS.read_text(encoding="utf-8"))
    out = {name: (lang, text) for name, lang, text in found}
    assert len(out) == len(found), "an example name is used twice"
    return out


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text + "\n", encoding="utf-8")
    return p


def check_handeye_poses(tmp_path: Path, text: str) -> None:
    from calgraph.datasets.handeye_json import load_handeye_json

    validate_json(json.loads(text), "handeye", "example")
    d = load_handeye_json(_write(tmp_path, "session.json", text))
    assert d.setup == "eye_in_hand" and d.n_stations == 3 and d.observed_points is None
    np.testing.assert_array_equal(d.T_base_hand[1][:3, :3], RZ90)
    np.testing.assert_array_equal(d.T_base_hand[2][:3, :3], RX90)
    np.testing.assert_array_equal(d.T_cam_target[1][:3, 3], [0.1, 0.0, 1.1])
    assert d.sigmas.hand_rot_rad == pytest.approx(np.deg2rad(0.1)) == d.sigmas.cam_rot_rad
    assert d.sigmas.hand_trans_m == 0.001 == d.sigmas.cam_trans_m


def check_handeye_points(tmp_path: Path, text: str) -> None:
    from calgraph.datasets.handeye_json import load_handeye_json

    validate_json(json.loads(text), "handeye", "example")
    d = load_handeye_json(_write(tmp_path, "points.json", text))
    assert d.setup == "eye_to_hand" and d.T_cam_target is None and d.observed_points.shape == (3, 4, 3)
    assert np.isnan(d.observed_points[1, 1]).all() and np.isnan(d.observed_points[2, 3]).all()
    np.testing.assert_array_equal(d.observed_points[1, 3], [0.1, 0.1, 1.1])
    np.testing.assert_array_equal(d.target_points[3], [0.1, 0.1, 0.0])
    assert d.sigmas.point_m == 0.002


def check_easy_handeye_samples(tmp_path: Path, text: str) -> None:
    pytest.importorskip("yaml")
    from calgraph.datasets.easy_handeye import read_easy_handeye_samples

    d = read_easy_handeye_samples(_write(tmp_path, "s.samples", text))
    assert d.setup == "eye_in_hand" and d.n_stations == 3
    np.testing.assert_allclose(d.T_base_hand[1][:3, :3], RZ90, atol=1e-15)
    np.testing.assert_allclose(d.T_base_hand[1][:3, 3], [0.6, 0.1, 0.8])
    np.testing.assert_allclose(d.T_cam_target[1][:3, :3], RZ90.T, atol=1e-15)
    np.testing.assert_allclose(d.T_base_hand[2][:3, :3], RX90, atol=1e-15)


def check_hand_poses(tmp_path: Path, text: str) -> None:
    from calgraph.datasets.hand_poses import read_hand_poses

    rows = read_hand_poses(_write(tmp_path, "poses.txt", text))
    assert [name for name, _ in rows] == ["000_image.jpg", "001_image.jpg"]
    np.testing.assert_array_equal(rows[0][1][:3, 3], [0.5, 0.0, 0.8])
    np.testing.assert_array_equal(rows[0][1][:3, :3], np.eye(3))
    np.testing.assert_allclose(rows[1][1][:3, :3], RZ90, atol=1e-15)
    np.testing.assert_array_equal(rows[1][1][:3, 3], [0.6, 0.1, 0.8])


def check_camera_info(tmp_path: Path, text: str) -> None:
    from calgraph.datasets.handeye_real import read_camera_info

    info = read_camera_info(_write(tmp_path, "camera_info.yaml", text))
    np.testing.assert_array_equal(info.K, [[600, 0, 320], [0, 601, 240], [0, 0, 1]])
    np.testing.assert_array_equal(info.dist, [-0.1, 0.01, 0, 0, 0])
    assert info.image_size == (640, 480)


def check_pose_4x4(tmp_path: Path, text: str) -> None:
    from calgraph.datasets.handeye_real import read_pose_file

    T = read_pose_file(_write(tmp_path, "Y.txt", text))
    assert T[:3, 3].tolist() == [0.60, 0.0, 0.02] and (T[:3, :3] == np.eye(3)).all()


def check_mapmerge(tmp_path: Path, text: str) -> None:
    from calgraph.datasets.mapmerge_json import read_mapmerge_json
    from calgraph.estimation.geometry import StereoParams

    validate_json(json.loads(text), "mapmerge", "example")
    pair = read_mapmerge_json(_write(tmp_path, "maps.json", text))
    a, b = pair.map_a, pair.map_b
    assert a.points.shape == (3, 3) and b.points.shape == (3, 3) and len(a.view_points) == 1
    assert (a.stereo.baseline_m, a.stereo.focal_px, a.stereo.disparity_sigma_px) == (0.12, 700, 0.3)
    assert b.stereo == StereoParams()  # no stereo object: the default rig
    np.testing.assert_array_equal(a.fov_deg, [70, 50])
    np.testing.assert_array_equal(b.range_m, [0.5, 8])
    # the prior maps B's points onto A's (the example is consistent: B is A shifted by -1 m in x)
    Bh = np.c_[b.points, np.ones(3)]
    np.testing.assert_allclose((pair.prior_T_a_b @ Bh.T).T[:, :3], a.points)


def check_plan_static(tmp_path: Path, text: str) -> None:
    from calgraph.planning import StaticProblem, load_problem

    validate_json(json.loads(text), "planning_problem", "example")
    prob = load_problem(_write(tmp_path, "static.json", text))
    assert isinstance(prob, StaticProblem) and len(prob.obstacles) == 2
    assert prob.robot_radius_m == 0.2 and prob.boundary is not None
    assert prob.boundary.area == pytest.approx(10 * 6) and prob.obstacles[1].area == pytest.approx(1.0)
    np.testing.assert_array_equal(prob.goal, [8, 0])


def check_plan_moving(tmp_path: Path, text: str) -> None:
    from calgraph.planning import MovingProblem, load_problem

    validate_json(json.loads(text), "planning_problem", "example")
    prob = load_problem(_write(tmp_path, "moving.json", text))
    assert isinstance(prob, MovingProblem) and len(prob.obstacles) == 3
    assert prob.speeds == (1.0,) and prob.allow_wait
    np.testing.assert_array_equal(prob.obstacles[0].final_velocity, [0, 0.4])
    np.testing.assert_array_equal(prob.obstacles[1].times, [0, 8])
    np.testing.assert_allclose(prob.obstacles[1].offset(4.0), [0, -3])  # halfway between the waypoints
    assert prob.obstacles[2].is_static and not prob.obstacles[0].is_static


def check_cluster_csv(tmp_path: Path, text: str) -> None:
    from calgraph.datasets.cluster_synth import load_points_csv

    pts = load_points_csv(_write(tmp_path, "points.csv", text))
    assert pts.shape == (5, 2)
    np.testing.assert_array_equal(pts[3], [0.8, 0.81])


def check_range_npz(tmp_path: Path, text: str) -> None:
    from calgraph.estimation.geometry import PinholeCamera
    from calgraph.estimation.jobs.range import load_npz

    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        exec(compile(text, "docs/formats.md:range-npz", "exec"), {})
    finally:
        os.chdir(cwd)
    data = load_npz(tmp_path / "flow.npz")
    assert data["frames"].shape == (2, 24, 32) and data["range_m"] is None
    assert isinstance(data["camera"], PinholeCamera)
    assert data["T_world_cam"][1, 0, 3] == 0.1


def check_g2o_se2(tmp_path: Path, text: str) -> None:
    from calgraph.datasets.posegraph_io import read_posegraph

    g = read_posegraph(_write(tmp_path, "g.g2o", text))
    assert g.dim == 2 and len(g.poses) == 3 and len(g.edges) == 3 and g.fixed == {0}
    np.testing.assert_array_equal(g.edges[0].information, np.diag([100.0, 100, 1000]))
    assert g.edges[2].kernel == ("huber", 1.345) and g.edges[0].kernel is None
    np.testing.assert_array_equal(g.poses[2], [1.0, 1.0, math.pi / 2])


def check_g2o_se3(tmp_path: Path, text: str) -> None:
    from calgraph.datasets.posegraph_io import read_posegraph

    g = read_posegraph(_write(tmp_path, "g.g2o", text))
    assert g.dim == 3 and len(g.poses) == 2 and len(g.edges) == 1
    np.testing.assert_array_equal(np.diag(g.edges[0].information), [100, 100, 100, 400, 400, 400])
    np.testing.assert_allclose(g.pose_matrix(1)[:3, :3], RZ90, atol=1e-15)
    np.testing.assert_array_equal(g.pose_matrix(1)[:3, 3], [1, 0, 0])


def check_toro_2d(tmp_path: Path, text: str) -> None:
    from calgraph.datasets.posegraph_io import read_posegraph

    g = read_posegraph(_write(tmp_path, "g.graph", text))
    assert g.dim == 2 and len(g.edges) == 1 and g.edge2_g2o_order == 0
    # TORO's order Ixx Ixy Iyy Itt Ixt Iyt: 10 0 20 30 0 0 is diag(10, 20, 30) in g2o's (x, y, theta)
    np.testing.assert_array_equal(g.edges[0].information, np.diag([10.0, 20, 30]))


def check_toro_3d(tmp_path: Path, text: str) -> None:
    from calgraph.datasets.posegraph_io import read_posegraph

    g = read_posegraph(_write(tmp_path, "g.graph", text))
    assert g.dim == 3 and len(g.edges) == 1
    np.testing.assert_array_equal(g.edges[0].information, np.eye(6))  # no entries: the identity
    c, s = math.cos(0.5), math.sin(0.5)
    np.testing.assert_allclose(g.pose_matrix(1)[:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(g.pose_matrix(1)[:3, 3], [1, 2, 3])


def check_tum(tmp_path: Path, text: str) -> None:
    from calgraph.datasets.posegraph_io import read_tum

    stamps, poses = read_tum(_write(tmp_path, "traj.tum", text))
    np.testing.assert_array_equal(stamps, [0.0, 0.1])
    np.testing.assert_array_equal(poses[1], [0.5, 0, 0, 0, 0, S, S])


def _spec_check(tmp_path: Path, text: str, suffix: str) -> list[str]:
    from calgraph.estimation import batch

    spec = batch.load_spec(_write(tmp_path, f"sweep{suffix}", text))
    assert spec.job == "linear_fit" and spec.params == {"n_points": 30} and spec.seeds == [0, 1, 2]
    assert spec.axes == {"noise_sigma": [0.01, 0.1]} and spec.n_tasks == 6
    return [t.task_id for t in batch.expand(spec)]


def check_batch_spec_yaml(tmp_path: Path, text: str) -> None:
    yaml = pytest.importorskip("yaml")
    validate_json(yaml.safe_load(text), "batch_spec", "example")
    ids = _spec_check(tmp_path, text, ".yaml")
    assert ids == _spec_check(tmp_path, examples()["batch-spec-json"][1], ".json")  # the same sweep


def check_batch_spec_json(tmp_path: Path, text: str) -> None:
    validate_json(json.loads(text), "batch_spec", "example")
    assert len(set(_spec_check(tmp_path, text, ".json"))) == 6


def check_batch_results(tmp_path: Path, text: str) -> None:
    from calgraph.estimation import batch

    records = batch.read_results(_write(tmp_path, "sweep.jsonl", text))
    assert [r["status"] for r in records] == ["ok", "error"]
    assert records[0]["result"]["slope_err"] == 0.012 and records[1]["error"]["type"] == "SolverError"
    assert [r["seed"] for r in records] == [0, 1]


def _run_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str] | None, *argv: str) -> dict[str, Any]:
    from calgraph.estimation.cli import main

    assert capsys is not None
    capsys.readouterr()
    code = main([*argv, "--json", "--quiet", "--out", str(tmp_path / "out.rrd")])
    out = json.loads(capsys.readouterr().out)
    assert code == 0, out
    return out


def check_plan_json_output(tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str] | None = None) -> None:
    problem = _write(tmp_path, "problem.json", examples()["plan-static"][1])
    out = _run_cli(tmp_path, capsys, "plan", "--input", str(problem))
    shown = json.loads(text)
    assert {k: out[k] for k in shown} == shown
    path = np.asarray(out["path"])
    np.testing.assert_array_equal(path[0], [0, 0])
    np.testing.assert_array_equal(path[-1], [8, 0])
    assert out["length"] == pytest.approx(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    assert out["length"] > 8  # it has to go round the obstacle that blocks the straight line


def check_posegraph_json_output(tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str] | None = None) -> None:
    graph = _write(tmp_path, "g.g2o", examples()["g2o-se2"][1])
    out = _run_cli(tmp_path, capsys, "posegraph", "--input", str(graph))
    shown = json.loads(text)
    assert {k: out[k] for k in shown} == shown
    assert out["final_cost"] < 1e-20  # consistent measurements: zero cost at the optimum


CHECKS: dict[str, Callable[..., None]] = {
    "handeye-poses": check_handeye_poses,
    "handeye-points": check_handeye_points,
    "easy-handeye-samples": check_easy_handeye_samples,
    "hand-poses": check_hand_poses,
    "camera-info": check_camera_info,
    "pose-4x4": check_pose_4x4,
    "mapmerge": check_mapmerge,
    "plan-static": check_plan_static,
    "plan-moving": check_plan_moving,
    "cluster-csv": check_cluster_csv,
    "range-npz": check_range_npz,
    "g2o-se2": check_g2o_se2,
    "g2o-se3": check_g2o_se3,
    "toro-2d": check_toro_2d,
    "toro-3d": check_toro_3d,
    "tum": check_tum,
    "batch-spec-yaml": check_batch_spec_yaml,
    "batch-spec-json": check_batch_spec_json,
    "batch-results": check_batch_results,
    "plan-json-output": check_plan_json_output,
    "posegraph-json-output": check_posegraph_json_output,
}


def test_every_example_has_a_check_and_every_check_an_example() -> None:
    assert sorted(examples()) == sorted(CHECKS)


@pytest.mark.parametrize("name", sorted(CHECKS))
def test_example_reads_as_documented(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, text = examples()[name]
    if name.endswith("-json-output"):
        CHECKS[name](tmp_path, text, capsys)
    else:
        CHECKS[name](tmp_path, text)


def test_every_section_the_table_links_exists() -> None:
    doc = FORMATS.read_text(encoding="utf-8")
    anchors = set(re.findall(r"\]\(#([\w-]+)\)", doc))
    headings = {_slug(h) for h in re.findall(r"^## (.+)$", doc, flags=re.M)}
    assert anchors and anchors <= headings, anchors - headings


def _slug(heading: str) -> str:
    """The anchor Python-Markdown's toc (mkdocs) gives a heading (GitHub's too, for these headings)."""
    s = re.sub(r"[^\w\s-]", "", heading).strip().lower()
    return re.sub(r"[-\s]+", "-", s)
