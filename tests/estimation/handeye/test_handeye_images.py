"""Hand/eye from an image folder: rendered chessboard sessions (truth known) and the shared real session."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calgraph.datasets.hand_poses import write_hand_poses
from calgraph.datasets.handeye_synth import make_random_session
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import PinholeCamera, pose_error, quat_xyzw_from_matrices
from calgraph.estimation.handeye.data import HandEyeSigmas
from calgraph.estimation.handeye.images import parse_board, session_from_images
from calgraph.estimation.jobs.handeye import handeye
from calgraph.perception.chessboard import CharucoBoard, Chessboard

cv2 = pytest.importorskip("cv2")

CAMERA = PinholeCamera(fx=600.0, fy=600.0, cx=319.5, cy=239.5, width=640, height=480, dist=(0.0, 0.0, 0.0, 0.0, 0.0))
BOARD = Chessboard(cols=7, rows=9, square_m=0.025)  # 8 x 10 squares: symmetric under a 180 deg turn
GREY = 128


def _texture(board: Chessboard, texels_per_square: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """The board image (one white square of margin) and the (3, 3) map texel (u, v, 1) -> board (x, y, 1), metres."""
    n_x, n_y = board.cols + 1, board.rows + 1  # squares
    t = texels_per_square
    img = np.full(((n_y + 2) * t, (n_x + 2) * t), 255, np.uint8)
    for j in range(n_y):
        for i in range(n_x):
            if (i + j) % 2 == 0:
                img[(j + 1) * t : (j + 2) * t, (i + 1) * t : (i + 2) * t] = 0
    s = board.square_m / t
    # texel u covers [u, u + 1) of the texture, its centre is u + 0.5; inner corner (0, 0) is at texel edge 2t
    A = np.array([[s, 0, (0.5 - 2 * t) * s], [0, s, (0.5 - 2 * t) * s], [0, 0, 1.0]])
    return img, A


def _render(T_cam_target: np.ndarray, board: Chessboard, supersample: int = 4) -> np.ndarray:
    """A grey image of the board seen from ``T_cam_target`` through :data:`CAMERA` (no distortion).

    Drawn at ``supersample`` times the resolution (pixel centres: ``U = s u + (s - 1) / 2``) and
    box-filtered down, so edges are area-weighted as a sensor sees them.
    """
    tex, A = _texture(board)
    m = supersample
    K = np.array([[CAMERA.fx, 0, CAMERA.cx], [0, CAMERA.fy, CAMERA.cy], [0, 0, 1.0]])
    S = np.array([[m, 0, (m - 1) / 2], [0, m, (m - 1) / 2], [0, 0, 1.0]])
    H = S @ K @ np.c_[T_cam_target[:3, :2], T_cam_target[:3, 3]] @ A
    big = cv2.warpPerspective(tex, H, (m * CAMERA.width, m * CAMERA.height), flags=cv2.INTER_LINEAR, borderValue=GREY)
    return cv2.resize(big, (CAMERA.width, CAMERA.height), interpolation=cv2.INTER_AREA)


def _camera_info(path: Path) -> None:
    path.write_text(
        f"image_width: {CAMERA.width}\nimage_height: {CAMERA.height}\ncamera_name: rendered\n"
        f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: [{CAMERA.fx}, 0.0, {CAMERA.cx}, 0.0, {CAMERA.fy}, "
        f"{CAMERA.cy}, 0.0, 0.0, 1.0]\ndistortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.0, 0.0, 0.0, 0.0, 0.0]\n"
    )


def _rendered_folder(tmp: Path, n: int, seed: int, *, blank: tuple[int, ...] = (), setup: str = "eye_in_hand") -> Any:
    """A seeded exact session rendered into ``tmp``: images/, poses.txt (16 / 7 numbers by turns), camera_info.yaml."""
    data = make_random_session(
        n,
        setup,
        sigmas=HandEyeSigmas(0, 0, 0, 0, 0, 0),
        seed=seed,
        board=BOARD,
        camera=CAMERA,
        min_visible_fraction=1.0,
        distance_m=(0.45, 0.7),
    )
    assert data.T_cam_target is not None and data.truth is not None
    d = tmp / "images"
    d.mkdir()
    lines = ["# rendered session: image, T_base_hand"]
    for i, (H, C) in enumerate(zip(data.T_base_hand, data.T_cam_target, strict=True)):
        name = f"station_{i:02d}.png"
        img = np.full((CAMERA.height, CAMERA.width), GREY, np.uint8) if i in blank else _render(C, BOARD)
        assert cv2.imwrite(str(d / name), img)
        if i % 2:
            q = quat_xyzw_from_matrices(H[:3, :3])
            lines.append(", ".join([name, *(repr(float(v)) for v in (*H[:3, 3], *q))]))
        else:
            lines.append(name + " " + " ".join(repr(float(v)) for v in H.ravel()))
    (tmp / "poses.txt").write_text("\n".join(lines) + "\n")
    _camera_info(tmp / "camera_info.yaml")
    return data


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    tmp = tmp_path_factory.mktemp("rendered")
    data = _rendered_folder(tmp, 10, seed=4, blank=(3,))
    cv2.imwrite(str(tmp / "images" / "unlisted.png"), _render(data.T_cam_target[0], BOARD))
    return tmp, data


def test_rendered_session_recovers_X_and_lists_skipped(rendered: tuple[Path, Any]) -> None:
    tmp, data = rendered
    s = session_from_images(tmp / "images", tmp / "poses.txt", tmp / "camera_info.yaml", "chessboard:7x9:0.025")
    assert s.stations == [f"station_{i:02d}.png" for i in range(10) if i != 3]
    assert s.skipped == [("station_03.png", "board not detected"), ("unlisted.png", "not in poses.txt")]
    keep = [i for i in range(10) if i != 3]
    # the hand poses went through the file in both forms
    np.testing.assert_allclose(s.data.T_base_hand, data.T_base_hand[keep], atol=1e-12)
    # detection + canonical ordering + PnP reproduce the rendered board poses (up to one global
    # 180 deg turn of the symmetric board, which leaves X unchanged)
    assert np.max(s.reprojection_rms_px) < 0.1
    C_true = data.T_cam_target[keep]
    errs = [pose_error(a, b) for a, b in zip(s.data.T_cam_target, C_true, strict=True)]
    if np.degrees(errs[0][0]) > 90:
        turn = np.diag([-1.0, -1.0, 1.0, 1.0])
        turn[:3, 3] = [(BOARD.cols - 1) * BOARD.square_m, (BOARD.rows - 1) * BOARD.square_m, 0]
        errs = [pose_error(a, b @ turn) for a, b in zip(s.data.T_cam_target, C_true, strict=True)]
    assert max(np.degrees(e[0]) for e in errs) < 0.1
    assert max(e[1] for e in errs) < 1e-3
    out = handeye(
        images=str(tmp / "images"),
        hand_poses=str(tmp / "poses.txt"),
        camera_info=str(tmp / "camera_info.yaml"),
        board="chessboard:7x9:0.025",
    )
    assert out["residual"] == "reprojection"
    assert out["n_stations"] == 9
    assert out["skipped_stations"] == [
        {"image": "station_03.png", "reason": "board not detected"},
        {"image": "unlisted.png", "reason": "not in poses.txt"},
    ]
    er, et = pose_error(np.asarray(out["X"]), data.truth.X)
    assert np.degrees(er) < 0.05
    assert et < 0.5e-3


def test_eye_to_hand_rendered_session(tmp_path: Path) -> None:
    data = _rendered_folder(tmp_path, 8, seed=11, setup="eye_to_hand")
    out = handeye(
        images=str(tmp_path / "images"),
        hand_poses=str(tmp_path / "poses.txt"),
        camera_info=str(tmp_path / "camera_info.yaml"),
        board="chessboard:7x9:0.025",
        setup="eye_to_hand",
    )
    assert out["setup"] == "eye_to_hand" and out["skipped_stations"] == []
    er, et = pose_error(np.asarray(out["X"]), data.truth.X)
    assert np.degrees(er) < 0.05
    assert et < 1e-3


def test_cli_json_and_stderr(rendered: tuple[Path, Any], tmp_path: Path) -> None:
    tmp, data = rendered
    cmd = [sys.executable, "-m", "calgraph", "handeye", "--json", "--images", str(tmp / "images")]
    cmd += ["--hand-poses", str(tmp / "poses.txt"), "--camera-info", str(tmp / "camera_info.yaml")]
    cmd += ["--board", "chessboard:7x9:0.025"]
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, check=False)
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert [s["image"] for s in result["skipped_stations"]] == ["station_03.png", "unlisted.png"]
    assert "skipped station_03.png: board not detected" in run.stderr
    assert "skipped unlisted.png: not in poses.txt" in run.stderr
    assert result["stations"][0] == "station_00.png" and len(result["pnp_rms_px"]) == 9
    er, et = pose_error(np.asarray(result["X"]), data.truth.X)
    assert np.degrees(er) < 0.05 and et < 0.5e-3


def test_bad_inputs_name_the_option_or_file(rendered: tuple[Path, Any], tmp_path: Path) -> None:
    tmp, _ = rendered
    img, poses, info = str(tmp / "images"), str(tmp / "poses.txt"), str(tmp / "camera_info.yaml")
    with pytest.raises(InputError, match="required with --images") as ei:
        handeye(images=img, hand_poses=poses, board="chessboard:7x9:0.025")
    assert ei.value.field == "--camera-info"
    with pytest.raises(InputError, match="only with --images") as ei:
        handeye(hand_poses=poses)
    assert ei.value.field == "--hand-poses"
    with pytest.raises(InputError, match="not allowed with --dataset"):
        handeye(dataset="handeye_synth", images=img, hand_poses=poses, camera_info=info, board="chessboard:7x9:0.025")
    bad = tmp_path / "poses.txt"
    bad.write_text("station_00.png 0 0 0 0 0 0 1\nmissing.png 0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match="names 'missing.png', which is not in") as ei:
        session_from_images(img, bad, info, "chessboard:7x9:0.025")
    assert ei.value.path == str(bad)
    bad.write_text("station_00.png 0 0 0 0 0 0 1\nstation_01.png 0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match="only 2 usable stations"):
        session_from_images(img, bad, info, "chessboard:7x9:0.025")
    small = tmp_path / "small.yaml"
    small.write_text(Path(info).read_text().replace("image_width: 640", "image_width: 320"))
    with pytest.raises(InputError, match="camera_info says"):
        session_from_images(img, poses, small, "chessboard:7x9:0.025")


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("chessboard:9x11:0.0202", Chessboard(9, 11, 0.0202)),
        ("Chessboard:7X9:0.025", Chessboard(7, 9, 0.025)),
        ("charuco:5x7:0.04:0.03:DICT_5X5_100", CharucoBoard((5, 7), 0.04, 0.03, "DICT_5X5_100")),
        ("charuco:5x7:0.04:0.03", CharucoBoard((5, 7), 0.04, 0.03, "DICT_4X4_50")),
    ],
)
def test_parse_board(spec: str, expected: object) -> None:
    assert parse_board(spec) == expected


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("chessboard:9x11", "expected chessboard"),
        ("grid:9x11:0.02", "expected chessboard"),
        ("chessboard:9by11:0.02", "two integers"),
        ("chessboard:9x11:big", "numbers in metres"),
        ("chessboard:1x11:0.02", "at least 2x2"),
        ("chessboard:9x11:-0.02", r"in \(0, 10\)"),
        ("charuco:5x7:0.03:0.04", "must be smaller"),
        ("charuco:5x7:0.04:0.03:DICT_NOPE", "unknown ArUco dictionary"),
    ],
)
def test_parse_board_errors(spec: str, match: str) -> None:
    with pytest.raises(InputError, match=match):
        parse_board(spec)


def test_charuco_folder(tmp_path: Path) -> None:
    """A ChArUco board drawn by OpenCV, seen fronto-parallel from known poses: ids order the corners."""
    board = CharucoBoard((5, 7), 0.04, 0.03, "DICT_4X4_50")
    tex = board.opencv().generateImage((5 * 100, 7 * 100), marginSize=0)
    data = make_random_session(
        6,
        "eye_in_hand",
        sigmas=HandEyeSigmas(0, 0, 0, 0, 0, 0),
        seed=2,
        camera=CAMERA,
        board=Chessboard(4, 6, 0.04),  # the ChArUco board's inner-corner grid, so the views keep it in frame
        min_visible_fraction=1.0,
        distance_m=(0.5, 0.7),
    )
    assert data.T_cam_target is not None and data.truth is not None
    # ChArUco corner k sits at ((k % 4 + 1) * 0.04, (k // 4 + 1) * 0.04); Chessboard(4, 6) corner k at one square less
    shift = np.eye(4)
    shift[:2, 3] = -0.04
    d = tmp_path / "imgs"
    d.mkdir()
    s = 0.04 / 100
    A = np.array([[s, 0, 0.5 * s], [0, s, 0.5 * s], [0, 0, 1.0]])
    K = np.array([[CAMERA.fx, 0, CAMERA.cx], [0, CAMERA.fy, CAMERA.cy], [0, 0, 1.0]])
    names = []
    for i, C in enumerate(data.T_cam_target):
        Cb = C @ shift
        H = K @ np.c_[Cb[:3, :2], Cb[:3, 3]] @ A
        img = cv2.warpPerspective(tex, H, (CAMERA.width, CAMERA.height), flags=cv2.INTER_AREA, borderValue=255)
        names.append(f"{i}.png")
        cv2.imwrite(str(d / names[-1]), img)
    write_hand_poses(tmp_path / "poses.txt", list(zip(names, data.T_base_hand, strict=True)))
    _camera_info(tmp_path / "camera_info.yaml")
    sess = session_from_images(d, tmp_path / "poses.txt", tmp_path / "camera_info.yaml", board)
    assert sess.skipped == []
    for a, b in zip(sess.data.T_cam_target, data.T_cam_target, strict=True):
        er, et = pose_error(a, b @ shift)
        assert np.degrees(er) < 0.2 and et < 2e-3
    out = handeye(
        images=str(d),
        hand_poses=str(tmp_path / "poses.txt"),
        camera_info=str(tmp_path / "camera_info.yaml"),
        board="charuco:5x7:0.04:0.03:DICT_4X4_50",
    )
    er, et = pose_error(np.asarray(out["X"]), data.truth.X)
    assert np.degrees(er) < 0.1 and et < 1e-3


@pytest.mark.slow
def test_shared_session_as_a_user_folder_gives_the_registered_loaders_X(
    shared_datasets: Path, tmp_path: Path, cli: Callable[..., Any]
) -> None:
    """calib_a as DIR + hand-poses file + camera info (docs/handeye_images.md): the CLI gives the registry's X."""
    from calgraph.datasets.handeye_real import read_pose_file

    src = shared_datasets / "handeye" / "st_handeye_real" / "calib_a"
    if not src.is_dir():
        pytest.skip(f"{src} not found")
    d = tmp_path / "calib_a_images"
    d.mkdir()
    poses = []
    for pose in sorted(src.glob("*_pose.csv")):
        image = pose.name.replace("_pose.csv", "_image.jpg")
        shutil.copy(src / image, d / image)
        poses.append((image, read_pose_file(pose)))
    write_hand_poses(tmp_path / "hand_poses.txt", poses)
    shutil.copy(src.parent / "camera_info.yaml", tmp_path / "camera_info.yaml")
    run = cli(
        "handeye",
        "--json",
        "--images",
        str(d),
        "--hand-poses",
        str(tmp_path / "hand_poses.txt"),
        "--camera-info",
        str(tmp_path / "camera_info.yaml"),
        "--board",
        "chessboard:9x11:0.0202",
    )
    assert run.code == 0, run.stderr
    mine = run.json
    ref = cli("handeye", "--json", "--dataset", "st_handeye_calib_a", "--residual", "reprojection").json
    assert mine["n_stations"] == ref["n_stations"] == 22 and mine["skipped_stations"] == []
    np.testing.assert_allclose(mine["X"], ref["X"], rtol=0, atol=1e-9)
    assert mine["final_cost"] == pytest.approx(ref["final_cost"], rel=1e-9)
