"""Real-data loaders: file readers, image-folder and ChArUco sessions, and the shared sessions."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from calgraph import datasets
from calgraph.datasets.handeye_real import (
    load_charuco_session,
    load_image_session,
    read_camera_info,
    read_pose_file,
    read_pose_stream,
)
from calgraph.datasets.handeye_synth import sample_views, session_from_views
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import (
    PinholeCamera,
    invert_transform,
    quat_wxyz_from_matrix,
    rotation_about,
    rotation_angle,
    transform_from_rt,
)
from calgraph.estimation.handeye.consistency import target_spread
from calgraph.estimation.handeye.data import HandEyeData, HandEyeSigmas
from calgraph.estimation.handeye.opencv import HAND_EYE_METHODS, opencv_hand_eye
from calgraph.estimation.handeye.time_offset import estimate_time_offset
from calgraph.perception.chessboard import CharucoBoard, Chessboard, canonicalise_board_orderings


def test_read_camera_info(tmp_path: Path) -> None:
    p = tmp_path / "camera_info.yaml"
    p.write_text(
        "image_width: 640\nimage_height: 480\ncamera_name: x\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
        "  data: [500.0, 0.0, 320.5, 0.0, 501.0,\n    240.0, 0.0, 0.0, 1.0]\ndistortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.1, 0.01, 0.001, -0.002, 0.0]\n"
    )
    ci = read_camera_info(p)
    np.testing.assert_array_equal(ci.K, [[500.0, 0, 320.5], [0, 501.0, 240.0], [0, 0, 1]])
    np.testing.assert_array_equal(ci.dist, [-0.1, 0.01, 0.001, -0.002, 0.0])
    assert ci.image_size == (640, 480)
    p.write_text("image_width: 640\nimage_height: 480\n")
    with pytest.raises(InputError, match="camera_matrix") as ei:
        read_camera_info(p)
    assert ei.value.path == str(p)


def test_read_pose_file(tmp_path: Path) -> None:
    p = tmp_path / "000_pose.csv"
    T = transform_from_rt(rotation_about([1, 2, 3], 0.4), [0.1, 0.2, 0.3])
    p.write_text("\n".join(" ".join(repr(float(v)) for v in row) for row in T))
    np.testing.assert_allclose(read_pose_file(p), T, atol=1e-15)
    T[0, 0] += 0.01
    p.write_text("\n".join(" ".join(repr(float(v)) for v in row) for row in T))
    with pytest.raises(InputError, match="not orthonormal") as ei:
        read_pose_file(p)
    assert ei.value.path == str(p)
    p.write_text("1 0 0\n0 1 0\n0 0 1\n")
    with pytest.raises(InputError, match="4 rows"):
        read_pose_file(p)


def test_read_pose_stream_sorts_dedups_and_names_bad_lines(tmp_path: Path) -> None:
    rows = []
    for t, ang in ((2.0, 0.2), (1.0, 0.1), (1.0, 0.9), (3.0, 0.3)):
        q = quat_wxyz_from_matrix(rotation_about([0, 1, 0], ang))
        rows.append(f"{t}, 0.1, 0.2, {ang}, {q[1]}, {q[2]}, {q[3]}, {q[0]}")
    zp = tmp_path / "s.zip"
    with zipfile.ZipFile(zp, "w") as z:
        z.writestr("d/a.csv", "\n".join(rows) + "\n")
        z.writestr("d/bad.csv", rows[0] + "\n1.5, 0.1, 0.2\n")
    t, T = read_pose_stream(zp, "d/a.csv")
    assert t.tolist() == [1.0, 2.0, 3.0]
    np.testing.assert_allclose(T[0][:3, :3], rotation_about([0, 1, 0], 0.1), atol=1e-12)  # first of the duplicates
    np.testing.assert_allclose(T[2][:3, 3], [0.1, 0.2, 0.3])
    with pytest.raises(InputError, match="8 finite numbers") as ei:
        read_pose_stream(zp, "d/bad.csv")
    assert ei.value.line == 2
    with pytest.raises(InputError, match="no member"):
        read_pose_stream(zp, "d/none.csv")


@pytest.mark.slow
def test_st_handeye_calib_a(shared_datasets: Path) -> None:
    from calgraph.datasets.handeye_real import _calib_a_session

    s = _calib_a_session()
    d = datasets.load("st_handeye_calib_a")
    assert d.n_stations == 22 and s.skipped == [] and np.array_equal(d.pixels, s.data.pixels)
    assert d.pixels.shape == (22, 99, 2) and np.isfinite(d.pixels).all()
    assert s.reprojection_rms_px.max() < 0.5  # every kept detection is sub-pixel consistent with PnP
    assert s.angle_residual_deg.max() < 2.0  # and every ordering agrees with the hand motions
    # OpenCV's methods on the canonicalised session: target-in-base spread of a few mm / below a degree
    for m in HAND_EYE_METHODS:
        sp = target_spread(d, opencv_hand_eye(d, m))
        assert sp.rot_rms_deg < 1.0 and sp.trans_rms_m < 0.010, m
    # a station re-ordered by 180 deg is put back
    px = d.pixels.copy()
    px[4] = px[4][::-1]
    out, _, _, flipped, _ = canonicalise_board_orderings(d.T_base_hand, px, d.K, d.dist)
    assert flipped.tolist() == [i == 4 for i in range(22)]
    np.testing.assert_array_equal(out, d.pixels)
    # the wrong hand-pose direction is far worse (the file holds T_base_hand)
    inv = HandEyeData("eye_in_hand", np.stack([invert_transform(h) for h in d.T_base_hand]), d.T_cam_target)
    assert target_spread(inv, opencv_hand_eye(inv, "tsai")).rot_rms_deg > 5.0


@pytest.mark.parametrize(("name", "max_deg", "max_mm"), [("ethz_real", 1.0, 6.0), ("ethz_sim", 0.5, 3.0)])
def test_ethz_streams(shared_datasets: Path, name: str, max_deg: float, max_mm: float) -> None:
    d = datasets.load(name)
    assert 30 <= d.n_stations <= 60
    sp = target_spread(d, opencv_hand_eye(d, "tsai"))
    assert sp.rot_rms_deg < max_deg and sp.trans_rms_m < max_mm * 1e-3
    # frame directions: taking the camera stream as T_cam_target (no inversion) is far worse
    raw = HandEyeData("eye_in_hand", d.T_base_hand, np.stack([invert_transform(c) for c in d.T_cam_target]))
    bad = target_spread(raw, opencv_hand_eye(raw, "tsai"))
    assert bad.trans_rms_m > 5 * sp.trans_rms_m


def test_ethz_real_time_offset(shared_datasets: Path) -> None:
    from calgraph.datasets.handeye_real import _ETHZ, handeye_shared_dir, load_ethz

    zp = handeye_shared_dir() / "ethz" / _ETHZ["real"][0]
    th, H = read_pose_stream(zp, _ETHZ["real"][1])
    tc, C = read_pose_stream(zp, _ETHZ["real"][2])
    offset = estimate_time_offset(th, H, tc, C)
    assert -0.025 < offset < -0.008  # about -16 ms: the camera stamps lag the hand stamps
    auto = load_ethz("real")
    zero = load_ethz("real", time_offset_s=0.0)
    s_auto = target_spread(auto, opencv_hand_eye(auto, "tsai"))
    s_zero = target_spread(zero, opencv_hand_eye(zero, "tsai"))
    assert s_auto.trans_rms_m < s_zero.trans_rms_m  # the estimated offset makes the session more consistent


def _render(board_img: np.ndarray, px_per_m: float, origin_px: float, T_cam_target: np.ndarray, K: np.ndarray):
    """Camera image (720, 1280) of a board picture: pixel (u, v) shows target point ((u - o)/s, (v - o)/s, 0)."""
    import cv2

    A = np.array([[1 / px_per_m, 0, -origin_px / px_per_m], [0, 1 / px_per_m, -origin_px / px_per_m], [0, 0, 1]])
    P = K @ np.c_[T_cam_target[:3, :2], T_cam_target[:3, 3]]
    img = cv2.warpPerspective(board_img, P @ A, (1280, 720), flags=cv2.INTER_AREA, borderValue=110)
    return cv2.GaussianBlur(img, (3, 3), 0.6)


def _chessboard_picture(board: Chessboard, px_per_m: float, margin_px: int) -> tuple[np.ndarray, float]:
    s = board.square_m * px_per_m
    w, h = int(round((board.cols + 1) * s)) + 2 * margin_px, int(round((board.rows + 1) * s)) + 2 * margin_px
    img = np.full((h, w), 255, np.uint8)
    for r in range(board.rows + 1):
        for c in range(board.cols + 1):
            if (r + c) % 2 == 0:
                y0, x0 = int(round(margin_px + r * s)), int(round(margin_px + c * s))
                img[y0 : int(round(margin_px + (r + 1) * s)), x0 : int(round(margin_px + (c + 1) * s))] = 0
    return img, margin_px + s - 0.5  # the first inner corner (target origin); pixel centres are integers


def _write_session(folder: Path, d: HandEyeData, images: list[np.ndarray], pose_suffix: str, K: np.ndarray) -> None:
    import cv2

    folder.mkdir()
    (folder / "camera_info.yaml").write_text(
        "image_width: 1280\nimage_height: 720\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
        f"  data: [{', '.join(repr(float(v)) for v in K.ravel())}]\ndistortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.0, 0.0, 0.0, 0.0, 0.0]\n"
    )
    for i, (H, img) in enumerate(zip(d.T_base_hand, images, strict=True)):
        cv2.imwrite(str(folder / f"{i:03d}_image.png"), img)
        (folder / f"{i:03d}{pose_suffix}").write_text("\n".join(" ".join(repr(float(v)) for v in row) for row in H))


def test_image_session_end_to_end_on_rendered_chessboards(tmp_path: Path) -> None:
    cam = PinholeCamera(dist=(0.0, 0.0, 0.0, 0.0, 0.0))
    rng = np.random.default_rng(31)
    # rolls up to 180 deg: upside-down views, which the detector reports in the reversed order
    views = sample_views(8, rng, camera=cam, min_visible_fraction=1.0, distance_m=(0.4, 0.6), max_roll_deg=180.0)
    X0 = transform_from_rt(rotation_about([0.2, 1, 0], 0.4), [0.04, -0.03, 0.07])
    Y0 = transform_from_rt(rotation_about([0, 0, 1], 2.0), [0.6, 0.05, 0.0])
    d = session_from_views(
        views,
        setup="eye_in_hand",
        X=X0,
        Y=Y0,
        rng=rng,
        sigmas=HandEyeSigmas(0, 0, 0, 0, 0, 0),
        measurement="pixels",
        camera=cam,
    )
    board = Chessboard()
    pic, origin = _chessboard_picture(board, 3000.0, 60)
    C_true = [invert_transform(d.truth.X) @ invert_transform(H) @ d.truth.Y for H in d.truth.T_base_hand]
    _write_session(tmp_path / "s", d, [_render(pic, 3000.0, origin, C, cam.K) for C in C_true], "_pose.csv", cam.K)
    s = load_image_session(tmp_path / "s", image_suffix="_image.png")
    assert s.stations == [f"{i:03d}" for i in range(8)] and s.skipped == []
    assert s.flipped.any()  # the ordering was really exercised
    # detector + canonical ordering vs the true projections: unbiased, sub-pixel (the picture's square edges are
    # rounded to whole pixels, which alone costs ~0.15 px)
    # of the two consistent global orders the loader keeps the one with the board x axis to the image's right
    C_true = np.stack(C_true)
    expected = d.pixels if C_true[:, 0, 0].sum() > 0 else d.pixels[:, ::-1]
    e = (s.data.pixels - expected).reshape(-1, 2)
    assert np.abs(e.mean(axis=0)).max() < 0.05
    assert np.median(np.linalg.norm(e, axis=1)) < 0.25 and np.linalg.norm(e, axis=1).max() < 0.8
    X = opencv_hand_eye(s.data, "park")
    assert np.rad2deg(rotation_angle(X[:3, :3].T @ d.truth.X[:3, :3])) < 0.1
    assert np.linalg.norm(X[:3, 3] - d.truth.X[:3, 3]) < 2e-3


def test_charuco_session_end_to_end_on_rendered_boards(tmp_path: Path) -> None:
    cam = PinholeCamera(dist=(0.0, 0.0, 0.0, 0.0, 0.0))
    board = CharucoBoard((5, 7), 0.03, 0.022)
    rng = np.random.default_rng(5)
    grid = Chessboard(cols=4, rows=6, square_m=0.03)  # the ChArUco inner corners, for view sampling
    views = sample_views(6, rng, board=grid, camera=cam, min_visible_fraction=1.0, distance_m=(0.35, 0.5))
    # the charuco frame has its origin at the board corner: shift the sampled views by one square
    shift = transform_from_rt(np.eye(3), [0.03, 0.03, 0.0])
    views = np.stack([shift @ v for v in views])
    d = session_from_views(
        views,
        setup="eye_in_hand",
        X=transform_from_rt(rotation_about([1, 0, 0], 0.2), [0.05, 0.0, 0.08]),
        Y=transform_from_rt(rotation_about([0, 0, 1], 0.5), [0.6, 0.1, 0.0]),
        rng=rng,
        sigmas=HandEyeSigmas(0, 0, 0, 0, 0, 0),
        camera=cam,
        board=grid,
    )
    ppm, margin = 3000.0, 40
    pic = board.opencv().generateImage(
        (int(5 * 0.03 * ppm) + 2 * margin, int(7 * 0.03 * ppm) + 2 * margin), marginSize=margin
    )
    C_true = [invert_transform(v) for v in views]
    _write_session(tmp_path / "c", d, [_render(pic, ppm, margin, C, cam.K) for C in C_true], ".csv", cam.K)
    s = load_charuco_session(tmp_path / "c", board, image_suffix="_image.png")
    assert len(s.stations) == 6 and s.data.pixels.shape == (6, 24, 2)
    for C, Ct in zip(s.data.T_cam_target, C_true, strict=True):
        assert np.rad2deg(rotation_angle(C[:3, :3].T @ Ct[:3, :3])) < 0.2
        assert np.linalg.norm(C[:3, 3] - Ct[:3, 3]) < 2e-3
    assert s.angle_residual_deg.max() < 0.3
