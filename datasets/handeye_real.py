"""Loaders for the real hand/eye data in ``shared/datasets/handeye`` (see its README).

Image-folder sessions (st_handeye_real, Koide & Menegatti, RA-L 2019)
    ``NNN_image.jpg`` + ``NNN_pose.csv`` (4x4 ``T_base_hand``, metres,
    whitespace separated) per station, a ROS ``camera_info.yaml``
    (pinhole + plumb-bob). Chessboard corners are detected with OpenCV
    (``findChessboardCorners`` + ``cornerSubPix``, falling back to
    ``findChessboardCornersSB``), the board pose ``T_cam_target`` comes from
    ``solvePnP`` with the recorded intrinsics and distortion, and the pixels
    are kept for reprojection factors. Images where detection fails are
    skipped and reported (:class:`ImageSession`). Detection, corner-order
    canonicalisation and PnP are in :mod:`calgraph.perception.chessboard`.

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
    speeds (:func:`calgraph.estimation.handeye.time_offset.estimate_time_offset`),
    and stations are taken every ``station_interval_s``.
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
from numpy.typing import NDArray

from calgraph.datasets.registry import DatasetInfo, register, shared_dir
from calgraph.estimation.errors import InputError
from calgraph.estimation.files import read_text
from calgraph.estimation.geometry import as_transform, invert_transform, matrices_from_quat_xyzw
from calgraph.estimation.handeye.data import HandEyeData, HandEyeSigmas
from calgraph.estimation.handeye.time_offset import associate_streams, estimate_time_offset
from calgraph.perception.chessboard import (
    DEFAULT_BOARD,
    CharucoBoard,
    Chessboard,
    canonicalise_board_orderings,
    detect_charuco,
    detect_chessboard,
    motion_angle_residuals,
    pnp_pose,
)

__all__ = [
    "CameraInfo",
    "ImageSession",
    "read_camera_info",
    "read_pose_file",
    "load_image_session",
    "load_charuco_session",
    "detect_stations",
    "chessboard_session",
    "charuco_session",
    "read_pose_stream",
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


def _yaml_list(text: str, block: str, path: Path, aliases: tuple[str, ...] = ()) -> list[float]:
    """The ``data: [...]`` list of the mapping ``block`` (or an alias); ``!!opencv-matrix`` tags allowed."""
    names = "|".join(re.escape(b) for b in (block, *aliases))
    m = re.search(
        rf"^(?:{names}):[ \t]*(?:!!opencv-matrix)?[ \t]*\n(?:[ \t]+\w+:.*\n)*?[ \t]+data:\s*\[([^\]]*)\]",
        text,
        flags=re.M,
    )
    if m is None:
        raise InputError(f"missing {block}.data", path=path, field=block)
    try:
        return [float(v) for v in m.group(1).replace("\n", " ").split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{block}.data must be numbers", path=path, field=block) from None


def read_camera_info(path: str | Path) -> CameraInfo:
    """Read a ROS ``camera_info.yaml`` (plumb_bob) or an OpenCV calibration YAML: K, distortion, image size.

    The OpenCV form is what ``cv::FileStorage`` writes (``%YAML:1.0``, ``camera_matrix`` and
    ``distortion_coefficients`` as ``!!opencv-matrix`` with ``data: [...]``; ``cameraMatrix`` /
    ``distCoeffs`` are accepted too), with ``image_width`` and ``image_height``. Raises
    :class:`InputError` naming the file and field when something is missing or malformed.
    """
    p = Path(path)
    text = read_text(p)
    size = []
    for key in ("image_width", "image_height"):
        m = re.search(rf"^{key}:\s*(\d+)\s*$", text, flags=re.M)
        if m is None:
            raise InputError("missing or not an integer", path=p, field=key)
        size.append(int(m.group(1)))
    model = re.search(r"^distortion_model:\s*(\S+)", text, flags=re.M)
    if model is not None and model.group(1).strip("\"'") not in ("plumb_bob", "rational_polynomial"):
        raise InputError(f"unsupported distortion model {model.group(1)!r}", path=p, field="distortion_model")
    K = _yaml_list(text, "camera_matrix", p, ("cameraMatrix",))
    if len(K) != 9:
        raise InputError(f"expected 9 numbers, got {len(K)}", path=p, field="camera_matrix")
    d = _yaml_list(text, "distortion_coefficients", p, ("distCoeffs", "dist_coeffs"))
    if len(d) not in (4, 5, 8):
        raise InputError(f"expected 4, 5 or 8 numbers, got {len(d)}", path=p, field="distortion_coefficients")
    return CameraInfo(np.asarray(K, dtype=float).reshape(3, 3), np.asarray(d, dtype=float), (size[0], size[1]))


def read_pose_file(path: str | Path) -> FloatArray:
    """Read a 4x4 whitespace-separated transform (one row per line); validated by ``as_transform``."""
    p = Path(path)
    rows = [line.split() for line in read_text(p).splitlines() if line.strip()]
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


def detect_stations(
    items: list[tuple[str, Path, FloatArray | Path | None]],
    cam: CameraInfo,
    detect: Callable[[NDArray[Any]], tuple[FloatArray, str] | None],
    progress: Callable[[Any], Any] | None = None,
    *,
    where: str | Path = "",
) -> tuple[list[str], list[tuple[str, str]], FloatArray, FloatArray, list[str]]:
    """Run ``detect`` on each ``(id, image, hand pose)``: ids, skipped ``(id, reason)``, (N, 4, 4) H, pixels, detectors.

    The hand pose is a (4, 4) ``T_base_hand``, a pose file (:func:`read_pose_file`, read only for
    stations whose board is found) or None (station skipped: no pose). Raises :class:`InputError`
    (naming ``where``) if fewer than 3 stations remain, or if an image's size differs from ``cam``.
    """
    import cv2

    stations: list[str] = []
    skipped: list[tuple[str, str]] = []
    hands, pix = [], []
    detectors: list[str] = []
    it = progress(items) if progress is not None else items
    for sid, img_path, pose in it:
        if pose is None:
            skipped.append((sid, "no hand pose"))
            continue
        if isinstance(pose, Path) and not pose.is_file():
            skipped.append((sid, f"no {pose.name}"))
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
        hands.append(read_pose_file(pose) if isinstance(pose, Path) else np.asarray(pose, dtype=float))
        pix.append(det[0])
        detectors.append(det[1])
        stations.append(sid)
    if len(stations) < 3:
        raise InputError(f"only {len(stations)} usable stations (skipped: {skipped})", path=where or None)
    return stations, skipped, np.stack(hands), np.stack(pix), detectors


def _detect_folder(
    d: Path,
    cam: CameraInfo,
    image_suffix: str,
    pose_suffix: str,
    detect: Callable[[NDArray[Any]], tuple[FloatArray, str] | None],
    progress: Callable[[Any], Any] | None,
) -> tuple[list[str], list[tuple[str, str]], FloatArray, FloatArray, list[str]]:
    """:func:`detect_stations` on every ``NNN{image_suffix}`` paired with ``NNN{pose_suffix}``."""
    items: list[tuple[str, Path, FloatArray | Path | None]] = []
    for img_path in sorted(d.glob(f"*{image_suffix}")):
        sid = img_path.name[: -len(image_suffix)]
        items.append((sid, img_path, d / f"{sid}{pose_suffix}"))
    return detect_stations(items, cam, detect, progress, where=d)


def _names(skipped: list[tuple[str, str]]) -> list[str]:
    return [s for s, _ in skipped]


def _image_session_data(
    setup: str,
    H: FloatArray,
    C: FloatArray,
    points: FloatArray,
    pixels: FloatArray,
    cam: CameraInfo,
    sigmas: HandEyeSigmas | None,
    source: str,
) -> HandEyeData:
    """The :class:`HandEyeData` of an image session (board corners as pixels, PnP board poses)."""
    return HandEyeData(
        setup=setup,
        T_base_hand=H,
        T_cam_target=C,
        target_points=points,
        pixels=pixels,
        K=cam.K,
        dist=cam.dist,
        image_size=cam.image_size,
        sigmas=HandEyeSigmas() if sigmas is None else sigmas,
        source=source,
    )


def chessboard_session(
    detected: tuple[list[str], list[tuple[str, str]], FloatArray, FloatArray, list[str]],
    cam: CameraInfo,
    board: Chessboard,
    *,
    setup: str = "eye_in_hand",
    sigmas: HandEyeSigmas | None = None,
    source: str = "",
) -> ImageSession:
    """An :class:`ImageSession` from :func:`detect_stations` output: orderings canonicalised, PnP poses, RMS."""
    stations, skipped, H, pix, detectors = detected
    px, C, mirrored, flipped, resid = canonicalise_board_orderings(H, pix, cam.K, cam.dist, board)
    rms = np.array([pnp_pose(board.points, p, cam.K, cam.dist)[1] for p in px])
    data = _image_session_data(
        setup, H, C, board.points, px, cam, sigmas, f"{source} ({len(stations)} stations; skipped {_names(skipped)})"
    )
    return ImageSession(data, stations, skipped, rms, detectors, mirrored, flipped, np.rad2deg(resid))


def charuco_session(
    detected: tuple[list[str], list[tuple[str, str]], FloatArray, FloatArray, list[str]],
    cam: CameraInfo,
    board: CharucoBoard,
    *,
    setup: str = "eye_in_hand",
    sigmas: HandEyeSigmas | None = None,
    source: str = "",
) -> ImageSession:
    """An :class:`ImageSession` from :func:`detect_stations` output for a ChArUco board (PnP poses, RMS)."""
    stations, skipped, H, px, detectors = detected
    pts = board.points
    poses = [pnp_pose(pts, p, cam.K, cam.dist) for p in px]
    C = np.stack([c for c, _ in poses])
    resid = motion_angle_residuals(H, C)
    data = _image_session_data(
        setup,
        H,
        C,
        pts,
        px,
        cam,
        sigmas,
        f"{source} (ChArUco {board}; {len(stations)} stations; skipped {_names(skipped)})",
    )
    none = np.zeros(len(H), dtype=bool)
    return ImageSession(
        data, stations, skipped, np.array([r for _, r in poses]), detectors, none, none.copy(), np.rad2deg(resid)
    )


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
    detected = _detect_folder(
        d, cam, image_suffix, pose_suffix, lambda im: detect_chessboard(im, board, K=cam.K, dist=cam.dist), progress
    )
    return chessboard_session(detected, cam, board, setup=setup, sigmas=sigmas, source=str(d))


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
    detected = _detect_folder(
        d, cam, image_suffix, pose_suffix, lambda im: detect_charuco(im, board, min_corners), progress
    )
    return charuco_session(detected, cam, board, setup=setup, sigmas=sigmas, source=str(d))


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
    T = np.zeros((len(a), 4, 4))
    T[:, :3, :3] = matrices_from_quat_xyzw(a[:, 4:8])
    T[:, :3, 3] = a[:, 1:4]
    T[:, 3, 3] = 1.0
    return a[:, 0], T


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
