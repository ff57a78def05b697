"""Chessboard corner ordering (flipped and mirrored detections are canonicalised) and board pose by PnP."""

from __future__ import annotations

import numpy as np
import pytest

from calgraph.datasets.handeye_synth import make_random_session
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import (
    PinholeCamera,
    invert_transform,
    project_points,
    rotation_about,
    rotation_angle,
    transform_from_rt,
)
from calgraph.estimation.handeye.data import HandEyeSigmas
from calgraph.perception.chessboard import (
    Chessboard,
    _mirror,
    canonicalise_board_orderings,
    motion_angle_residuals,
    pnp_pose,
    solve_pnp,
)


def test_canonicalise_restores_flipped_and_mirrored_orderings() -> None:
    sig = HandEyeSigmas(hand_rot_rad=np.deg2rad(0.05), hand_trans_m=5e-4, pixel_px=0.3)
    d = make_random_session(15, sigmas=sig, seed=21, measurement="pixels", min_visible_fraction=1.0)
    board = Chessboard()
    px = d.pixels.copy()
    flip = np.zeros(15, dtype=bool)
    flip[[2, 5, 11]] = True
    mir = np.zeros(15, dtype=bool)
    mir[[5, 7]] = True
    for i in range(15):
        if mir[i]:
            px[i] = px[i][_mirror(board)]
        if flip[i]:
            px[i] = px[i][::-1]
    out, C, mirrored, flipped, resid = canonicalise_board_orderings(d.T_base_hand, px, d.K, d.dist, board)
    np.testing.assert_array_equal(out, d.pixels)  # every station back in the generator's order
    np.testing.assert_array_equal(mirrored, mir)
    np.testing.assert_array_equal(flipped, flip)
    assert np.rad2deg(resid).max() < 0.5
    C_true = [invert_transform(d.truth.X) @ invert_transform(H) @ d.truth.Y for H in d.truth.T_base_hand]
    for c, ct in zip(C, C_true, strict=True):
        assert np.rad2deg(rotation_angle(c[:3, :3].T @ ct[:3, :3])) < 0.5  # PnP of 0.3 px noise


def test_solve_pnp_recovers_an_exact_pose_and_refuses_fewer_than_four_points() -> None:
    cam = PinholeCamera()
    board = Chessboard()
    T = transform_from_rt(rotation_about([1.0, 0.2, 0.0], 0.4), np.array([-0.05, -0.08, 0.5]))
    p_cam = (T @ np.c_[board.points, np.ones(len(board.points))].T).T[:, :3]
    px = project_points(p_cam, cam.K, cam.dist)
    px[:7] = np.nan  # unseen corners are left out
    got = solve_pnp(board.points, px, cam.K, np.asarray(cam.dist, dtype=float))
    assert got is not None and np.abs(got - T).max() < 1e-6
    T2, rms = pnp_pose(board.points, px, cam.K, cam.dist)
    assert np.array_equal(T2, got) and rms < 1e-6
    few = np.full_like(px, np.nan)
    few[:3] = px[10:13]
    assert solve_pnp(board.points, few, cam.K, np.asarray(cam.dist, dtype=float)) is None
    with pytest.raises(InputError, match="PnP needs >= 4 points, got 3"):
        pnp_pose(board.points, few, cam.K, cam.dist)


def test_motion_angle_residuals_single_out_an_inconsistent_station() -> None:
    d = make_random_session(10, sigmas=HandEyeSigmas(0, 0, 0, 0, 0, 0), seed=5)
    assert d.T_cam_target is not None
    assert motion_angle_residuals(d.T_base_hand, d.T_cam_target).max() < 1e-6
    C = d.T_cam_target.copy()
    C[4] = C[4] @ transform_from_rt(rotation_about([0.0, 0.0, 1.0], np.pi), np.zeros(3))  # a 180 deg flip
    r = motion_angle_residuals(d.T_base_hand, C)
    assert int(np.argmax(r)) == 4 and r[4] > 0.1 and np.delete(r, 4).max() < 1e-6
