"""Seeded synthetic hand/eye sessions with exact ground truth.

The generator places a camera around a planar chessboard (the views a person
would take when calibrating: the board in view, tilted up to ~40 deg, rolled
about the optical axis), then derives the hand poses from the ground-truth
``X`` and ``Y`` so that the hand/eye equation of :mod:`calgraph.estimation.handeye.data`
holds exactly before noise:

- eye-in-hand (``X = T_hand_cam``, ``Y = T_base_target``):
  ``T_base_hand_i = Y @ inv(T_cam_target_i) @ inv(X)``;
- eye-to-hand (``X = T_base_cam``, ``Y = T_hand_target``):
  ``T_base_hand_i = X @ T_cam_target_i @ inv(Y)``.

Consecutive stations differ by 15-60 deg of rotation about axes spread in
3-D (rejection sampling), the excitation the closed forms of Tsai-Lenz and
Park-Martin need.

Noise model (all 1-sigma, per axis, independent, from :class:`HandEyeSigmas`):

- hand poses: ``T_meas = T_true @ Exp(xi)``, ``xi = (w, v)`` in gtsam's
  ``Pose3`` tangent space (rotation first), ``w ~ N(0, hand_rot_rad^2 I3)``,
  ``v ~ N(0, hand_trans_m^2 I3)``;
- camera poses (``measurement="pose"``): the same right perturbation of
  ``T_cam_target`` with ``cam_rot_rad`` / ``cam_trans_m``;
- points (``measurement="points"``): the target points in the camera frame
  plus ``N(0, point_m^2 I3)``;
- pixels (``measurement="pixels"``): pinhole + OpenCV plumb-bob distortion
  projection plus ``N(0, pixel_px^2 I2)``; ``T_cam_target`` then holds the
  PnP pose of the noisy pixels (what a real pipeline has), not a noised truth.

Points behind the camera or outside the image are NaN in ``observed_points``
and ``pixels``. Outlier stations (``n_outliers``) get a gross error on the
camera measurement: the true ``T_cam_target`` is perturbed by
``outlier_rot_deg`` about a random axis and ``outlier_trans_m`` along a random
direction before the ordinary noise is applied; ``truth.outliers`` flags them.

Degenerate motions for observability tests: :func:`make_degenerate_session`
("one_axis": all relative rotations about one axis; "pure_translation": no
rotation at all).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.datasets.registry import DatasetInfo, register
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import (
    PinholeCamera,
    invert_transform,
    project_points,
    rotation_about,
    rotation_angles,
    transform_from_rt,
    transform_from_twist,
    uniform_rotation,
)
from calgraph.estimation.handeye.data import SETUPS, HandEyeData, HandEyeSigmas, HandEyeTruth
from calgraph.perception.chessboard import DEFAULT_BOARD, Chessboard, solve_pnp

__all__ = [
    "MEASUREMENTS",
    "DEGENERATE_KINDS",
    "DEFAULT_CAMERA",
    "make_random_session",
    "make_degenerate_session",
    "session_from_views",
    "sample_views",
    "random_X_Y",
]

MEASUREMENTS = ("pose", "points", "pixels")
DEGENERATE_KINDS = ("one_axis", "pure_translation")

FloatArray = NDArray[np.float64]


DEFAULT_CAMERA = PinholeCamera()


# ---------------------------------------------------------------------------------------------
# small Lie-group helpers (gtsam's Pose3 conventions: tangent (w, v), rotation first)


def _random_unit(rng: np.random.Generator) -> FloatArray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _perturb(T: FloatArray, rot_sigma: float, trans_sigma: float, rng: np.random.Generator) -> FloatArray:
    xi = np.concatenate([rng.normal(0.0, 1.0, 3) * rot_sigma, rng.normal(0.0, 1.0, 3) * trans_sigma])
    return T @ transform_from_twist(xi)


# ---------------------------------------------------------------------------------------------
# camera model


def _visible_pixels(points_cam: FloatArray, camera: PinholeCamera) -> FloatArray:
    """Pixels of the points, NaN where behind the camera, outside the image, or beyond the distortion fold."""
    uv = project_points(points_cam, camera.K, camera.dist)
    with np.errstate(invalid="ignore"):
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
        # beyond ~60 deg off-axis a strong barrel model folds back into the image: not a real view
        z = points_cam[:, 2]
        off_axis = np.linalg.norm(points_cam[:, :2], axis=1) / np.where(z > 0, z, np.inf)
        inside &= off_axis < np.tan(np.deg2rad(60.0))
    uv[~inside] = np.nan
    return uv


def _look_at(position: FloatArray, target: FloatArray, roll_rad: float) -> FloatArray:
    """(4, 4) ``T_target_cam`` of a camera at ``position`` whose optical (z) axis points at ``target``."""
    z = target - position
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1) @ rotation_about([0, 0, 1], roll_rad)
    return transform_from_rt(R, position)


def sample_views(
    n_stations: int,
    rng: np.random.Generator,
    *,
    board: Chessboard = DEFAULT_BOARD,
    camera: PinholeCamera = DEFAULT_CAMERA,
    distance_m: tuple[float, float] = (0.35, 0.7),
    max_tilt_deg: float = 40.0,
    max_roll_deg: float = 90.0,
    relative_angle_deg: tuple[float, float] = (15.0, 60.0),
    min_visible_fraction: float = 0.75,
    max_tries: int = 100_000,
) -> FloatArray:
    """Random camera views of the board: (N, 4, 4) ``T_target_cam``.

    The camera sits on the board's -z side at ``distance_m`` from a point
    jittered around the board centre, its viewing direction tilted up to
    ``max_tilt_deg`` from the board normal, rolled up to ``max_roll_deg``
    about its optical axis. A view is kept when at least
    ``min_visible_fraction`` of the corners project into the image and its
    rotation differs from the previous kept view by an angle within
    ``relative_angle_deg``.
    """
    if n_stations < 1:
        raise InputError(f"n_stations must be >= 1, got {n_stations}", field="n_stations")
    pts = board.points
    size = np.ptp(pts, axis=0)
    lo, hi = np.deg2rad(relative_angle_deg[0]), np.deg2rad(relative_angle_deg[1])
    views: list[FloatArray] = []
    for _ in range(max_tries):
        tilt = np.deg2rad(max_tilt_deg) * np.sqrt(rng.uniform())
        az = rng.uniform(0, 2 * np.pi)
        d = rng.uniform(*distance_m)
        aim = board.center + np.concatenate([rng.uniform(-0.15, 0.15, 2) * size[:2], [0.0]])
        direction = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), -np.cos(tilt)])
        T = _look_at(aim + d * direction, aim, rng.uniform(-1, 1) * np.deg2rad(max_roll_deg))
        if views:
            ang = rotation_angles(views[-1][:3, :3].T @ T[:3, :3])
            if not lo <= ang <= hi:
                continue
        p_cam = (invert_transform(T) @ np.c_[pts, np.ones(len(pts))].T).T[:, :3]
        if np.mean(np.isfinite(_visible_pixels(p_cam, camera)[:, 0])) < min_visible_fraction:
            continue
        views.append(T)
        if len(views) == n_stations:
            return np.stack(views)
    raise InputError(f"could not sample {n_stations} views satisfying the constraints in {max_tries} tries")


def random_X_Y(setup: str, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """Plausible random ground truth ``(X, Y)`` for ``setup``.

    eye-in-hand: ``X = T_hand_cam`` (uniform rotation, translation within 10 cm),
    ``Y = T_base_target`` (board ~0.6 m in front of the base, random yaw).
    eye-to-hand: ``X = T_base_cam`` (camera ~1 m from the base, uniform rotation),
    ``Y = T_hand_target`` (uniform rotation, translation within 10 cm).
    """
    _check_setup(setup)
    small = transform_from_rt(uniform_rotation(rng), rng.uniform(-0.1, 0.1, 3))
    yaw = rotation_about([0, 0, 1], rng.uniform(-np.pi, np.pi))
    if setup == "eye_in_hand":
        Y = transform_from_rt(yaw, np.array([0.6, 0.0, 0.0]) + rng.uniform(-0.1, 0.1, 3))
        return small, Y
    X = transform_from_rt(uniform_rotation(rng), np.array([0.9, 0.0, 0.6]) + rng.uniform(-0.1, 0.1, 3))
    return X, small


def _check_setup(setup: str) -> None:
    if setup not in SETUPS:
        raise InputError(f"setup must be one of {SETUPS}, got {setup!r}", field="setup")


def session_from_views(
    T_target_cam: ArrayLike,
    *,
    setup: str,
    X: ArrayLike,
    Y: ArrayLike,
    rng: np.random.Generator,
    sigmas: HandEyeSigmas,
    measurement: str = "pose",
    board: Chessboard = DEFAULT_BOARD,
    camera: PinholeCamera = DEFAULT_CAMERA,
    outliers: ArrayLike | None = None,
    outlier_rot_deg: float = 5.0,
    outlier_trans_m: float = 0.02,
    true_hand: ArrayLike | None = None,
    joints: ArrayLike | None = None,
    measured_hand: ArrayLike | None = None,
    source: str = "",
) -> HandEyeData:
    """Turn true camera views into a noisy :class:`HandEyeData` (the generator's common back end).

    Parameters
    ----------
    T_target_cam
        (N, 4, 4) true camera poses in the target frame.
    setup, X, Y
        Setup and ground truth (see :mod:`calgraph.estimation.handeye.data`).
    rng, sigmas, measurement
        Noise source, 1-sigma noise, and "pose" | "points" | "pixels".
    outliers
        (N,) bool, stations whose camera measurement gets a gross error.
    true_hand
        (N, 4, 4) true hand poses if already known (the arm generator); they
        must satisfy the hand/eye equation with the views. Default: derived.
    joints
        (N, n) measured joint angles to store, if any.
    measured_hand
        (N, 4, 4) measured hand poses if the caller made them (joint noise
        propagated through forward kinematics); default: ``true_hand`` with
        the right-perturbation noise of ``sigmas``.
    """
    _check_setup(setup)
    if measurement not in MEASUREMENTS:
        raise InputError(f"measurement must be one of {MEASUREMENTS}, got {measurement!r}", field="measurement")
    V = np.asarray(T_target_cam, dtype=float)
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    n = V.shape[0]
    C_true = np.stack([invert_transform(v) for v in V])  # T_cam_target
    if true_hand is None:
        if setup == "eye_in_hand":
            H_true = np.stack([Y @ invert_transform(c) @ invert_transform(X) for c in C_true])
        else:
            H_true = np.stack([X @ c @ invert_transform(Y) for c in C_true])
    else:
        H_true = np.asarray(true_hand, dtype=float)
    out = np.zeros(n, dtype=bool) if outliers is None else np.asarray(outliers, dtype=bool)

    if measured_hand is None:
        H_meas = np.stack([_perturb(h, sigmas.hand_rot_rad, sigmas.hand_trans_m, rng) for h in H_true])
    else:
        H_meas = np.asarray(measured_hand, dtype=float)

    C_gen = C_true.copy()  # the pose the camera measurement is generated from (gross error on outliers)
    for i in np.flatnonzero(out):
        gross = transform_from_rt(rotation_about(_random_unit(rng), np.deg2rad(outlier_rot_deg)), np.zeros(3))
        gross[:3, 3] = outlier_trans_m * _random_unit(rng)
        C_gen[i] = C_gen[i] @ gross

    pts = board.points
    pts_h = np.c_[pts, np.ones(len(pts))]
    kwargs: dict[str, Any] = {}
    if measurement == "pose":
        kwargs["T_cam_target"] = np.stack([_perturb(c, sigmas.cam_rot_rad, sigmas.cam_trans_m, rng) for c in C_gen])
    else:
        p_cam = np.einsum("nij,mj->nmi", C_gen, pts_h)[:, :, :3]
        seen = np.stack([np.isfinite(_visible_pixels(p, camera)[:, 0]) for p in p_cam])
        kwargs["target_points"] = pts
        if measurement == "points":
            obs = p_cam + rng.normal(0.0, 1.0, p_cam.shape) * sigmas.point_m
            obs[~seen] = np.nan
            kwargs["observed_points"] = obs
        else:
            uv = np.stack([project_points(p, camera.K, camera.dist) for p in p_cam])
            uv = uv + rng.normal(0.0, 1.0, uv.shape) * sigmas.pixel_px
            uv[~seen] = np.nan
            kwargs["pixels"] = uv
            kwargs["T_cam_target"] = np.stack([_pnp(pts, px, camera) for px in uv])
        kwargs.update(K=camera.K, dist=np.asarray(camera.dist, dtype=float), image_size=(camera.width, camera.height))
    return HandEyeData(
        setup=setup,
        T_base_hand=H_meas,
        sigmas=sigmas,
        truth=HandEyeTruth(X=X.copy(), Y=Y.copy(), T_base_hand=H_true, outliers=out),
        joints=None if joints is None else np.asarray(joints, dtype=float),
        source=source,
        **kwargs,
    )


def _pnp(points: FloatArray, pixels: FloatArray, camera: PinholeCamera) -> FloatArray:
    """T_cam_target from the seen pixels of the board by OpenCV's iterative PnP (NaN pose if < 4 seen)."""
    T = solve_pnp(points, pixels, camera.K, np.asarray(camera.dist, dtype=float))
    return np.full((4, 4), np.nan) if T is None else T


def make_random_session(
    n_stations: int = 20,
    setup: str = "eye_in_hand",
    sigmas: HandEyeSigmas | None = None,
    seed: int = 0,
    n_outliers: int = 0,
    measurement: str = "pose",
    *,
    board: Chessboard = DEFAULT_BOARD,
    camera: PinholeCamera = DEFAULT_CAMERA,
    X: ArrayLike | None = None,
    Y: ArrayLike | None = None,
    outlier_rot_deg: float = 5.0,
    outlier_trans_m: float = 0.02,
    min_visible_fraction: float = 0.75,
    distance_m: tuple[float, float] = (0.35, 0.7),
) -> HandEyeData:
    """A seeded random, well-excited hand/eye session.

    Parameters
    ----------
    n_stations
        Number of stations N.
    setup
        "eye_in_hand" (``X = T_hand_cam``, ``Y = T_base_target``) or
        "eye_to_hand" (``X = T_base_cam``, ``Y = T_hand_target``).
    sigmas
        Noise (default :class:`HandEyeSigmas`: 0.1 deg, 1 mm, 1 mm, 0.5 px);
        ``HandEyeSigmas(0, 0, 0, 0, 0, 0)`` gives exact data.
    seed
        The only source of randomness.
    n_outliers
        Stations (chosen at random) with a gross camera-measurement error.
    measurement
        "pose" (``T_cam_target``), "points" (``target_points`` +
        ``observed_points``) or "pixels" (``target_points`` + ``pixels`` +
        intrinsics, and the PnP ``T_cam_target`` of the noisy pixels).
    X, Y
        Ground truth (4, 4); random (:func:`random_X_Y`) when None.

    Returns
    -------
    HandEyeData with ``truth`` set (true X, Y, true hand poses, outlier flags).
    """
    _check_setup(setup)
    if not 0 <= n_outliers <= n_stations:
        raise InputError(f"n_outliers must be in [0, {n_stations}], got {n_outliers}", field="n_outliers")
    sigmas = HandEyeSigmas() if sigmas is None else sigmas
    rng = np.random.default_rng(seed)
    X0, Y0 = random_X_Y(setup, rng)
    X_ = X0 if X is None else np.asarray(X, dtype=float)
    Y_ = Y0 if Y is None else np.asarray(Y, dtype=float)
    views = sample_views(
        n_stations, rng, board=board, camera=camera, min_visible_fraction=min_visible_fraction, distance_m=distance_m
    )
    out = np.zeros(n_stations, dtype=bool)
    out[rng.choice(n_stations, size=n_outliers, replace=False)] = True
    return session_from_views(
        views,
        setup=setup,
        X=X_,
        Y=Y_,
        rng=rng,
        sigmas=sigmas,
        measurement=measurement,
        board=board,
        camera=camera,
        outliers=out,
        outlier_rot_deg=outlier_rot_deg,
        outlier_trans_m=outlier_trans_m,
        source=f"handeye_synth(setup={setup}, measurement={measurement}, n={n_stations}, seed={seed})",
    )


def make_degenerate_session(
    kind: str,
    n_stations: int = 10,
    setup: str = "eye_in_hand",
    sigmas: HandEyeSigmas | None = None,
    seed: int = 0,
    measurement: str = "pose",
    *,
    axis_cam: ArrayLike = (0.0, 0.0, 1.0),
    board: Chessboard = DEFAULT_BOARD,
    camera: PinholeCamera = DEFAULT_CAMERA,
    X: ArrayLike | None = None,
    Y: ArrayLike | None = None,
) -> HandEyeData:
    """A session whose motions leave part of X unobservable.

    kind
        "one_axis": every camera (hence hand) rotation is about one fixed
        axis, ``axis_cam`` in the camera frame (default the optical axis), with
        angles spread over +-60 deg and translations within the board plane.
        The relative hand rotations are then all about ``R_X @ axis_cam``
        (eye-in-hand: ``inv(H_i) @ H_j`` in the hand frame; eye-to-hand:
        ``H_i @ inv(H_j)`` in the base frame) and the translation of X along
        that axis cannot be recovered (Tsai & Lenz 1989; Park & Martin 1994 need two
        non-parallel axes).
        "pure_translation": all stations share one orientation; the rotation
        of X is then undetermined (and so is its translation).
    """
    _check_setup(setup)
    if kind not in DEGENERATE_KINDS:
        raise InputError(f"kind must be one of {DEGENERATE_KINDS}, got {kind!r}", field="kind")
    sigmas = HandEyeSigmas() if sigmas is None else sigmas
    rng = np.random.default_rng(seed)
    X0, Y0 = random_X_Y(setup, rng)
    X_ = X0 if X is None else np.asarray(X, dtype=float)
    Y_ = Y0 if Y is None else np.asarray(Y, dtype=float)
    axis = np.asarray(axis_cam, dtype=float).reshape(3)
    axis = axis / np.linalg.norm(axis)
    base = _look_at(board.center + np.array([0.0, 0.0, -0.5]), board.center, 0.0)
    views = []
    angles = np.linspace(-np.deg2rad(60), np.deg2rad(60), n_stations)
    rng.shuffle(angles)
    for i in range(n_stations):
        T = base.copy()
        if kind == "one_axis":
            T[:3, :3] = base[:3, :3] @ rotation_about(axis, angles[i])
        T[:3, 3] = base[:3, 3] + np.array([*rng.uniform(-0.05, 0.05, 2), rng.uniform(-0.1, 0.1)])
        views.append(T)
    return session_from_views(
        np.stack(views),
        setup=setup,
        X=X_,
        Y=Y_,
        rng=rng,
        sigmas=sigmas,
        measurement=measurement,
        board=board,
        camera=camera,
        source=f"handeye_synth_degenerate(kind={kind}, setup={setup}, n={n_stations}, seed={seed})",
    )


def _with_measurement(setup: str, measurement: str) -> Any:
    def loader(seed: int = 0, n_stations: int = 20, **kw: Any) -> HandEyeData:
        kw.setdefault("setup", setup)
        kw.setdefault("measurement", measurement)
        return make_random_session(n_stations=n_stations, seed=seed, **kw)

    return loader


_UNITS = "metres, radians; X = T_hand_cam, Y = T_base_target (eye-in-hand) or X = T_base_cam, Y = T_hand_target"
for _name, _setup, _meas, _desc in [
    ("handeye_synth", "eye_in_hand", "pose", "Synthetic eye-in-hand session, full camera poses"),
    ("handeye_synth_eye_to_hand", "eye_to_hand", "pose", "Synthetic eye-to-hand session, full camera poses"),
    ("handeye_synth_points", "eye_in_hand", "points", "Synthetic eye-in-hand, 9x11 board corners in camera frame"),
    ("handeye_synth_pixels", "eye_in_hand", "pixels", "Synthetic eye-in-hand, board corner pixels + PnP poses"),
]:
    register(
        DatasetInfo(
            name=_name,
            kind="handeye",
            description=_desc,
            units_frames=_UNITS,
            source="synthetic, seeded (params: seed, n_stations, sigmas, n_outliers, ...)",
            loader=_with_measurement(_setup, _meas),
            size_fn=lambda: "20 stations (n_stations=)",
        )
    )
