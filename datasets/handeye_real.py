"""Loaders for the real hand/eye data in ``shared/datasets/handeye`` (see its README).

Image-folder sessions (st_handeye_real, Koide & Menegatti, RA-L 2019)
    ``NNN_image.jpg`` + ``NNN_pose.csv`` (4x4 ``T_base_hand``, metres,
    whitespace separated) per station, a ROS ``camera_info.yaml``
    (pinhole + plumb-bob). Chessboard corners are detected with OpenCV
    (``findChessboardCorners`` + ``cornerSubPix``, falling back to
    ``findChessboardCornersSB``), the board pose ``T_cam_target`` comes from
    ``solvePnP`` with the recorded intrinsics and distortion, and the pixels
    are kept for reprojection factors. Images where detection fails are
    skipped and reported (:class:`ImageSession`).

    The corner ordering is canonicalised: a symmetric board (even x even
    squares, as the 10 x 12-square board here) can be returned by the
    detector in either of two orders 180 deg apart, and a detector may also
    return a mirrored order. Mirrored orders are detected per image (the
    board normal of the PnP pose must point away from the camera, as in
    :class:`datasets.handeye_synth.Chessboard`) and re-indexed; the 180 deg
    ambiguity cannot be seen in one image and is resolved over the session
    with the hand poses: the rotation angle of every relative hand motion
    equals that of the corresponding relative camera motion (AX = XB is a
    conjugation, Tsai & Lenz 1989), which a flipped station breaks. Of the
    two consistent global choices the one whose board x axis points to the
    image's right on average (sum of ``R_cam_target[0, 0]`` > 0) is kept.

ETH ASL pose streams (``ethz/*.zip``)
    two CSV streams ``t, x, y, z, qx, qy, qz, qw`` read directly from the zip,
    sorted by time, duplicate stamps dropped. The hand stream is
    ``T_base_hand``; the camera stream holds the camera pose in the target
    frame ``T_target_cam`` (verified: of the four direction hypotheses this
    one gives by far the smallest target-in-base spread with OpenCV's
    Tsai-Lenz, see the tests). The hand stream is interpolated at the camera
    stamps (SLERP for rotation, linear for translation) where both
    neighbouring hand samples lie within ``max_gap_s``; the clock offset
    between the streams is estimated by cross-correlating their angular
    speeds (:func:`estimate_time_offset`), and stations are taken every
    ``station_interval_s``.
"""

from __future__ import annotations

import re
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cache, partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.datasets.handeye_synth import DEFAULT_BOARD, Chessboard
from calgraph.datasets.handeye_types import HandEyeData, HandEyeSigmas
from calgraph.datasets.registry import DatasetInfo, register, shared_dir
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import (
    as_transform,
    invert_transform,
    project_points,
    rotation_angles,
    so3_exp_batch,
    so3_log_batch,
    transform_from_rt,
)

__all__ = [
    "CameraInfo",
    "ImageSession",
    "read_camera_info",
    "read_pose_file",
    "detect_chessboard",
    "pnp_pose",
    "canonicalise_board_orderings",
    "load_image_session",
    "CharucoBoard",
    "detect_charuco",
    "load_charuco_session",
    "read_pose_stream",
    "interpolate_poses",
    "associate_streams",
    "estimate_time_offset",
    "load_ethz",
    "handeye_shared_dir",
]

FloatArray = NDArray[np.float64]


def handeye_shared_dir() -> Path:
    """``shared/datasets/handeye`` (may not exist on a user's machine)."""
    return shared_dir() / "datasets" / "handeye"


# ---------------------------------------------------------------------------------------------
# files


@dataclass(frozen=True)
class CameraInfo:
    """Pinhole intrinsics (3, 3), plumb-bob distortion ``(k1, k2, p1, p2, k3)``, ``(width, height)`` px."""

    K: FloatArray
    dist: FloatArray
    image_size: tuple[int, int]


def _yaml_list(text: str, block: str, path: Path) -> list[float]:
    m = re.search(rf"^{block}:\s*\n(?:[ \t]+\w+:.*\n)*?[ \t]+data:\s*\[([^\]]*)\]", text, flags=re.M)
    if m is None:
        raise InputError(f"missing {block}.data", path=path, field=block)
    try:
        return [float(v) for v in m.group(1).replace("\n", " ").split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{block}.data must be numbers", path=path, field=block) from None


def read_camera_info(path: str | Path) -> CameraInfo:
    """Read a ROS ``camera_info.yaml`` (plumb_bob): K, distortion and image size.

    Raises :class:`InputError` naming the file and field when something is missing or malformed.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("file not found", path=p) from None
    size = []
    for key in ("image_width", "image_height"):
        m = re.search(rf"^{key}:\s*(\d+)\s*$", text, flags=re.M)
        if m is None:
            raise InputError("missing or not an integer", path=p, field=key)
        size.append(int(m.group(1)))
    model = re.search(r"^distortion_model:\s*(\S+)", text, flags=re.M)
    if model is not None and model.group(1).strip("\"'") not in ("plumb_bob", "rational_polynomial"):
        raise InputError(f"unsupported distortion model {model.group(1)!r}", path=p, field="distortion_model")
    K = _yaml_list(text, "camera_matrix", p)
    if len(K) != 9:
        raise InputError(f"expected 9 numbers, got {len(K)}", path=p, field="camera_matrix")
    d = _yaml_list(text, "distortion_coefficients", p)
    if len(d) not in (4, 5, 8):
        raise InputError(f"expected 4, 5 or 8 numbers, got {len(d)}", path=p, field="distortion_coefficients")
    return CameraInfo(np.asarray(K, dtype=float).reshape(3, 3), np.asarray(d, dtype=float), (size[0], size[1]))


def read_pose_file(path: str | Path) -> FloatArray:
    """Read a 4x4 whitespace-separated transform (one row per line); validated by ``as_transform``."""
    p = Path(path)
    try:
        rows = [line.split() for line in p.read_text(encoding="utf-8").splitlines() if line.strip()]
    except FileNotFoundError:
        raise InputError("file not found", path=p) from None
    if len(rows) != 4 or any(len(r) != 4 for r in rows):
        raise InputError(f"expected 4 rows of 4 numbers, got {[len(r) for r in rows]}", path=p)
    try:
        M = np.array([[float(v) for v in r] for r in rows])
    except ValueError as exc:
        raise InputError(f"not a number: {exc}", path=p) from None
    try:
        return as_transform(M, field=p.name)
    except InputError as exc:
        raise InputError(exc.message, path=p) from None


# ---------------------------------------------------------------------------------------------
# chessboard detection and ordering


def detect_chessboard(
    image: NDArray[Any],
    board: Chessboard = DEFAULT_BOARD,
    *,
    K: ArrayLike | None = None,
    dist: ArrayLike | None = None,
    max_rms_px: float = 1.0,
) -> tuple[FloatArray, str] | None:
    """Pixel positions (M, 2) of the board's inner corners and the detector used, or None if not found.

    First OpenCV's classic ``findChessboardCorners`` refined by
    ``cornerSubPix`` (window scaled to the corner spacing). If that fails,
    or (with intrinsics ``K``, ``dist`` given) its PnP reprojection RMS
    exceeds ``max_rms_px`` (a mislocated corner: seen on blurred images),
    ``findChessboardCornersSB`` is tried too and the detection with the lower
    RMS is kept. The order is the detector's: see
    :func:`canonicalise_board_orderings`. ``image`` is grey or BGR.
    """
    import cv2

    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    size = (board.cols, board.rows)
    found: list[tuple[float, FloatArray, str]] = []
    ok, corners = cv2.findChessboardCorners(
        gray, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    if ok:
        c = corners.reshape(board.rows, board.cols, 2)
        spacing = float(np.median(np.linalg.norm(np.diff(c, axis=1), axis=2)))
        half = int(np.clip(0.4 * spacing, 2, 11))
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-3)
        corners = cv2.cornerSubPix(gray, corners, (half, half), (-1, -1), criteria)
        px = np.asarray(corners, dtype=float).reshape(-1, 2)
        rms = pnp_pose(board.points, px, K, dist)[1] if K is not None and dist is not None else 0.0
        found.append((rms, px, "findChessboardCorners+cornerSubPix"))
        if rms <= max_rms_px:
            return px, found[0][2]
    ok, corners = cv2.findChessboardCornersSB(gray, size, flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    if ok:
        px = np.asarray(corners, dtype=float).reshape(-1, 2)
        rms = pnp_pose(board.points, px, K, dist)[1] if K is not None and dist is not None else 0.0
        found.append((rms, px, "findChessboardCornersSB"))
    if not found:
        return None
    best = min(found, key=lambda f: f[0])
    return best[1], best[2]


def pnp_pose(points: FloatArray, pixels: FloatArray, K: ArrayLike, dist: ArrayLike) -> tuple[FloatArray, float]:
    """``T_cam_target`` (4, 4) by OpenCV's iterative PnP on the finite pixels, and the RMS reprojection error (px)."""
    import cv2

    ok = np.isfinite(pixels[:, 0])
    if ok.sum() < 4:
        raise InputError(f"PnP needs >= 4 points, got {int(ok.sum())}", field="pixels")
    K = np.asarray(K, dtype=float)
    dist = np.asarray(dist, dtype=float)
    good, rvec, tvec = cv2.solvePnP(points[ok], pixels[ok], K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not good:
        raise InputError("PnP failed", field="pixels")
    T = transform_from_rt(cv2.Rodrigues(rvec)[0], tvec.ravel())
    p_cam = (T @ np.c_[points[ok], np.ones(int(ok.sum()))].T).T[:, :3]
    rms = float(np.sqrt(np.mean(np.sum((project_points(p_cam, K, dist) - pixels[ok]) ** 2, axis=1))))
    return T, rms


def _mirror(board: Chessboard) -> NDArray[np.intp]:
    """Index map reversing the columns in each row (a mirror of the grid)."""
    idx = np.arange(board.rows * board.cols).reshape(board.rows, board.cols)
    return idx[:, ::-1].ravel()


def _rotation_angle(R: FloatArray) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def canonicalise_board_orderings(
    T_base_hand: ArrayLike,
    pixels: ArrayLike,
    K: ArrayLike,
    dist: ArrayLike,
    board: Chessboard = DEFAULT_BOARD,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.bool_], FloatArray]:
    """Make the corner ordering of every station consistent (see the module docstring).

    Parameters
    ----------
    T_base_hand
        (N, 4, 4) hand poses (either setup: only relative rotation angles are used).
    pixels
        (N, M, 2) detected corners per station, OpenCV order (NaN allowed).

    Returns
    -------
    pixels
        (N, M, 2) re-indexed so that pixel k of every station images ``board.points[k]``.
    T_cam_target
        (N, 4, 4) PnP poses of the re-indexed pixels.
    mirrored, flipped
        (N,) which stations were mirrored / turned by 180 deg (the global
        choice: the board's x axis points to the image's right on average).
    angle_residual_rad
        (N,) median over the other stations of |angle(hand motion) - angle(camera motion)|
        after canonicalisation: large values mark a station inconsistent with the rest.
    """
    H = np.asarray(T_base_hand, dtype=float)
    px = np.asarray(pixels, dtype=float).copy()
    n, m = px.shape[:2]
    if m != board.rows * board.cols:
        raise InputError(f"expected {board.rows * board.cols} corners per station, got {m}", field="pixels")
    pts = board.points
    mirror = _mirror(board)
    mirrored = np.zeros(n, dtype=bool)
    C = np.zeros((n, 4, 4))
    for i in range(n):
        T, _ = pnp_pose(pts, px[i], K, dist)
        if T[:3, 2] @ T[:3, 3] < 0:  # board normal towards the camera: a mirrored ordering
            px[i] = px[i][mirror]
            mirrored[i] = True
            T, _ = pnp_pose(pts, px[i], K, dist)
        C[i] = T
    # 180 deg ambiguity: flipping station j turns its camera rotation by Rz(pi) in the target frame
    a_hand = np.array([[_rotation_angle(H[i, :3, :3].T @ H[j, :3, :3]) for j in range(n)] for i in range(n)])
    Rz = np.diag([-1.0, -1.0, 1.0])

    def cam_angle(i: int, si: bool, j: int, sj: bool) -> float:
        Ri = C[i, :3, :3] @ Rz if si else C[i, :3, :3]
        Rj = C[j, :3, :3] @ Rz if sj else C[j, :3, :3]
        return _rotation_angle(Ri @ Rj.T)

    flips = np.zeros(n, dtype=bool)

    def station_cost(j: int, sj: bool) -> float:
        return float(sum(abs(cam_angle(i, bool(flips[i]), j, sj) - a_hand[i, j]) for i in range(n) if i != j))

    for j in range(1, n):  # greedy against the stations decided so far
        costs = [sum(abs(cam_angle(i, bool(flips[i]), j, s) - a_hand[i, j]) for i in range(j)) for s in (False, True)]
        flips[j] = costs[1] < costs[0]
    for _ in range(n):  # local improvement against all stations
        changed = False
        for j in range(n):
            if station_cost(j, not flips[j]) < station_cost(j, bool(flips[j])):
                flips[j] = not flips[j]
                changed = True
        if not changed:
            break
    # global choice (both are consistent): the board's x axis points to the image's right on average
    Rx = np.where(flips, -C[:, 0, 0], C[:, 0, 0])  # camera-x component of the target x axis after the flips
    if Rx.sum() < 0:
        flips = ~flips
    for k in np.flatnonzero(flips):
        px[k] = px[k][::-1]
        C[k], _ = pnp_pose(pts, px[k], K, dist)
    resid = np.array(
        [
            np.median([abs(_rotation_angle(C[i, :3, :3] @ C[j, :3, :3].T) - a_hand[i, j]) for i in range(n) if i != j])
            for j in range(n)
        ]
    )
    return px, C, mirrored, flips, resid


# ---------------------------------------------------------------------------------------------
# image-folder sessions


@dataclass(frozen=True)
class ImageSession:
    """A detected image-folder session.

    Attributes
    ----------
    data
        The :class:`HandEyeData` (PnP ``T_cam_target``, ``pixels``, ``target_points``, intrinsics).
    stations
        Station ids (the ``NNN`` of the file names) in data order.
    skipped
        ``(id, reason)`` for stations left out (detection failed, missing pose file).
    reprojection_rms_px
        (N,) RMS reprojection error of each PnP pose.
    detectors
        (N,) the OpenCV detector whose corners were kept.
    mirrored, flipped
        (N,) stations whose detected ordering was mirrored / turned by 180 deg.
    angle_residual_deg
        (N,) see :func:`canonicalise_board_orderings`.
    """

    data: HandEyeData
    stations: list[str]
    skipped: list[tuple[str, str]]
    reprojection_rms_px: FloatArray
    detectors: list[str]
    mirrored: NDArray[np.bool_] = field(repr=False)
    flipped: NDArray[np.bool_] = field(repr=False)
    angle_residual_deg: FloatArray = field(repr=False)


def _find_camera_info(d: Path, camera_info: str | Path | None) -> CameraInfo:
    if camera_info is None:
        cands = [d / "camera_info.yaml", d.parent / "camera_info.yaml"]
        found = next((c for c in cands if c.is_file()), None)
        if found is None:
            raise InputError("no camera_info.yaml in the folder or its parent", path=d)
        camera_info = found
    return read_camera_info(camera_info)


def _detect_folder(
    d: Path,
    cam: CameraInfo,
    image_suffix: str,
    pose_suffix: str,
    detect: Callable[[NDArray[Any]], tuple[FloatArray, str] | None],
    progress: Callable[[Any], Any] | None,
) -> tuple[list[str], list[tuple[str, str]], FloatArray, FloatArray, list[str]]:
    """Run ``detect`` on every ``NNN{image_suffix}`` with a ``NNN{pose_suffix}``: ids, skipped, H, pixels, detectors."""
    import cv2

    images = sorted(d.glob(f"*{image_suffix}"))
    stations: list[str] = []
    skipped: list[tuple[str, str]] = []
    hands, pix = [], []
    detectors: list[str] = []
    it = progress(images) if progress is not None else images
    for img_path in it:
        sid = img_path.name[: -len(image_suffix)]
        pose_path = d / f"{sid}{pose_suffix}"
        if not pose_path.is_file():
            skipped.append((sid, f"no {pose_path.name}"))
            continue
        image = cv2.imread(str(img_path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            skipped.append((sid, "image unreadable"))
            continue
        if (image.shape[1], image.shape[0]) != cam.image_size:
            raise InputError(
                f"image is {image.shape[1]}x{image.shape[0]}, camera_info says {cam.image_size}", path=img_path
            )
        det = detect(image)
        if det is None:
            skipped.append((sid, "board not detected"))
            continue
        hands.append(read_pose_file(pose_path))
        pix.append(det[0])
        detectors.append(det[1])
        stations.append(sid)
    if len(stations) < 3:
        raise InputError(f"only {len(stations)} usable stations (skipped: {skipped})", path=d)
    return stations, skipped, np.stack(hands), np.stack(pix), detectors


def load_image_session(
    folder: str | Path,
    *,
    camera_info: str | Path | None = None,
    board: Chessboard = DEFAULT_BOARD,
    setup: str = "eye_in_hand",
    image_suffix: str = "_image.jpg",
    pose_suffix: str = "_pose.csv",
    sigmas: HandEyeSigmas | None = None,
    progress: Callable[[Any], Any] | None = None,
) -> ImageSession:
    """Detect a chessboard in every ``NNN{image_suffix}`` of ``folder`` and pair it with ``NNN{pose_suffix}``.

    ``camera_info`` defaults to ``folder/camera_info.yaml``, then
    ``folder/../camera_info.yaml``. ``progress`` (e.g. ``tqdm``) wraps the
    image loop. Raises :class:`InputError` if the folder or camera info is
    missing or fewer than 3 stations remain.
    """
    d = Path(folder)
    if not d.is_dir():
        raise InputError("image folder not found", path=d)
    cam = _find_camera_info(d, camera_info)
    stations, skipped, H, pix, detectors = _detect_folder(
        d, cam, image_suffix, pose_suffix, lambda im: detect_chessboard(im, board, K=cam.K, dist=cam.dist), progress
    )
    px, C, mirrored, flipped, resid = canonicalise_board_orderings(H, pix, cam.K, cam.dist, board)
    rms = np.array([pnp_pose(board.points, p, cam.K, cam.dist)[1] for p in px])
    data = HandEyeData(
        setup=setup,
        T_base_hand=H,
        T_cam_target=C,
        target_points=board.points,
        pixels=px,
        K=cam.K,
        dist=cam.dist,
        image_size=cam.image_size,
        sigmas=HandEyeSigmas() if sigmas is None else sigmas,
        source=f"{d} ({len(stations)} stations; skipped {[s for s, _ in skipped]})",
    )
    return ImageSession(data, stations, skipped, rms, detectors, mirrored, flipped, np.rad2deg(resid))


@dataclass(frozen=True)
class CharucoBoard:
    """A ChArUco board: ``squares = (nx, ny)`` squares, ``square_m`` and ``marker_m`` side lengths, an ArUco dictionary.

    Corner ``k`` is OpenCV's ChArUco corner id ``k``; its position in the
    target frame is ``cv2.aruco.CharucoBoard.getChessboardCorners()[k]``
    (z = 0). Marker ids make the ordering unambiguous, so no
    canonicalisation is needed.
    """

    squares: tuple[int, int]
    square_m: float
    marker_m: float
    dictionary: str = "DICT_4X4_50"

    def opencv(self) -> Any:
        """The ``cv2.aruco.CharucoBoard``."""
        import cv2

        if not hasattr(cv2.aruco, self.dictionary):
            raise InputError(f"unknown ArUco dictionary {self.dictionary!r}", field="dictionary")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.squares, self.square_m, self.marker_m, d)

    @property
    def points(self) -> FloatArray:
        """((nx - 1) * (ny - 1), 3) corner positions in the target frame, metres."""
        return np.asarray(self.opencv().getChessboardCorners(), dtype=float).reshape(-1, 3)


def detect_charuco(image: NDArray[Any], board: CharucoBoard, min_corners: int = 6) -> tuple[FloatArray, str] | None:
    """(M, 2) ChArUco corner pixels indexed by corner id (NaN where not seen), or None if fewer than ``min_corners``."""
    import cv2

    b = board.opencv()
    corners, ids, _, _ = cv2.aruco.CharucoDetector(b).detectBoard(image)
    if ids is None or len(ids) < min_corners:
        return None
    px = np.full((len(b.getChessboardCorners()), 2), np.nan)
    px[np.asarray(ids, dtype=int).ravel()] = np.asarray(corners, dtype=float).reshape(-1, 2)
    return px, "CharucoDetector"


def load_charuco_session(
    folder: str | Path,
    board: CharucoBoard,
    *,
    camera_info: str | Path | None = None,
    setup: str = "eye_in_hand",
    image_suffix: str = "_image.jpg",
    pose_suffix: str = ".csv",
    min_corners: int = 6,
    sigmas: HandEyeSigmas | None = None,
    progress: Callable[[Any], Any] | None = None,
) -> ImageSession:
    """Like :func:`load_image_session` for a ChArUco board (partial views allowed: unseen corners are NaN).

    The board's parameters must be known: images fix the marker-to-square
    ratio but not the metric size (a projective image of a board twice as
    large and twice as far is the same).
    """
    d = Path(folder)
    if not d.is_dir():
        raise InputError("image folder not found", path=d)
    cam = _find_camera_info(d, camera_info)
    stations, skipped, H, px, detectors = _detect_folder(
        d, cam, image_suffix, pose_suffix, lambda im: detect_charuco(im, board, min_corners), progress
    )
    pts = board.points
    poses = [pnp_pose(pts, p, cam.K, cam.dist) for p in px]
    C = np.stack([c for c, _ in poses])
    a_hand = np.array([[_rotation_angle(H[i, :3, :3].T @ H[j, :3, :3]) for j in range(len(H))] for i in range(len(H))])
    resid = np.array(
        [
            np.median(
                [abs(_rotation_angle(C[i, :3, :3] @ C[j, :3, :3].T) - a_hand[i, j]) for i in range(len(H)) if i != j]
            )
            for j in range(len(H))
        ]
    )
    data = HandEyeData(
        setup=setup,
        T_base_hand=H,
        T_cam_target=C,
        target_points=pts,
        pixels=px,
        K=cam.K,
        dist=cam.dist,
        image_size=cam.image_size,
        sigmas=HandEyeSigmas() if sigmas is None else sigmas,
        source=f"{d} (ChArUco {board}; {len(stations)} stations; skipped {[s for s, _ in skipped]})",
    )
    none = np.zeros(len(H), dtype=bool)
    return ImageSession(
        data, stations, skipped, np.array([r for _, r in poses]), detectors, none, none.copy(), np.rad2deg(resid)
    )


@cache
def _calib_a_session() -> ImageSession:
    return load_image_session(handeye_shared_dir() / "st_handeye_real" / "calib_a")


def _calib_a(**kw: Any) -> HandEyeData:
    if kw:
        return load_image_session(handeye_shared_dir() / "st_handeye_real" / "calib_a", **kw).data
    d = _calib_a_session().data  # detection is cached; callers get their own arrays
    return replace(
        d,
        T_base_hand=np.copy(d.T_base_hand),
        T_cam_target=np.array(d.T_cam_target),
        pixels=np.array(d.pixels),
        target_points=np.array(d.target_points),
    )


# ---------------------------------------------------------------------------------------------
# time-stamped pose streams


def read_pose_stream(zip_path: str | Path, member: str) -> tuple[FloatArray, FloatArray]:
    """Read ``t, x, y, z, qx, qy, qz, qw`` rows from a CSV inside a zip: stamps (K,) s and poses (K, 4, 4).

    Rows are sorted by time (stable) and rows with a repeated stamp are
    dropped (the first is kept). Raises :class:`InputError` naming the zip
    member and line for malformed rows.
    """
    zp = Path(zip_path)
    try:
        with zipfile.ZipFile(zp) as zf:
            text = zf.read(member).decode("utf-8")
    except FileNotFoundError:
        raise InputError("file not found", path=zp) from None
    except KeyError:
        raise InputError(f"no member {member!r} in the zip", path=zp) from None
    except zipfile.BadZipFile:
        raise InputError("not a zip file", path=zp) from None
    rows = []
    lines = []
    for ln, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        try:
            vals = [float(v) for v in parts]
        except ValueError:
            raise InputError(f"not a number in {line[:60]!r}", path=f"{zp}!{member}", line=ln) from None
        if len(vals) != 8 or not np.all(np.isfinite(vals)):
            raise InputError("expected 8 finite numbers t,x,y,z,qx,qy,qz,qw", path=f"{zp}!{member}", line=ln)
        rows.append(vals)
        lines.append(ln)
    if not rows:
        raise InputError("no pose rows", path=f"{zp}!{member}")
    a = np.asarray(rows)
    qn = np.linalg.norm(a[:, 4:8], axis=1)
    if np.any(qn < 1e-9):
        raise InputError("zero quaternion", path=f"{zp}!{member}", line=int(lines[int(np.argmin(qn))]))
    a = a[np.argsort(a[:, 0], kind="stable")]
    keep = np.r_[True, np.diff(a[:, 0]) > 0]
    a = a[keep]
    x, y, z, w = (a[:, 4:8] / np.linalg.norm(a[:, 4:8], axis=1)[:, None]).T
    T = np.zeros((len(a), 4, 4))
    T[:, 0, :3] = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1)
    T[:, 1, :3] = np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1)
    T[:, 2, :3] = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1)
    T[:, :3, 3] = a[:, 1:4]
    T[:, 3, 3] = 1.0
    return a[:, 0], T


def interpolate_poses(
    t: ArrayLike, T: ArrayLike, t_query: ArrayLike, max_gap_s: float = 0.1
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Poses at ``t_query``: SLERP of rotation (``R0 Exp(s Log(R0^T R1))``), linear translation.

    Returns (Q, 4, 4) poses and a (Q,) mask of queries bracketed by two
    samples less than ``max_gap_s`` apart (other rows are NaN).
    """
    t = np.asarray(t, dtype=float)
    T = np.asarray(T, dtype=float)
    tq = np.asarray(t_query, dtype=float)
    out = np.full((len(tq), 4, 4), np.nan)
    j = np.searchsorted(t, tq, side="right")
    ok = (j > 0) & (j < len(t))
    jj = np.clip(j, 1, len(t) - 1)
    ok &= (t[jj] - t[jj - 1]) <= max_gap_s
    q = np.flatnonzero(ok)
    i0, i1 = jj[q] - 1, jj[q]
    s = (tq[q] - t[i0]) / (t[i1] - t[i0])
    R0, R1 = T[i0, :3, :3], T[i1, :3, :3]
    R = R0 @ so3_exp_batch(s[:, None] * so3_log_batch(np.swapaxes(R0, 1, 2) @ R1))
    res = np.zeros((len(q), 4, 4))
    res[:, :3, :3] = R
    res[:, :3, 3] = (1 - s)[:, None] * T[i0, :3, 3] + s[:, None] * T[i1, :3, 3]
    res[:, 3, 3] = 1.0
    out[q] = res
    return out, ok


def associate_streams(
    t_a: ArrayLike,
    T_a: ArrayLike,
    t_b: ArrayLike,
    T_b: ArrayLike,
    *,
    method: str = "interpolate",
    time_offset_s: float = 0.0,
    tolerance_s: float = 0.005,
    max_gap_s: float = 0.1,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Pair stream a with stream b at stream b's stamps (shifted by ``time_offset_s``, in a's clock).

    method
        "interpolate": a is interpolated (:func:`interpolate_poses`) at
        ``t_b + time_offset_s``; "nearest": a's nearest sample, kept if within
        ``tolerance_s``.

    Returns
    -------
    (K,) stamps (a's clock), (K, 4, 4) poses of a, (K, 4, 4) poses of b.
    """
    ta = np.asarray(t_a, dtype=float)
    Ta = np.asarray(T_a, dtype=float)
    tb = np.asarray(t_b, dtype=float) + time_offset_s
    Tb = np.asarray(T_b, dtype=float)
    if method == "interpolate":
        Pa, ok = interpolate_poses(ta, Ta, tb, max_gap_s)
        return tb[ok], Pa[ok], Tb[ok]
    if method == "nearest":
        j = np.clip(np.searchsorted(ta, tb), 1, len(ta) - 1)
        j = np.where(np.abs(ta[j - 1] - tb) < np.abs(ta[j] - tb), j - 1, j)
        ok = np.abs(ta[j] - tb) <= tolerance_s
        return tb[ok], Ta[j[ok]], Tb[ok]
    raise InputError(f"method must be 'interpolate' or 'nearest', got {method!r}", field="method")


def _angular_speed(t: FloatArray, T: FloatArray, grid: FloatArray, half_window_s: float) -> FloatArray:
    """|omega| (rad/s) on ``grid`` from rotations half a window before and after (NaN where not covered)."""
    before, ok0 = interpolate_poses(t, T, grid - half_window_s, max_gap_s=0.2)
    after, ok1 = interpolate_poses(t, T, grid + half_window_s, max_gap_s=0.2)
    out = np.full(len(grid), np.nan)
    ok = ok0 & ok1
    out[ok] = rotation_angles(np.swapaxes(before[ok, :3, :3], 1, 2) @ after[ok, :3, :3]) / (2 * half_window_s)
    return out


def estimate_time_offset(
    t_a: ArrayLike,
    T_a: ArrayLike,
    t_b: ArrayLike,
    T_b: ArrayLike,
    *,
    max_offset_s: float = 0.5,
    rate_hz: float = 100.0,
    half_window_s: float = 0.05,
) -> float:
    """The offset ``d`` such that stream b's stamp ``t`` corresponds to a's ``t + d``.

    The magnitude of the angular velocity is frame independent (a rigid
    mount rotates both frames by conjugate rotations), so the two streams'
    angular-speed signals are resampled at ``rate_hz`` and cross-correlated
    (normalised, over lags within ``max_offset_s``); the peak is refined by a
    parabola through its neighbours.
    """
    ta, tb = np.asarray(t_a, dtype=float), np.asarray(t_b, dtype=float)
    Ta, Tb = np.asarray(T_a, dtype=float), np.asarray(T_b, dtype=float)
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    if hi - lo < 4 * max_offset_s:
        raise InputError("the streams overlap too little in time to estimate their offset", field="time_offset_s")
    dt = 1.0 / rate_hz
    grid = np.arange(lo, hi, dt)
    wa = _angular_speed(ta, Ta, grid, half_window_s)
    wb = _angular_speed(tb, Tb, grid, half_window_s)
    lags = np.arange(-int(max_offset_s * rate_hz), int(max_offset_s * rate_hz) + 1)
    score = np.full(len(lags), -np.inf)
    for k, L in enumerate(lags):
        # b at grid[i] matches a at grid[i] + L*dt
        if L >= 0:
            x, y = wa[L:], wb[: len(wb) - L]
        else:
            x, y = wa[: len(wa) + L], wb[-L:]
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() > 10:
            x0, y0 = x[ok] - x[ok].mean(), y[ok] - y[ok].mean()
            score[k] = float(x0 @ y0 / (np.linalg.norm(x0) * np.linalg.norm(y0) + 1e-300))
    k = int(np.argmax(score))
    frac = 0.0
    if 0 < k < len(lags) - 1 and np.all(np.isfinite(score[k - 1 : k + 2])):
        a, b, c = score[k - 1 : k + 2]
        den = a - 2 * b + c
        frac = 0.5 * (a - c) / den if den < 0 else 0.0
    return float((lags[k] + frac) * dt)


_ETHZ = {
    "real": (
        "robot_arm_w_color_camera_real.zip",
        "robot_arm/robot_arm_complete_bag_color_and_ir_base_link_sr300_hinge.csv",
        "robot_arm/robot_arm_complete_bag_color_and_ir_target_ir.csv",
    ),
    "sim": (
        "robot_arm_w_color_camera_sim.zip",
        "robot_arm_w_color_camera_sim/robot_arm_sim_hand.csv",
        "robot_arm_w_color_camera_sim/robot_arm_sim_camera.csv",
    ),
}


def load_ethz(
    which: str = "real",
    *,
    station_interval_s: float = 1.0,
    time_offset_s: float | str = "auto",
    method: str = "interpolate",
    max_gap_s: float = 0.1,
    folder: str | Path | None = None,
    sigmas: HandEyeSigmas | None = None,
) -> HandEyeData:
    """An ETH ASL robot-arm session (eye-in-hand) from its zip, time associated.

    Parameters
    ----------
    which
        "real" or "sim".
    station_interval_s
        Keep one associated pair per interval (the streams are 30-50 Hz).
    time_offset_s
        Added to the camera stamps; "auto" estimates it with
        :func:`estimate_time_offset`.
    method, max_gap_s
        See :func:`associate_streams`.
    folder
        Where the zips are (default ``shared/datasets/handeye/ethz``).
    """
    if which not in _ETHZ:
        raise InputError(f"which must be one of {sorted(_ETHZ)}, got {which!r}", field="which")
    zname, hand_member, cam_member = _ETHZ[which]
    zp = Path(folder) if folder is not None else handeye_shared_dir() / "ethz"
    zp = zp / zname
    th, H = read_pose_stream(zp, hand_member)
    tc, C_target_cam = read_pose_stream(zp, cam_member)
    offset = estimate_time_offset(th, H, tc, C_target_cam) if time_offset_s == "auto" else float(time_offset_s)
    t, Hs, Cs = associate_streams(th, H, tc, C_target_cam, method=method, time_offset_s=offset, max_gap_s=max_gap_s)
    if len(t) == 0:
        raise InputError("no camera stamp could be associated with the hand stream", path=zp)
    keep = [0]
    for k in range(1, len(t)):
        if t[k] - t[keep[-1]] >= station_interval_s:
            keep.append(k)
    idx = np.asarray(keep)
    return HandEyeData(
        setup="eye_in_hand",
        T_base_hand=Hs[idx],
        T_cam_target=np.stack([invert_transform(c) for c in Cs[idx]]),
        sigmas=HandEyeSigmas() if sigmas is None else sigmas,
        source=(
            f"{zp} ({which}; hand {hand_member.rsplit('/', 1)[-1]}, camera {cam_member.rsplit('/', 1)[-1]} "
            f"inverted to T_cam_target; time offset {offset * 1e3:+.1f} ms; {method}; one station per "
            f"{station_interval_s:g} s: {len(idx)} of {len(t)} associated pairs)"
        ),
    )


def _ethz_size(which: str) -> str:
    zp = handeye_shared_dir() / "ethz" / _ETHZ[which][0]
    with zipfile.ZipFile(zp) as zf:
        n = [zf.read(m).count(b"\n") for m in _ETHZ[which][1:]]
    return f"{n[0]} hand + {n[1]} camera poses"


def _ethz_available(which: str) -> Callable[[], bool]:
    return lambda: (handeye_shared_dir() / "ethz" / _ETHZ[which][0]).is_file()


register(
    DatasetInfo(
        name="st_handeye_calib_a",
        kind="handeye",
        description="Real eye-in-hand session: 22 chessboard images (9x11, 20.2 mm) with robot hand poses",
        units_frames="metres, px; hand poses T_base_hand; PnP T_cam_target; pixels of the board corners",
        source="shared/datasets/handeye/st_handeye_real/calib_a (st_handeye_graph, Koide & Menegatti 2019)",
        loader=_calib_a,
        size_fn=lambda: (
            f"{len(list((handeye_shared_dir() / 'st_handeye_real' / 'calib_a').glob('*_image.jpg')))} images"
        ),
        available_fn=lambda: (handeye_shared_dir() / "st_handeye_real" / "calib_a").is_dir(),
    )
)
for _which, _desc in (("real", "Real robot arm + SR300 camera"), ("sim", "Simulated robot arm + camera")):
    register(
        DatasetInfo(
            name=f"ethz_{_which}",
            kind="handeye",
            description=f"{_desc}: time-stamped pose streams, associated in time (ETH ASL hand_eye_calibration)",
            units_frames="metres; T_base_hand; T_cam_target (camera stream T_target_cam inverted)",
            source=f"shared/datasets/handeye/ethz/{_ETHZ[_which][0]}",
            loader=partial(load_ethz, _which),
            size_fn=partial(_ethz_size, _which),
            available_fn=_ethz_available(_which),
        )
    )
