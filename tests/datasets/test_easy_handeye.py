"""easy_handeye2 ``.samples`` files: written here from exact synthetic sessions in easy_handeye2's layout."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calgraph.datasets.easy_handeye import read_easy_handeye_samples
from calgraph.datasets.handeye_synth import make_random_session
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import invert_transform, pose_error, quat_xyzw_from_matrices
from calgraph.estimation.handeye.data import HandEyeSigmas
from calgraph.estimation.jobs.handeye import handeye

yaml = pytest.importorskip("yaml")


def _tf(T: np.ndarray) -> dict[str, Any]:
    q = quat_xyzw_from_matrices(T[:3, :3])
    return {
        "translation": dict(zip("xyz", (float(v) for v in T[:3, 3]), strict=True)),
        "rotation": dict(zip("xyzw", (float(v) for v in q), strict=True)),
    }


def _write(path: Path, setup: str, calibration_type: str, seed: int = 5) -> Any:
    """easy_handeye2's sampler: robot = T_base_effector (eye-in-hand) or T_effector_base (eye-on-base)."""
    data = make_random_session(8, setup, sigmas=HandEyeSigmas(0, 0, 0, 0, 0, 0), seed=seed)
    assert data.T_cam_target is not None
    samples = []
    for H, C in zip(data.T_base_hand, data.T_cam_target, strict=True):
        robot = H if setup == "eye_in_hand" else invert_transform(H)
        samples.append({"robot": _tf(robot), "tracking": _tf(C)})
    params = {"name": "t", "calibration_type": calibration_type, "robot_base_frame": "base"}
    path.write_text(yaml.safe_dump({"parameters": params, "samples": samples}, sort_keys=False))
    return data


@pytest.mark.parametrize(("setup", "kind"), [("eye_in_hand", "eye_in_hand"), ("eye_to_hand", "eye_on_base")])
def test_samples_file_round_trip_and_solve(tmp_path: Path, setup: str, kind: str) -> None:
    p = tmp_path / "session.samples"
    data = _write(p, setup, kind)
    got = read_easy_handeye_samples(p)
    assert got.setup == setup
    np.testing.assert_allclose(got.T_base_hand, data.T_base_hand, atol=1e-12)
    np.testing.assert_allclose(got.T_cam_target, data.T_cam_target, atol=1e-12)
    out = handeye(input=str(p))
    assert out["residual"] == "pose" and out["setup"] == setup
    er, et = pose_error(np.asarray(out["X"]), data.truth.X)
    assert np.degrees(er) < 1e-6 and et < 1e-8


def test_empty_calibration_type_needs_the_setup(tmp_path: Path) -> None:
    p = tmp_path / "s.samples"
    data = _write(p, "eye_in_hand", "")
    with pytest.raises(InputError, match="calibration_type is empty") as ei:
        read_easy_handeye_samples(p)
    assert ei.value.path == str(p)
    out = handeye(input=str(p), setup="eye_in_hand")
    er, _ = pose_error(np.asarray(out["X"]), data.truth.X)
    assert np.degrees(er) < 1e-6
    _write(p, "eye_in_hand", "eye_in_hand")
    with pytest.raises(InputError, match="the file says 'eye_in_hand', not 'eye_to_hand'"):
        read_easy_handeye_samples(p, "eye_to_hand")


@pytest.mark.parametrize(
    ("text", "match", "field"),
    [
        ("samples: 3\n", "'samples' list", "samples"),
        ("parameters: {calibration_type: eye_somewhere}\nsamples: []\n", "expected one of", "calibration_type"),
        ("parameters: {calibration_type: eye_in_hand}\nsamples: [1]\n", "robot and tracking", "samples[0]"),
        (
            "parameters: {calibration_type: eye_in_hand}\nsamples:\n- robot: {translation: {x: 0, y: 0}}\n",
            "translation",
            "samples[0].robot",
        ),
        (
            "parameters: {calibration_type: eye_in_hand}\nsamples:\n- robot: {translation: {x: 0, y: 0, z: 0}, "
            "rotation: {x: 0, y: 0, z: 0, w: 3}}\n",
            "unit quaternion",
            "samples[0].robot",
        ),
    ],
)
def test_bad_samples_files(tmp_path: Path, text: str, match: str, field: str) -> None:
    p = tmp_path / "bad.samples"
    p.write_text(text)
    with pytest.raises(InputError, match=match) as ei:
        read_easy_handeye_samples(p)
    assert ei.value.field == field and ei.value.path == str(p)


def test_not_yaml_names_the_line(tmp_path: Path) -> None:
    p = tmp_path / "bad.samples"
    p.write_text("samples:\n  - robot: [1, 2\n  - x\n")
    with pytest.raises(InputError, match="not valid YAML") as ei:
        read_easy_handeye_samples(p)
    assert ei.value.line is not None
