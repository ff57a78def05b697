"""The hand/eye JSON format: round trips, the documented minimal form, and every named input error."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calgraph.datasets.handeye_arm import make_arm_session
from calgraph.datasets.handeye_json import handeye_to_dict, load_handeye_json, save_handeye_json
from calgraph.datasets.handeye_synth import make_random_session
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import invert_transform
from calgraph.estimation.handeye.data import HandEyeData
from calgraph.perception.chessboard import Chessboard

EXAMPLE = Path(__file__).resolve().parents[2] / "datasets" / "examples" / "handeye_example.json"


def _same(a: np.ndarray | None, b: np.ndarray | None, atol: float = 0.0) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(np.allclose(a, b, atol=atol, rtol=0, equal_nan=True)) and a.shape == b.shape


def _assert_round_trip(d: HandEyeData, tmp_path: Path) -> None:
    p = tmp_path / "s.json"
    save_handeye_json(d, p)
    e = load_handeye_json(p)
    assert e.setup == d.setup and e.source == d.source and e.image_size == d.image_size
    assert _same(e.T_base_hand, d.T_base_hand, 1e-15)  # rotation blocks re-orthonormalised by SVD on load
    assert _same(e.T_cam_target, d.T_cam_target, 1e-15)
    for f in ("target_points", "observed_points", "pixels", "K", "dist", "joints"):
        assert _same(getattr(e, f), getattr(d, f)), f  # exact (shortest float repr)
    np.testing.assert_allclose(
        [getattr(e.sigmas, k) for k in ("hand_rot_rad", "hand_trans_m", "cam_rot_rad", "point_m", "pixel_px")],
        [getattr(d.sigmas, k) for k in ("hand_rot_rad", "hand_trans_m", "cam_rot_rad", "point_m", "pixel_px")],
        rtol=1e-15,
    )
    assert e.truth is not None and d.truth is not None
    assert _same(e.truth.X, d.truth.X, 1e-15) and _same(e.truth.T_base_hand, d.truth.T_base_hand, 1e-15)
    np.testing.assert_array_equal(e.truth.outliers, d.truth.outliers)


@pytest.mark.parametrize("measurement", ["pose", "points", "pixels"])
@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_round_trip_synthetic(measurement: str, setup: str, tmp_path: Path) -> None:
    d = make_random_session(
        6, setup, seed=2, measurement=measurement, n_outliers=1, min_visible_fraction=0.5, distance_m=(0.2, 0.4)
    )
    _assert_round_trip(d, tmp_path)


def test_round_trip_arm_with_joints(tmp_path: Path) -> None:
    _assert_round_trip(make_arm_session(5, seed=1, joint_sigma_rad=1e-3), tmp_path)


def test_documented_minimal_form(tmp_path: Path) -> None:
    d = make_random_session(4, seed=3)
    doc = {
        "setup": "eye_in_hand",
        "hand_poses": d.T_base_hand.tolist(),
        "camera_poses": d.T_cam_target.tolist(),
        "sigmas": {"rot_deg": 0.2, "trans_m": 0.002},
    }
    p = tmp_path / "min.json"
    p.write_text(json.dumps(doc))
    e = load_handeye_json(p)
    assert e.n_stations == 4 and e.truth is None and e.source == str(p)
    assert e.sigmas.hand_rot_rad == pytest.approx(np.deg2rad(0.2)) and e.sigmas.cam_trans_m == 0.002
    np.testing.assert_allclose(e.T_cam_target, d.T_cam_target, atol=1e-15)
    # position-only with unseen points
    P = Chessboard().points[:5]
    obs = [[(d.T_cam_target[i] @ np.r_[q, 1])[:3].tolist() for q in P] for i in range(4)]
    obs[1][0] = None
    doc2 = {
        "setup": "eye_to_hand",
        "hand_poses": doc["hand_poses"],
        "target_points": P.tolist(),
        "observed_points": obs,
    }
    p.write_text(json.dumps(doc2))
    e2 = load_handeye_json(p)
    assert e2.T_cam_target is None and e2.observed_points.shape == (4, 5, 3)
    assert np.isnan(e2.observed_points[1, 0]).all() and np.isfinite(e2.observed_points[1, 1]).all()


def test_example_file_is_consistent() -> None:
    e = load_handeye_json(EXAMPLE)
    assert e.n_stations == 10 and e.truth is not None and e.T_cam_target is not None
    # the example's data satisfies the hand/eye equation up to its stated noise (few sigma)
    for H, C in zip(e.T_base_hand, e.T_cam_target, strict=True):
        E = invert_transform(e.truth.Y) @ H @ e.truth.X @ C
        ang = np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1))
        assert ang < 8 * max(e.sigmas.hand_rot_rad, e.sigmas.cam_rot_rad)


def _write(tmp_path: Path, doc: Any) -> Path:
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc) if not isinstance(doc, str) else doc)
    return p


def _good() -> dict[str, Any]:
    return handeye_to_dict(make_random_session(5, seed=4))


def _raises(tmp_path: Path, doc: Any, field: str | None, match: str) -> InputError:
    p = _write(tmp_path, doc)
    with pytest.raises(InputError, match=match) as ei:
        load_handeye_json(p)
    assert ei.value.path == str(p) and ei.value.field == field
    assert str(p) in str(ei.value)
    return ei.value


def test_not_orthonormal(tmp_path: Path) -> None:
    doc = _good()
    doc["hand_poses"][3][0][0] *= 1.01
    _raises(tmp_path, doc, "hand_poses[3]", "not orthonormal")
    doc = _good()
    doc["camera_poses"][2] = (np.diag([1.0, 1.0, -1.0, 1.0])).tolist()
    _raises(tmp_path, doc, "camera_poses[2]", "reflection")


def test_nan_and_null_and_types(tmp_path: Path) -> None:
    doc = _good()
    doc["hand_poses"][1][0][3] = float("nan")
    _raises(tmp_path, doc, "hand_poses[1][0][3]", "finite")  # json.dumps writes NaN, Python's json reads it
    doc = _good()
    doc["camera_poses"][0][2][1] = None
    _raises(tmp_path, doc, "camera_poses[0][2][1]", "number")
    doc = _good()
    doc["hand_poses"][0] = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    _raises(tmp_path, doc, "hand_poses[0]", "list of 4")


def test_counts(tmp_path: Path) -> None:
    doc = _good()
    doc["camera_poses"] = doc["camera_poses"][:4]
    _raises(tmp_path, doc, "camera_poses", "mismatched station counts: hand_poses has 5, camera_poses has 4")
    doc = _good()
    doc["hand_poses"] = doc["hand_poses"][:2]
    doc["camera_poses"] = doc["camera_poses"][:2]
    _raises(tmp_path, doc, "hand_poses", "at least 3 stations")
    pts = handeye_to_dict(make_random_session(4, seed=5, measurement="points"))
    pts["observed_points"][2] = pts["observed_points"][2][:-1]
    _raises(tmp_path, pts, "observed_points[2]", "expected 99 entries")
    pts = handeye_to_dict(make_random_session(4, seed=5, measurement="points"))
    pts["observed_points"][1] = [None] * 97 + pts["observed_points"][1][97:]
    _raises(tmp_path, pts, "observed_points[1]", "sees 2 points")


def test_structure_errors(tmp_path: Path) -> None:
    doc = _good()
    doc["setup"] = "eye_on_hand"
    _raises(tmp_path, doc, "setup", "eye_in_hand")
    doc = _good()
    doc["camera_pose"] = doc.pop("camera_poses")
    _raises(tmp_path, doc, "camera_pose", "unknown key 'camera_pose' \\(did you mean 'camera_poses'\\?\\)")
    doc = _good()
    del doc["camera_poses"]
    _raises(tmp_path, doc, None, "missing camera measurements")
    doc = _good()
    doc["sigmas"] = {"rot_deg": -1}
    _raises(tmp_path, doc, "sigmas.rot_deg", "> 0")
    doc = _good()
    doc["sigmas"] = {"rot": 1}
    _raises(tmp_path, doc, "sigmas.rot", "unknown key 'rot'.*accepted in sigmas: rot_deg, trans_m, hand_rot_deg")
    _raises(tmp_path, [1, 2], None, "JSON object")


@pytest.mark.parametrize(
    ("mutate", "field", "match"),
    [
        # a sigma given at the top level instead of inside sigmas
        (
            lambda d: d.update(rot_deg=0.1),
            "rot_deg",
            "'rot_deg' does not belong at the top level: it belongs inside sigmas",
        ),
        # a top-level key inside sigmas
        (lambda d: d["sigmas"].update(setup="eye_in_hand"), "sigmas.setup", "it belongs at the top level of the file"),
        (lambda d: d.update(X=d["truth"]["X"]), "X", "it belongs inside truth"),
        (lambda d: d["truth"].update(camera_poses=[]), "truth.camera_poses", "belongs at the top level"),
        (
            lambda d: d["truth"].update(Z=1),
            "truth.Z",
            "unknown key 'Z'; accepted in truth: X, Y, hand_poses, outliers$",
        ),
    ],
)
def test_misplaced_and_unknown_keys_name_their_path(tmp_path: Path, mutate: Any, field: str, match: str) -> None:
    doc = _good()
    assert "truth" in doc and "sigmas" in doc
    mutate(doc)
    err = _raises(tmp_path, doc, field, match)
    assert "accepted" in str(err)


def test_missing_file_and_bad_json(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="file not found") as ei:
        load_handeye_json(tmp_path / "nope.json")
    assert ei.value.path == str(tmp_path / "nope.json")
    err = _raises(tmp_path, '{\n  "setup": "eye_in_hand",\n  "hand_poses": [1, 2,]\n}\n', None, "invalid JSON")
    assert err.line == 3 and ":3" in str(err)


def test_save_is_atomic(tmp_path: Path) -> None:
    p = tmp_path / "out.json"
    p.write_text("old")
    d = make_random_session(3, seed=6)
    bad = HandEyeData(
        setup=d.setup, T_base_hand=d.T_base_hand, T_cam_target=np.where(np.eye(4) > 0, np.inf, d.T_cam_target)
    )
    with pytest.raises(ValueError):
        save_handeye_json(bad, p)  # inf cannot be written as JSON
    assert p.read_text() == "old" and sorted(x.name for x in tmp_path.iterdir()) == ["out.json"]
    save_handeye_json(d, p)
    assert load_handeye_json(p).n_stations == 3
