"""Pose-stream time alignment: SLERP interpolation, association, clock-offset estimation."""

from __future__ import annotations

import numpy as np
import pytest

from calgraph.estimation.geometry import (
    invert_transform,
    rotation_about,
    rotation_angle,
    transform_from_rt,
)
from calgraph.estimation.handeye.time_offset import associate_streams, estimate_time_offset, interpolate_poses


def test_interpolation_is_slerp() -> None:
    T0 = transform_from_rt(np.eye(3), [0.0, 0.0, 0.0])
    T1 = transform_from_rt(rotation_about([0, 0, 1], np.pi / 2), [1.0, 2.0, 0.0])
    P, ok = interpolate_poses([0.0, 1.0], np.stack([T0, T1]), [0.25, 0.5, 1.5], max_gap_s=2.0)
    assert ok.tolist() == [True, True, False]
    np.testing.assert_allclose(
        P[0], transform_from_rt(rotation_about([0, 0, 1], np.pi / 8), [0.25, 0.5, 0]), atol=1e-12
    )
    np.testing.assert_allclose(P[1][:3, :3], rotation_about([0, 0, 1], np.pi / 4), atol=1e-12)
    assert not interpolate_poses([0.0, 1.0], np.stack([T0, T1]), [0.5], max_gap_s=0.5)[1][0]  # gap too large


def _trajectory(t: np.ndarray) -> np.ndarray:
    """A smooth hand trajectory with time-varying angular speed about changing axes."""
    out = []
    for s in t:
        R = rotation_about([0, 0, 1], 0.8 * np.sin(0.9 * s)) @ rotation_about([1, 0, 0], 0.5 * np.sin(1.7 * s + 1))
        out.append(transform_from_rt(R, [0.3 * np.sin(s), 0.2 * np.cos(0.5 * s), 0.5]))
    return np.stack(out)


def test_time_offset_and_association_recover_a_known_shift() -> None:
    X = transform_from_rt(rotation_about([1, 1, 0], 0.7), [0.05, -0.02, 0.1])
    Y = transform_from_rt(rotation_about([0, 0, 1], 0.3), [0.6, 0.0, 0.0])
    t_hand = np.arange(0.0, 30.0, 0.02)  # 50 Hz
    H = _trajectory(t_hand)
    true_offset = 0.037  # the camera clock runs 37 ms behind the hand clock
    t_cam_true = np.arange(0.5, 29.5, 1 / 30)
    C = np.stack([invert_transform(X) @ invert_transform(h) @ Y for h in _trajectory(t_cam_true)])  # T_cam_target
    t_cam = t_cam_true - true_offset
    est = estimate_time_offset(t_hand, H, t_cam, C)
    assert est == pytest.approx(true_offset, abs=2e-3)
    t, Ha, Cb = associate_streams(t_hand, H, t_cam, C, time_offset_s=true_offset)
    assert len(t) == len(t_cam)
    for h, c in zip(Ha[::50], Cb[::50], strict=True):  # SLERP at 50 Hz of a smooth motion: sub-mm, sub-0.01 deg
        E = invert_transform(Y) @ h @ X @ c
        assert np.rad2deg(rotation_angle(E[:3, :3])) < 0.01 and np.linalg.norm(E[:3, 3]) < 1e-3
    tn, Hn, _ = associate_streams(t_hand, H, t_cam, C, method="nearest", time_offset_s=true_offset, tolerance_s=0.005)
    assert 0 < len(tn) < len(t_cam)
    assert np.all(np.min(np.abs(t_hand[None, :] - tn[:, None]), axis=1) <= 0.005)
