"""Ground-truth-free consistency measures of a hand/eye solution on a session.

With a solution ``X`` each station predicts the fixed partner ``Y``:
eye-in-hand ``Y_i = T_base_hand_i @ X @ T_cam_target_i`` (the target in the
base frame), eye-to-hand ``Y_i = inv(T_base_hand_i) @ X @ T_cam_target_i``
(the target in the hand frame). On real data without ground truth, the
spread of the ``Y_i`` is the standard quality measure (the smaller, the more
consistent X is with the data; noise sets its floor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import invert_transform, rotation_angle, transform_from_rt
from calgraph.estimation.handeye.data import HandEyeData

__all__ = ["PoseSpread", "predicted_Y", "mean_pose", "pose_spread", "target_spread", "reprojection_rms"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PoseSpread:
    """Spread of N poses about their mean: RMS and max rotation angle (deg) and translation distance (m)."""

    rot_rms_deg: float
    trans_rms_m: float
    rot_max_deg: float
    trans_max_m: float


def predicted_Y(data: HandEyeData, X: ArrayLike) -> FloatArray:
    """(N, 4, 4) the partner pose each station predicts from ``X`` (see the module docstring)."""
    if data.T_cam_target is None:
        raise InputError("the target spread needs camera poses T_cam_target", field="camera_poses")
    X = np.asarray(X, dtype=float)
    H = np.asarray(data.T_base_hand, dtype=float)
    if data.setup == "eye_to_hand":
        H = np.stack([invert_transform(h) for h in H])
    return np.einsum("nij,jk,nkl->nil", H, X, np.asarray(data.T_cam_target, dtype=float))


def mean_pose(T: ArrayLike) -> FloatArray:
    """(4, 4) mean of (N, 4, 4) poses: chordal L2 mean rotation (SVD of the mean matrix), mean translation."""
    T = np.asarray(T, dtype=float)
    U, _, Vt = np.linalg.svd(T[:, :3, :3].mean(axis=0))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return transform_from_rt(R, T[:, :3, 3].mean(axis=0))


def pose_spread(T: ArrayLike) -> PoseSpread:
    """Spread of (N, 4, 4) poses about :func:`mean_pose` (RMS over the N, not N - 1); NaN if any pose is not finite."""
    T = np.asarray(T, dtype=float)
    if not np.all(np.isfinite(T)):
        return PoseSpread(np.nan, np.nan, np.nan, np.nan)
    M = mean_pose(T)
    ang = np.array([np.rad2deg(rotation_angle(M[:3, :3].T @ t[:3, :3])) for t in T])
    dist = np.linalg.norm(T[:, :3, 3] - M[:3, 3], axis=1)
    return PoseSpread(
        rot_rms_deg=float(np.sqrt(np.mean(ang**2))),
        trans_rms_m=float(np.sqrt(np.mean(dist**2))),
        rot_max_deg=float(ang.max()),
        trans_max_m=float(dist.max()),
    )


def target_spread(data: HandEyeData, X: ArrayLike) -> PoseSpread:
    """:func:`pose_spread` of :func:`predicted_Y`: how consistently ``X`` explains the session."""
    return pose_spread(predicted_Y(data, X))


def reprojection_rms(
    data: HandEyeData,
    X: ArrayLike,
    *,
    K: ArrayLike | None = None,
    dist: ArrayLike | None = None,
    iterations: int = 20,
) -> tuple[float, FloatArray]:
    """RMS reprojection error (px) of the session's corners with ``X`` held fixed, and the best ``Y`` (4, 4).

    With X fixed and the measured hand poses, the one pose ``Y`` (the target in the base frame,
    eye-in-hand; in the hand frame, eye-to-hand) that best reprojects every detected corner of every
    station is found by Gauss-Newton (from the mean of :func:`predicted_Y`); the RMS is over all
    corners and both pixel coordinates' norm (``sqrt(mean |u_pred - u|^2)``). ``K`` / ``dist``
    default to the session's. For held-out data this measures how well X (and the intrinsics)
    transfer: every station must be explained by one board pose.
    """
    from calgraph.estimation.geometry.lie import transform_from_twist
    from calgraph.estimation.handeye.residuals import reprojection_residual

    if data.pixels is None or data.target_points is None:
        raise InputError("the reprojection RMS needs pixels and target points", field="pixels")
    Km = np.asarray(data.K if K is None else K, dtype=float)
    d = (
        None
        if (data.dist if dist is None else dist) is None
        else np.asarray(data.dist if dist is None else dist, dtype=float)
    )
    X = np.asarray(X, dtype=float)
    H = np.asarray(data.T_base_hand, dtype=float)
    q = np.asarray(data.target_points, dtype=float)
    px = np.asarray(data.pixels, dtype=float)
    seen = [np.all(np.isfinite(px[i]), axis=1) for i in range(data.n_stations)]
    Y = mean_pose(predicted_Y(data, X)) if data.T_cam_target is not None else np.eye(4)

    def stack(Yc: FloatArray) -> tuple[FloatArray, FloatArray]:
        rs, js = [], []
        for i in range(data.n_stations):
            r, _, jy, _ = reprojection_residual(data.setup, X, Yc, H[i], q[seen[i]], px[i][seen[i]], Km, d)
            rs.append(r)
            js.append(jy)
        return np.concatenate(rs), np.concatenate(js)

    r, J = stack(Y)
    for _ in range(iterations):
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        Y = Y @ transform_from_twist(step)
        r, J = stack(Y)
        if np.linalg.norm(step) < 1e-12:
            break
    return float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2) * 2)), Y
