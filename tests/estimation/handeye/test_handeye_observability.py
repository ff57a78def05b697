"""Observability: degenerate motions are refused and named, weak axes flagged."""

from __future__ import annotations

import numpy as np
import pytest
from handeye_sim import make_session, random_pose

from calgraph.estimation.errors import DegenerateError
from calgraph.estimation.geometry import invert_transform, so3_exp, transform_from_rt
from calgraph.estimation.handeye import (
    analyse_observability,
    calibrate,
)
from calgraph.estimation.handeye.data import HandEyeData


def _one_axis_session(pure_translation: bool = False) -> HandEyeData:
    rng = np.random.default_rng(3)
    X = random_pose(rng, trans=0.1)
    Y = random_pose(rng, trans=1.0)
    H = []
    for _ in range(8):
        th = 0.0 if pure_translation else rng.uniform(-1, 1)
        H.append(transform_from_rt(so3_exp(np.array([0.0, 0.0, th])), rng.uniform(-0.3, 0.3, 3)))
    Ha = np.stack(H)
    B = np.stack([invert_transform(X) @ invert_transform(h) @ Y for h in Ha])
    return HandEyeData(setup="eye_in_hand", T_base_hand=Ha, T_cam_target=B)


def test_rotations_about_one_axis_are_refused() -> None:
    data = _one_axis_session()
    with pytest.raises(DegenerateError, match=r"translation of X along the rotation axis \[0\.0, 0\.0, [-]?1\.0\]"):
        calibrate(data)


def test_jacobian_rank_names_the_null_direction() -> None:
    # the SVD alone (without the motion test) finds the one null direction: X's translation
    # along the rotation axis (expressed in the camera frame), coupled with Y's translation
    data = _one_axis_session()
    rng = np.random.default_rng(3)
    X = random_pose(rng, trans=0.1)
    Y = random_pose(rng, trans=1.0)
    obs = analyse_observability(data, X, Y, raise_on_degenerate=False)
    assert obs.rank == 11
    assert obs.singular_values[-1] < 1e-8 * obs.singular_values[0]
    assert obs.unobservable[0].startswith("translation of X along")
    axis_cam = X[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    got = np.array(eval(obs.unobservable[0].split("along ")[1].split(" coupled")[0]))
    assert abs(abs(got @ axis_cam) - 1) < 1e-2


def test_full_data_is_observable() -> None:
    data = make_session(16, 10)
    assert data.truth is not None
    obs = analyse_observability(data, data.truth.X, data.truth.Y)
    assert obs.rank == 12 and not obs.unobservable and np.isfinite(obs.condition_number)


def test_pure_translations_are_refused() -> None:
    with pytest.raises(DegenerateError, match="pure translations"):
        calibrate(_one_axis_session(pure_translation=True))


def test_weakly_excited_axis_is_named() -> None:
    # rotations mostly about the hand z axis with a 3 deg wobble: observable (not refused), but the
    # translation of X along the camera axis that maps to hand z is flagged as weak
    rng = np.random.default_rng(0)
    X = transform_from_rt(np.eye(3), np.array([0.05, 0.0, 0.1]))
    Y = random_pose(rng, trans=1.0)
    H = np.stack(
        [
            transform_from_rt(so3_exp(np.array([*rng.normal(0, 0.05, 2), t])), rng.normal(size=3) * 0.3)
            for t in np.linspace(-1, 1, 10)
        ]
    )
    B = np.stack([invert_transform(X) @ invert_transform(h) @ Y for h in H])
    res = calibrate(HandEyeData("eye_in_hand", H, T_cam_target=B))
    assert res.observability is not None and res.observability.rank == 12
    assert any(w.startswith("translation of X along z") for w in res.observability.weak)
    assert res.sigma_trans_m is not None and res.sigma_trans_m[2] > 5 * np.median(res.sigma_trans_m)


def _session_rotating_about(
    axes_and_angles: list[tuple[list[float], float]], setup: str = "eye_in_hand"
) -> HandEyeData:
    """Exact stations whose hand rotations (from the first) are ``angle`` about ``axis`` (hand frame)."""
    rng = np.random.default_rng(7)
    X = random_pose(rng, trans=0.1)
    Y = random_pose(rng, trans=1.0)
    H0 = random_pose(rng, trans=0.5)
    H = [H0]
    for axis, angle in axes_and_angles:
        a = np.asarray(axis, dtype=float)
        step = transform_from_rt(so3_exp(angle * a / np.linalg.norm(a)), rng.normal(size=3) * 0.1)
        H.append(H0 @ step)
    Hs = np.stack(H)
    if setup == "eye_in_hand":
        B = np.stack([invert_transform(X) @ invert_transform(h) @ Y for h in Hs])
    else:  # Y = T_hand_target, X = T_base_cam: T_cam_target = X^-1 H Y
        B = np.stack([invert_transform(X) @ h @ Y for h in Hs])
    return HandEyeData(setup, Hs, T_cam_target=B)


def test_motion_advice_names_the_missing_axes() -> None:
    from calgraph.estimation.handeye.observability import check_motion_spread, motion_advice

    # every rotation about hand z: x and y are missing, and the advice says so in the hand frame
    adv = motion_advice(_session_rotating_about([([0, 0, 1], t) for t in (0.3, 0.6, -0.4, 0.9)]))
    assert adv.degenerate and adv.missing == (1, 2) and adv.frame == "hand"
    assert abs(abs(adv.axes[0, 2]) - 1) < 1e-9
    assert np.allclose(np.abs(adv.axes[1:, 2]), 0, atol=1e-9)  # the missing axes lie across z
    assert "about one axis, hand z" in adv.message and "across it" in adv.message
    with pytest.raises(DegenerateError, match="about one axis, hand z"):
        check_motion_spread(_session_rotating_about([([0, 0, 1], t) for t in (0.3, 0.6, -0.4, 0.9)]))
    # pure translations: everything is missing
    adv = motion_advice(_session_rotating_about([([0, 0, 1], 0.0)] * 4))
    assert adv.missing == (0, 1, 2) and "pure translations" in adv.message
    # about z and, a little, about x (4 deg at one station): weak, named hand x
    adv = motion_advice(_session_rotating_about([([0, 0, 1], 0.5), ([0, 0, 1], -0.5), ([1, 0, 0], np.radians(4))]))
    assert not adv.degenerate and adv.weak == (1,)
    assert (
        "mostly about hand z" in adv.message
        and "add stations that turn the hand by 15-30 deg about hand x" in adv.message
    )
    # two well-separated axes: determined, nothing to add; eye-to-hand motions are named in the base frame
    adv = motion_advice(
        _session_rotating_about([([0, 0, 1], 0.5), ([0, 1, 0], 0.5), ([1, 0, 0], -0.4)], setup="eye_to_hand")
    )
    assert not adv.degenerate and not adv.weak and adv.frame == "base" and "X is determined" in adv.message


def test_the_job_reports_the_motion_advice_before_the_solve() -> None:
    from calgraph.estimation.jobs.handeye import handeye

    lines: list[str] = []
    out = handeye(stations=12, log=lines.append)
    assert out["motion"]["missing_axes"] == [] and len(out["motion"]["spread_deg"]) == 3
    i = next(k for k, s in enumerate(lines) if s.startswith("handeye: motions:"))
    assert "X is determined" in lines[i]
