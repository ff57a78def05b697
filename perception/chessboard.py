"""Planar calibration boards in images: chessboard and ChArUco detection, corner ordering, board pose by PnP.

Chessboard corners are detected with OpenCV (``findChessboardCorners`` + ``cornerSubPix``, falling
back to ``findChessboardCornersSB``); the board pose ``T_cam_target`` comes from ``solvePnP`` with
the camera's intrinsics and distortion (:func:`pnp_pose`).

The corner ordering is canonicalised (:func:`canonicalise_board_orderings`): a symmetric board
(even x even squares, as the 10 x 12-square board of the st_handeye data) can be returned by the
detector in either of two orders 180 deg apart, and a detector may also return a mirrored order.
Mirrored orders are detected per image (the board normal of the PnP pose must point away from the
camera, as in :class:`Chessboard`) and re-indexed; the 180 deg ambiguity cannot be seen in one
image and is resolved over the session with the hand poses: the rotation angle of every relative
hand motion equals that of the corresponding relative camera motion (AX = XB is a conjugation,
Tsai & Lenz 1989), which a flipped station breaks. Of the two consistent global choices the one
whose board x axis points to the image's right on average (sum of ``R_cam_target[0, 0]`` > 0) is
kept.

ChArUco boards (:class:`CharucoBoard`, :func:`detect_charuco`) need no canonicalisation: marker
ids make the ordering unambiguous.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import project_points, rotation_angles, transform_from_rt

__all__ = [
    "Chessboard",
    "DEFAULT_BOARD",
    "detect_chessboard",
    "solve_pnp",
    "pnp_pose",
    "canonicalise_board_orderings",
    "motion_angle_residuals",
    "CharucoBoard",
    "detect_charuco",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Chessboard:
    """A planar chessboard target: ``cols`` x ``rows`` inner corners, ``square_m`` apart.

    Corner ``k = r * cols + c`` sits at ``(c * square_m, r * square_m, 0)`` in
    the target frame (OpenCV's ``findChessboardCorners`` row-major order with
    ``patternSize = (cols, rows)``); the board's normal is the target z axis.
    Default: 9 x 11 inner corners, 20.2 mm squares, as in the st_handeye data.
    """

    cols: int = 9
    rows: int = 11
    square_m: float = 0.0202

    @property
    def points(self) -> FloatArray:
        """(cols * rows, 3) corner positions in the target frame, metres."""
        r, c = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        return np.stack([c.ravel() * self.square_m, r.ravel() * self.square_m, np.zeros(r.size)], axis=1)

    @property
    def center(self) -> FloatArray:
        """(3,) centre of the corner grid in the target frame, metres."""
        return np.array([(self.cols - 1) * self.square_m / 2, (self.rows - 1) * self.square_m / 2, 0.0])


DEFAULT_BOARD = Chessboard()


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


def solve_pnp(points: FloatArray, pixels: FloatArray, K: ArrayLike, dist: ArrayLike) -> FloatArray | None:
    """``T_cam_target`` (4, 4) by OpenCV's iterative PnP on the finite pixels, or None (fewer than 4 seen, or failed).

    ``points`` (M, 3) in the target frame, metres; ``pixels`` (M, 2), NaN where unseen; ``K`` (3, 3),
    ``dist`` OpenCV plumb-bob coefficients, passed to ``cv2.solvePnP`` as given.
    """
    import cv2

    ok = np.isfinite(pixels[:, 0])
    if ok.sum() < 4:
        return None
    good, rvec, tvec = cv2.solvePnP(points[ok], pixels[ok], K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not good:
        return None
    return transform_from_rt(cv2.Rodrigues(rvec)[0], tvec.ravel())


def pnp_pose(points: FloatArray, pixels: FloatArray, K: ArrayLike, dist: ArrayLike) -> tuple[FloatArray, float]:
    """``T_cam_target`` (4, 4) by OpenCV's iterative PnP on the finite pixels, and the RMS reprojection error (px)."""
    ok = np.isfinite(pixels[:, 0])
    if ok.sum() < 4:
        raise InputError(f"PnP needs >= 4 points, got {int(ok.sum())}", field="pixels")
    K = np.asarray(K, dtype=float)
    dist = np.asarray(dist, dtype=float)
    T = solve_pnp(points, pixels, K, dist)
    if T is None:
        raise InputError("PnP failed", field="pixels")
    p_cam = (T @ np.c_[points[ok], np.ones(int(ok.sum()))].T).T[:, :3]
    rms = float(np.sqrt(np.mean(np.sum((project_points(p_cam, K, dist) - pixels[ok]) ** 2, axis=1))))
    return T, rms


def _mirror(board: Chessboard) -> NDArray[np.intp]:
    """Index map reversing the columns in each row (a mirror of the grid)."""
    idx = np.arange(board.rows * board.cols).reshape(board.rows, board.cols)
    return idx[:, ::-1].ravel()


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
    a_hand = _hand_angles(H)
    Rz = np.diag([-1.0, -1.0, 1.0])

    def cam_angle(i: int, si: bool, j: int, sj: bool) -> float:
        Ri = C[i, :3, :3] @ Rz if si else C[i, :3, :3]
        Rj = C[j, :3, :3] @ Rz if sj else C[j, :3, :3]
        return float(rotation_angles(Ri @ Rj.T))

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
    return px, C, mirrored, flips, _angle_residuals(a_hand, C)


def _hand_angles(H: FloatArray) -> FloatArray:
    """(N, N) rotation angles (rad) of the relative hand motions ``R_i^T R_j``."""
    n = len(H)
    return np.array([[rotation_angles(H[i, :3, :3].T @ H[j, :3, :3]) for j in range(n)] for i in range(n)])


def _angle_residuals(a_hand: FloatArray, C: FloatArray) -> FloatArray:
    """(N,) per station: median over the others of |angle(hand motion) - angle(camera motion)| (rad)."""
    n = len(C)
    return np.array(
        [
            np.median([abs(rotation_angles(C[i, :3, :3] @ C[j, :3, :3].T) - a_hand[i, j]) for i in range(n) if i != j])
            for j in range(n)
        ]
    )


def motion_angle_residuals(T_base_hand: ArrayLike, T_cam_target: ArrayLike) -> FloatArray:
    """(N,) per station, median over the other stations of |angle(hand motion) - angle(camera motion)|, radians.

    AX = XB is a conjugation, so the relative hand and camera motions of two stations rotate by
    the same angle (Tsai & Lenz 1989): a large value marks a station inconsistent with the rest
    (a wrong corner ordering, a bad detection). ``T_base_hand``, ``T_cam_target`` are (N, 4, 4);
    either setup (only relative rotation angles are used).
    """
    H = np.asarray(T_base_hand, dtype=float)
    return _angle_residuals(_hand_angles(H), np.asarray(T_cam_target, dtype=float))


# ---------------------------------------------------------------------------------------------
# ChArUco boards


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
