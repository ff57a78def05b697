"""A hand/eye session from what a user records: a folder of board images, a hand-poses file, camera info.

:func:`session_from_images` pairs every image named in the hand-poses file
(:mod:`calgraph.datasets.hand_poses`) with its ``T_base_hand``, detects the board
(:func:`calgraph.perception.chessboard.detect_chessboard`: ``findChessboardCorners`` +
``cornerSubPix``, falling back to ``findChessboardCornersSB``; or
:func:`~calgraph.perception.chessboard.detect_charuco`), resolves the chessboard's ordering
ambiguity over the session (:func:`~calgraph.perception.chessboard.canonicalise_board_orderings`),
gets ``T_cam_target`` by PnP and keeps the corner pixels for the reprojection residual. Stations
whose board is not found (or whose image cannot be read, or that have no hand pose) are listed in
``ImageSession.skipped`` and left out. The detection code is the registered real sessions' own
(:mod:`calgraph.datasets.handeye_real`), so the same images give the same numbers. The folder
layout is described in ``docs/handeye_images.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from calgraph.estimation.errors import InputError

if TYPE_CHECKING:
    from calgraph.datasets.handeye_real import ImageSession
    from calgraph.estimation.handeye.data import HandEyeSigmas
    from calgraph.perception.chessboard import CharucoBoard, Chessboard

__all__ = ["IMAGE_SUFFIXES", "parse_board", "session_from_images"]

#: files in the image folder taken as images (case-insensitive)
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")

_BOARD_FORMS = "chessboard:COLSxROWS:SQUARE_M or charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT]"


def parse_board(spec: str, *, field: str = "--board") -> Chessboard | CharucoBoard:
    """A board from ``chessboard:COLSxROWS:SQUARE_M`` or ``charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT]``.

    For a chessboard COLS x ROWS counts the *inner corners* (OpenCV's ``patternSize``); for a
    ChArUco board it counts the *squares* (``cv2.aruco.CharucoBoard``'s size); lengths in metres;
    DICT is an OpenCV ArUco dictionary name (default ``DICT_4X4_50``). Raises :class:`InputError`
    naming ``field``.
    """
    from calgraph.perception.chessboard import CharucoBoard, Chessboard

    parts = spec.strip().split(":")
    kind = parts[0].lower()
    n_fields = {"chessboard": (3,), "charuco": (4, 5)}
    if kind not in n_fields or len(parts) not in n_fields[kind]:
        raise InputError(f"expected {_BOARD_FORMS}, got {spec!r}", field=field)
    size = parts[1].lower().split("x")
    try:
        cols, rows = (int(v) for v in size)
    except ValueError:
        raise InputError(f"COLSxROWS must be two integers like 9x11, got {parts[1]!r}", field=field) from None
    try:
        lengths = [float(v) for v in parts[2:4]]
    except ValueError:
        raise InputError(f"square and marker sizes must be numbers in metres, got {parts[2:4]}", field=field) from None
    if any(not (0 < v < 10) for v in lengths):
        raise InputError(f"square and marker sizes must be in (0, 10) metres, got {lengths}", field=field)
    if kind == "chessboard":
        if cols < 2 or rows < 2:
            raise InputError(f"a chessboard needs at least 2x2 inner corners, got {cols}x{rows}", field=field)
        return Chessboard(cols=cols, rows=rows, square_m=lengths[0])
    if cols < 2 or rows < 2:
        raise InputError(f"a ChArUco board needs at least 2x2 squares, got {cols}x{rows}", field=field)
    if lengths[1] >= lengths[0]:
        raise InputError(f"the marker ({lengths[1]} m) must be smaller than the square ({lengths[0]} m)", field=field)
    board = CharucoBoard((cols, rows), lengths[0], lengths[1], *(parts[4:5] or ["DICT_4X4_50"]))
    board.opencv()  # validates the dictionary name
    return board


def session_from_images(
    images: str | Path,
    hand_poses: str | Path,
    camera_info: str | Path,
    board: Chessboard | CharucoBoard | str,
    *,
    setup: str = "eye_in_hand",
    min_corners: int = 6,
    sigmas: HandEyeSigmas | None = None,
    progress: Callable[[Any], Any] | None = None,
) -> ImageSession:
    """Detect the board in each image named in ``hand_poses`` and build the hand/eye session.

    Parameters
    ----------
    images
        The image folder; the hand-poses file names its images relative to it.
    hand_poses
        One line per image: name, then 16 numbers (``T_base_hand`` row-major, metres) or 7
        (``x y z qx qy qz qw``); see :func:`calgraph.datasets.hand_poses.read_hand_poses`.
    camera_info
        A ROS ``camera_info.yaml`` or an OpenCV calibration YAML (intrinsics, plumb-bob distortion,
        image size): :func:`calgraph.datasets.handeye_real.read_camera_info`.
    board
        A :class:`~calgraph.perception.chessboard.Chessboard`, a
        :class:`~calgraph.perception.chessboard.CharucoBoard` or a spec for :func:`parse_board`.
    setup
        "eye_in_hand" (X = ``T_hand_cam``) or "eye_to_hand" (X = ``T_base_cam``).
    min_corners
        ChArUco only: fewer detected corners and the station is skipped.
    progress
        Wraps the detection loop (e.g. ``tqdm``).

    Returns
    -------
    ImageSession
        ``.data`` (:class:`HandEyeData` with PnP ``T_cam_target`` (N, 4, 4), ``pixels`` (N, M, 2),
        ``target_points`` (M, 3), K, distortion), ``.stations`` (image names in data order),
        ``.skipped`` (``(image name, reason)``), ``.reprojection_rms_px`` (N,) of each PnP pose.

    Raises :class:`InputError` when the folder, the files or an image named in the hand-poses file
    is missing, an image's size differs from the camera info, or fewer than 3 stations remain.
    """
    from calgraph.datasets.hand_poses import read_hand_poses
    from calgraph.datasets.handeye_real import (
        charuco_session,
        chessboard_session,
        detect_stations,
        read_camera_info,
    )
    from calgraph.estimation.handeye.data import SETUPS
    from calgraph.perception.chessboard import Chessboard, detect_charuco, detect_chessboard

    if setup not in SETUPS:
        raise InputError(f"setup must be one of {SETUPS}, got {setup!r}", field="setup")
    b = parse_board(board) if isinstance(board, str) else board
    d = Path(images)
    if not d.is_dir():
        raise InputError("image folder not found", path=d)
    for f in (hand_poses, camera_info):
        if not Path(f).is_file():
            raise InputError("no such file", path=f)
    cam = read_camera_info(camera_info)
    poses = read_hand_poses(hand_poses)
    items: list[tuple[str, Path, Any]] = []
    for name, T in poses:
        path = d / name
        if not path.is_file():
            raise InputError(f"the hand-poses file names {name!r}, which is not in {d}", path=hand_poses, field=name)
        items.append((name, path, T))
    named = {(d / name).resolve() for name, _ in poses}
    for path in sorted(d.iterdir()):
        if path.suffix.lower() in IMAGE_SUFFIXES and path.resolve() not in named:
            items.append((path.name, path, None))
    detect: Callable[[Any], Any]
    if isinstance(b, Chessboard):
        chess = b
        detect = lambda im: detect_chessboard(im, chess, K=cam.K, dist=cam.dist)  # noqa: E731
    else:
        charuco = b
        detect = lambda im: detect_charuco(im, charuco, min_corners)  # noqa: E731
    detected = detect_stations(items, cam, detect, progress, where=d)
    skipped = detected[1]
    skipped[:] = [(s, f"not in {Path(hand_poses).name}" if r == "no hand pose" else r) for s, r in skipped]
    source = f"{d} + {Path(hand_poses).name}"
    if isinstance(b, Chessboard):
        return chessboard_session(detected, cam, b, setup=setup, sigmas=sigmas, source=source)
    return charuco_session(detected, cam, b, setup=setup, sigmas=sigmas, source=source)
