"""``calgraph handeye``: JSON contract, exit codes, recording."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from handeye_sim import make_session

from calgraph.datasets.handeye_json import save_handeye_json
from calgraph.estimation.geometry import invert_transform, so3_exp, transform_from_rt
from calgraph.estimation.handeye.data import HandEyeData
from calgraph.estimation.state.rerun_sink import read_entity_rows


def test_default_synthetic_run_json(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    run = cli("handeye", "--stations", "12", "--json", "--out", "he.rrd")
    assert run.code == 0, run.stderr
    out = run.json
    X = np.array(out["X"])
    assert X.shape == (4, 4) and np.array(out["Y"]).shape == (4, 4)
    assert len(out["sigma_rot_deg"]) == 3 and len(out["sigma_trans_m"]) == 3
    assert out["iterations"] >= 1 and out["final_cost"] > 0
    assert len(out["station_residuals"]) == 12
    # the synthetic truth is within 5 reported sigma per axis
    assert out["error_X"]["trans_mm"] < 5e3 * np.linalg.norm(out["sigma_trans_m"])
    rows = read_entity_rows(tmp_path / "he.rrd")
    assert rows["/calibration/base/hand"] >= 12
    assert "/calibration/base/hand/X/camera" in rows
    assert "/calibration/base/hand/X/covariance_3sigma" in rows
    assert rows["/calibration/residuals/chi2"] == 12


def test_json_input_and_cross_check(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    data = make_session(31, 6, setup="eye_to_hand")
    save_handeye_json(data, tmp_path / "s.json")
    run = cli("handeye", "--input", str(tmp_path / "s.json"), "--cross-check", "--json", "--out", "x.rrd")
    assert run.code == 0, run.stderr
    out = run.json
    assert out["frames"]["X"] == "T_base_cam"
    assert out["cross_check"]["rot_diff_deg"] < 1e-6
    assert out["cross_check"]["trans_diff_m"] < 1e-8


def test_closed_form_method(cli) -> None:  # type: ignore[no-untyped-def]
    run = cli("handeye", "--method", "daniilidis", "--stations", "8", "--json", "--out", "d.rrd")
    assert run.code == 0, run.stderr
    assert run.json["method"] == "daniilidis" and run.json["error_X"]["rot_deg"] < 1.0


def test_missing_file_exit_2(cli) -> None:  # type: ignore[no-untyped-def]
    run = cli("handeye", "--input", "nope.json", "--json")
    assert run.code == 2 and "no such file" in run.json["error"]


def test_bad_rotation_in_json_exit_2(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    data = make_session(32, 5)
    obj = json.loads(json.dumps({"setup": "eye_in_hand", "hand_poses": data.T_base_hand.tolist()}))
    obj["camera_poses"] = data.T_cam_target.tolist()  # type: ignore[union-attr]
    obj["hand_poses"][1][0][0] = 1.5
    (tmp_path / "bad.json").write_text(json.dumps(obj))
    run = cli("handeye", "--input", str(tmp_path / "bad.json"), "--json")
    assert run.code == 2 and "hand_poses" in run.json["error"]


def test_degenerate_motion_exit_3(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    X = transform_from_rt(so3_exp(rng.normal(size=3)), rng.normal(size=3) * 0.1)
    Y = transform_from_rt(so3_exp(rng.normal(size=3)), rng.normal(size=3))
    H = np.stack([transform_from_rt(so3_exp([0, 0, t]), rng.normal(size=3) * 0.2) for t in np.linspace(0, 1.5, 6)])
    B = np.stack([invert_transform(X) @ invert_transform(h) @ Y for h in H])
    save_handeye_json(HandEyeData("eye_in_hand", H, T_cam_target=B), tmp_path / "deg.json")
    run = cli("handeye", "--input", str(tmp_path / "deg.json"), "--json")
    assert run.code == 3
    assert "translation of X along the rotation axis" in run.json["error"]


def test_two_stations_exit_3(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    data = make_session(33, 2)
    save_handeye_json(data, tmp_path / "two.json")
    run = cli("handeye", "--input", str(tmp_path / "two.json"), "--json")
    # the JSON loader refuses it as bad input (exit 2); the estimator alone raises DegenerateError
    assert run.code == 2
    assert "at least 3 stations" in run.json["error"]


def test_estimate_sigmas_flag(cli) -> None:  # type: ignore[no-untyped-def]
    run = cli("handeye", "--stations", "15", "--estimate-sigmas", "--json", "--out", "s.rrd")
    assert run.code == 0, run.stderr
    est = run.json["sigmas_estimated"]
    assert est["converged"]
    # the synthetic default noise is 0.1 deg / 1 mm; the estimate is of that order
    assert 0.05 < est["cam_rot_deg"] < 0.2 and 0.5e-3 < est["cam_trans_m"] < 2e-3


def test_position_only_dataset_records_points(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    run = cli("handeye", "--dataset", "handeye_synth_points", "--stations", "8", "--json", "--out", "p.rrd")
    assert run.code == 0, run.stderr
    out = run.json
    assert out["residual"] == "position"
    assert all("rms_mm" in r for r in out["station_residuals"])
    rows = read_entity_rows(tmp_path / "p.rrd")
    assert rows["/calibration/base/hand/X/camera/observed_points"] == 8
    assert "/calibration/base/target/points" in rows


def test_eye_to_hand_recording_moves_the_target(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    run = cli("handeye", "--dataset", "handeye_synth_eye_to_hand", "--stations", "6", "--json", "--out", "e.rrd")
    assert run.code == 0, run.stderr
    rows = read_entity_rows(tmp_path / "e.rrd")
    assert "/calibration/base/X/camera" in rows and "/calibration/base/hand/target" in rows


def test_sigma_groups_option(cli) -> None:  # type: ignore[no-untyped-def]
    run = cli(
        "handeye", "--dataset", "handeye_synth_pixels", "--stations", "8", "--residual", "reprojection",
        "--estimate-sigmas", "--sigma-groups", "sources", "--json", "--out", "g.rrd",
    )  # fmt: skip
    assert run.code == 0, run.stderr
    est = run.json["sigmas_estimated"]
    assert est["groups"] == "sources" and set(est["redundancy"]) == {"pixel", "hand_rot", "hand_trans"}
    assert 0.1 < est["pixel_px"] < 1.5  # the synthetic pixel noise is 0.5 px
    run = cli("handeye", "--stations", "8", "--sigma-groups", "sources", "--json", "--out", "h.rrd")
    assert run.code == 2 and "--sigma-groups" in run.json["error"]
    args = ("--stations", "8", "--estimate-sigmas", "--sigma-groups", "sources", "--json", "--out", "i.rrd")
    run = cli("handeye", *args)
    assert run.code == 2 and "cannot be told apart" in run.json["error"]
