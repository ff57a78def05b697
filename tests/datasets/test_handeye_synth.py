"""The synthetic hand/eye generator: exact equations, noise statistics, determinism, degeneracies."""

from __future__ import annotations

import cv2
import gtsam
import numpy as np
import pytest
from scipy import stats

from calgraph import datasets
from calgraph.datasets.handeye_synth import make_degenerate_session, make_random_session
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import PinholeCamera, invert_transform, project_points
from calgraph.estimation.handeye.data import HandEyeSigmas
from calgraph.perception.chessboard import Chessboard

EXACT = HandEyeSigmas(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _log(T: np.ndarray) -> np.ndarray:
    return np.asarray(gtsam.Pose3.Logmap(gtsam.Pose3(T)))


def _axis_angle(R: np.ndarray) -> tuple[np.ndarray, float]:
    w = np.asarray(gtsam.Rot3.Logmap(gtsam.Rot3(R)))
    a = float(np.linalg.norm(w))
    return w / a, a


def _chi2_ok(samples: np.ndarray, sigma: float, p: float = 1e-3) -> bool:
    """Two-sided chi-square test of ``sum(x^2)/sigma^2`` with ``samples.size`` degrees of freedom."""
    s = float(np.sum(samples**2) / sigma**2)
    dof = samples.size
    return bool(stats.chi2.ppf(p / 2, dof) < s < stats.chi2.ppf(1 - p / 2, dof))


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_pose_equation_exact_without_noise(setup: str) -> None:
    d = make_random_session(20, setup, sigmas=EXACT, seed=4)
    X, Y = d.truth.X, d.truth.Y
    assert d.T_cam_target is not None and d.n_stations == 20
    for H, C in zip(d.T_base_hand, d.T_cam_target, strict=True):
        if setup == "eye_in_hand":  # T_base_target = T_base_hand X T_cam_target
            np.testing.assert_allclose(H @ X @ C, Y, atol=1e-12)
        else:  # T_base_cam T_cam_target = T_base_hand T_hand_target
            np.testing.assert_allclose(X @ C, H @ Y, atol=1e-12)
    np.testing.assert_array_equal(d.T_base_hand, d.truth.T_base_hand)


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_points_equation_exact_without_noise(setup: str) -> None:
    d = make_random_session(15, setup, sigmas=EXACT, seed=5, measurement="points")
    X, Y = d.truth.X, d.truth.Y
    assert d.T_cam_target is None and d.target_points is not None and d.observed_points is not None
    P = np.c_[d.target_points, np.ones(len(d.target_points))]
    for H, obs in zip(d.T_base_hand, d.observed_points, strict=True):
        Q = np.c_[obs, np.ones(len(obs))]
        seen = np.isfinite(obs[:, 0])
        assert seen.mean() >= 0.75
        if setup == "eye_in_hand":
            np.testing.assert_allclose((H @ X @ Q[seen].T).T, (Y @ P[seen].T).T, atol=1e-12)
        else:
            np.testing.assert_allclose((X @ Q[seen].T).T, (H @ Y @ P[seen].T).T, atol=1e-12)


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_pixels_match_opencv_projection_and_pnp(setup: str) -> None:
    d = make_random_session(10, setup, sigmas=EXACT, seed=6, measurement="pixels")
    assert d.pixels is not None and d.K is not None and d.dist is not None and d.T_cam_target is not None
    assert d.image_size == (1280, 720)
    for i, (H, px) in enumerate(zip(d.truth.T_base_hand, d.pixels, strict=True)):
        if setup == "eye_in_hand":
            C = invert_transform(d.truth.X) @ invert_transform(H) @ d.truth.Y
        else:
            C = invert_transform(d.truth.X) @ H @ d.truth.Y
        rvec, _ = cv2.Rodrigues(C[:3, :3])
        ref, _ = cv2.projectPoints(d.target_points, rvec, C[:3, 3], d.K, d.dist)
        seen = np.isfinite(px[:, 0])
        np.testing.assert_allclose(px[seen], ref.reshape(-1, 2)[seen], atol=1e-9)
        # the PnP pose of exact pixels is the true pose
        np.testing.assert_allclose(d.T_cam_target[i], C, atol=1e-6)


def test_project_points_matches_opencv() -> None:
    rng = np.random.default_rng(0)
    P = np.c_[rng.uniform(-0.3, 0.3, (200, 2)), rng.uniform(0.3, 1.0, 200)]
    cam = PinholeCamera(dist=(-0.2, 0.05, 1e-3, -2e-3, 0.01))
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), cam.K, np.asarray(cam.dist))
    np.testing.assert_allclose(project_points(P, cam.K, cam.dist), ref.reshape(-1, 2), atol=1e-9)
    assert np.isnan(project_points(np.array([[0.1, 0.1, -1.0]]), cam.K, cam.dist)).all()


def test_pose_noise_statistics_match_sigmas() -> None:
    sig = HandEyeSigmas(
        hand_rot_rad=np.deg2rad(0.2), hand_trans_m=2e-3, cam_rot_rad=np.deg2rad(0.05), cam_trans_m=0.5e-3
    )
    d = make_random_session(300, "eye_in_hand", sigmas=sig, seed=11)
    # hand: T_meas = T_true Exp(xi)  ->  xi = Log(T_true^-1 T_meas)
    xi_h = np.stack([_log(invert_transform(t) @ m) for t, m in zip(d.truth.T_base_hand, d.T_base_hand, strict=True)])
    C_true = [invert_transform(d.truth.X) @ invert_transform(H) @ d.truth.Y for H in d.truth.T_base_hand]
    xi_c = np.stack([_log(invert_transform(t) @ m) for t, m in zip(C_true, d.T_cam_target, strict=True)])
    for k in range(3):
        assert _chi2_ok(xi_h[:, k], sig.hand_rot_rad)
        assert _chi2_ok(xi_h[:, 3 + k], sig.hand_trans_m)
        assert _chi2_ok(xi_c[:, k], sig.cam_rot_rad)
        assert _chi2_ok(xi_c[:, 3 + k], sig.cam_trans_m)
    # and a wrong sigma is rejected by the same test (the test can fail)
    assert not _chi2_ok(xi_h[:, 0], 1.2 * sig.hand_rot_rad)
    # zero-mean: |mean| within 4 standard errors
    assert np.all(np.abs(xi_h.mean(0)) < 4 * np.array([sig.hand_rot_rad] * 3 + [sig.hand_trans_m] * 3) / np.sqrt(300))


def test_point_and_pixel_noise_statistics() -> None:
    sig = HandEyeSigmas(point_m=2e-3, pixel_px=0.7, hand_rot_rad=0.0, hand_trans_m=0.0)
    dp = make_random_session(80, "eye_in_hand", sigmas=sig, seed=12, measurement="points")
    de = make_random_session(80, "eye_in_hand", sigmas=EXACT, seed=12, measurement="points")
    np.testing.assert_array_equal(np.isnan(dp.observed_points), np.isnan(de.observed_points))
    r = (dp.observed_points - de.observed_points).reshape(-1, 3)
    r = r[np.isfinite(r[:, 0])]
    for k in range(3):
        assert _chi2_ok(r[:, k], sig.point_m)
    dx = make_random_session(80, "eye_in_hand", sigmas=sig, seed=12, measurement="pixels")
    dxe = make_random_session(80, "eye_in_hand", sigmas=EXACT, seed=12, measurement="pixels")
    r = (dx.pixels - dxe.pixels).reshape(-1, 2)
    r = r[np.isfinite(r[:, 0])]
    for k in range(2):
        assert _chi2_ok(r[:, k], sig.pixel_px)


def test_determinism_by_seed() -> None:
    a = make_random_session(12, "eye_to_hand", seed=3, n_outliers=2, measurement="pixels")
    b = make_random_session(12, "eye_to_hand", seed=3, n_outliers=2, measurement="pixels")
    c = make_random_session(12, "eye_to_hand", seed=4, n_outliers=2, measurement="pixels")
    np.testing.assert_array_equal(a.T_base_hand, b.T_base_hand)
    np.testing.assert_array_equal(a.pixels, b.pixels)
    np.testing.assert_array_equal(a.truth.outliers, b.truth.outliers)
    assert not np.allclose(a.T_base_hand, c.T_base_hand)


def test_motions_are_well_excited() -> None:
    d = make_random_session(30, "eye_in_hand", sigmas=EXACT, seed=7)
    H = d.T_base_hand
    axes = []
    for i in range(len(H) - 1):
        axis, angle = _axis_angle((invert_transform(H[i]) @ H[i + 1])[:3, :3])
        assert np.deg2rad(15) - 1e-9 <= angle <= np.deg2rad(60) + 1e-9
        axes.append(axis)
    sv = np.linalg.svd(np.stack(axes), compute_uv=False) / np.sqrt(len(axes))
    assert sv.min() > 0.25  # rotation axes spread over all three directions


def test_outlier_stations_break_the_equation() -> None:
    d = make_random_session(20, "eye_in_hand", sigmas=EXACT, seed=8, n_outliers=3, outlier_rot_deg=4.0)
    assert d.truth.outliers is not None and d.truth.outliers.sum() == 3
    for H, C, bad in zip(d.T_base_hand, d.T_cam_target, d.truth.outliers, strict=True):
        err = invert_transform(d.truth.Y) @ H @ d.truth.X @ C
        angle = np.rad2deg(np.linalg.norm(_log(err)[:3]))
        assert angle == pytest.approx(4.0, abs=1e-9) if bad else angle < 1e-9


def test_unseen_points_are_nan_exactly_where_out_of_view() -> None:
    cam = PinholeCamera()
    d = make_random_session(
        30, "eye_in_hand", sigmas=EXACT, seed=9, measurement="pixels", distance_m=(0.15, 0.3), min_visible_fraction=0.3
    )
    assert np.isnan(d.pixels).any()  # close views cut the board
    for H, px in zip(d.truth.T_base_hand, d.pixels, strict=True):
        C = invert_transform(d.truth.X) @ invert_transform(H) @ d.truth.Y
        rvec, _ = cv2.Rodrigues(C[:3, :3])
        ref = cv2.projectPoints(d.target_points, rvec, C[:3, 3], cam.K, np.asarray(cam.dist))[0].reshape(-1, 2)
        inside = (ref[:, 0] >= 0) & (ref[:, 0] < 1280) & (ref[:, 1] >= 0) & (ref[:, 1] < 720)
        seen = np.isfinite(px[:, 0])
        assert np.all(inside[seen])  # every reported pixel is inside the image
        assert np.mean(seen[inside]) > 0.99  # and (almost) every in-image corner is reported


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_one_axis_degenerate_motion(setup: str) -> None:
    d = make_degenerate_session("one_axis", 8, setup, sigmas=EXACT, seed=1, axis_cam=(0.3, 0.2, 1.0))
    H, X = d.T_base_hand, d.truth.X
    a_cam = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    for i in range(1, len(H)):
        A = invert_transform(H[0]) @ H[i] if setup == "eye_in_hand" else H[0] @ invert_transform(H[i])
        axis, angle = _axis_angle(A[:3, :3])
        assert angle > np.deg2rad(5)
        expected = X[:3, :3] @ a_cam  # hand frame (eye-in-hand) or base frame (eye-to-hand)
        assert abs(abs(axis @ expected) - 1.0) < 1e-9  # all hand rotations about one (known) axis


def test_pure_translation_degenerate_motion() -> None:
    d = make_degenerate_session("pure_translation", 6, "eye_in_hand", sigmas=EXACT, seed=2)
    R0 = d.T_base_hand[0][:3, :3]
    for H in d.T_base_hand:
        np.testing.assert_allclose(H[:3, :3], R0, atol=1e-12)
    assert np.ptp(d.T_base_hand[:, :3, 3], axis=0).min() > 0.01


def test_registry_datasets() -> None:
    for name, setup in [
        ("handeye_synth", "eye_in_hand"),
        ("handeye_synth_eye_to_hand", "eye_to_hand"),
        ("handeye_synth_points", "eye_in_hand"),
        ("handeye_synth_pixels", "eye_in_hand"),
    ]:
        d = datasets.load(name, seed=2, n_stations=7)
        assert d.setup == setup and d.n_stations == 7 and d.truth is not None
        assert datasets.info(name).kind == "handeye"
    assert datasets.load("handeye_synth_points", seed=2, n_stations=5).observed_points.shape == (5, 99, 3)


def test_board_layout() -> None:
    b = Chessboard()
    assert b.points.shape == (99, 3)
    np.testing.assert_allclose(b.points[1] - b.points[0], [0.0202, 0, 0])  # along a row: x
    np.testing.assert_allclose(b.points[9] - b.points[0], [0, 0.0202, 0])  # next row: y


def test_bad_arguments() -> None:
    with pytest.raises(InputError, match="setup"):
        make_random_session(5, "eye_on_hand")
    with pytest.raises(InputError, match="measurement"):
        make_random_session(5, measurement="lidar")
    with pytest.raises(InputError, match="n_outliers"):
        make_random_session(5, n_outliers=6)
    with pytest.raises(InputError, match="kind"):
        make_degenerate_session("spiral")
