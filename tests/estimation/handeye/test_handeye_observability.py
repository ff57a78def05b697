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
