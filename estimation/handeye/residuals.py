"""Hand/eye factor residuals with their analytic identification Jacobians, and the per-station measurements.

The model (see :mod:`calgraph.estimation.handeye.closed_form` for the setups): for every station i::

    B_i_predicted = X^-1 @ A_i^-1 @ Y

with ``A_i`` the hand term (``T_base_hand_i`` eye-in-hand, its inverse eye-to-hand), ``X`` the
camera mount and ``Y`` the target pose. Unknowns in the graph are ``X``, ``Y`` and, with
errors in variables (the default), every true hand pose ``T_base_hand_i``, each tied to its
measured value by a prior. One factor per station compares the prediction with the
measurement, in one of three residuals:

- ``"pose"``: ``r = Log(B_meas^-1 B_pred)`` (6), whitened by the camera pose sigmas;
- ``"position"``: ``r_j = B_pred q_j - p_j`` (3 per seen target point ``q_j``);
- ``"reprojection"``: ``r_j = pi(K, dist, B_pred q_j) - u_j`` (2 per seen pixel), pinhole
  with OpenCV plumb-bob distortion (k1, k2, p1, p2, k3).

Noise convention: every measured pose is the truth right-multiplied by ``Exp(n)``,
``n ~ N(0, diag(sigma_rot^2 I3, sigma_trans^2 I3))`` (gtsam's Pose3 tangent convention).

Identification Jacobian (in the spirit of H. Zhuang & Z. Qu 1994, "A new identification Jacobian
for robotic hand/eye calibration", IEEE T-SMC 24(8), and of the AX = YB formulation of Zhuang,
Roth & Sudhakar 1994, IEEE T-RA 10(4); derived here for this residual and parameterisation).
With right perturbations ``X Exp(xi_X)``, ``Y Exp(xi_Y)``, ``H_i Exp(xi_H)``, ``B_pred`` moves
to ``B_pred Exp(eta)`` with, to first order::

    eta = -Ad(B_pred^-1) xi_X + xi_Y + G xi_H
    G   = -Ad(Y^-1 A_i)  (eye-in-hand)      G = Ad(Y^-1)  (eye-to-hand)

so each residual's Jacobian is (d r / d eta) times these 6x6 blocks: ``Jr^-1(r)`` for the pose
residual, ``R_pred [-[q]x, I]`` for points, and the projection derivative times that for pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.geometry import (
    adjoint,
    project_points_with_jacobian,
    skew,
    twist_from_transform,
)
from calgraph.estimation.geometry.camera import intrinsics_jacobian
from calgraph.estimation.handeye.data import HandEyeData
from calgraph.estimation.handeye.options import RESIDUALS

__all__ = [
    "RESIDUALS",
    "pose_residual",
    "position_residual",
    "reprojection_residual",
    "reprojection_residual_intrinsics",
]

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------------------------
# the residuals and their Jacobians (numpy; the factors' hot path)
# ---------------------------------------------------------------------------------------------


def _inv(T: FloatArray) -> FloatArray:
    """Rigid inverse without validation (hot path of the factors)."""
    out = np.empty((4, 4))
    Rt = T[:3, :3].T
    out[:3, :3] = Rt
    out[:3, 3] = -Rt @ T[:3, 3]
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


_EMPTY = np.zeros((0, 6))
_EYE6 = np.eye(6)
_EYE6.setflags(write=False)


def _eta_blocks(
    setup: str, X: FloatArray, Y: FloatArray, H: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``B_pred`` and the 6x6 blocks ``d eta / d xi_X``, ``d eta / d xi_Y``, ``d eta / d xi_H``."""
    Yinv = _inv(Y)
    if setup == "eye_in_hand":
        Ainv = _inv(H)
        G = -adjoint(Yinv @ H)
    else:
        Ainv = H
        G = adjoint(Yinv)
    B = _inv(X) @ Ainv @ Y
    return B, -adjoint(_inv(B)), _EYE6, G


def pose_residual(
    setup: str, X: FloatArray, Y: FloatArray, H: FloatArray, B_meas: FloatArray, *, jacobians: bool = True
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Pose residual ``Log(B_meas^-1 B_pred)`` (6,) and its Jacobians (6, 6) w.r.t. X, Y and the hand pose.

    ``X``, ``Y``, ``H = T_base_hand``, ``B_meas = T_cam_target`` are (4, 4); Jacobians are w.r.t.
    right perturbations (gtsam's Pose3 tangent, rotation first).
    """
    if not jacobians:
        Ainv = _inv(H) if setup == "eye_in_hand" else H
        r = twist_from_transform(_inv(B_meas) @ _inv(X) @ Ainv @ Y)
        return r, _EMPTY, _EMPTY, _EMPTY
    B, dX, dY, dH = _eta_blocks(setup, X, Y, H)
    r = twist_from_transform(_inv(B_meas) @ B)
    Jl = np.asarray(gtsam.Pose3.LogmapDerivative(r), dtype=float)
    return r, Jl @ dX, Jl @ dY, Jl @ dH


def _pose_residual_gtsam(setup: str, X: Any, Y: Any, H: Any, Bm_inv: Any, jacobians: bool) -> tuple[Any, ...]:
    """:func:`pose_residual` on gtsam.Pose3 objects (the factor's hot path; same maths)."""
    Ainv = H.inverse() if setup == "eye_in_hand" else H
    B = X.inverse().compose(Ainv).compose(Y)
    r = gtsam.Pose3.Logmap(Bm_inv.compose(B))
    if not jacobians:
        return (r,)
    Jl = gtsam.Pose3.LogmapDerivative(r)
    Yinv = Y.inverse()
    G = -Yinv.compose(H).AdjointMap() if setup == "eye_in_hand" else Yinv.AdjointMap()
    return r, -Jl @ B.inverse().AdjointMap(), Jl, Jl @ G


def position_residual(
    setup: str, X: FloatArray, Y: FloatArray, H: FloatArray, q: FloatArray, p_meas: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Point residuals ``B_pred q_j - p_j`` stacked (3M,) and Jacobians (3M, 6) w.r.t. X, Y, hand.

    ``q`` (M, 3) target points in the target frame, ``p_meas`` (M, 3) the same points measured
    in the camera frame (only seen points; metres).
    """
    B, dX, dY, dH = _eta_blocks(setup, X, Y, H)
    R = B[:3, :3]
    pc = q @ R.T + B[:3, 3]
    r = (pc - p_meas).reshape(-1)
    m = q.shape[0]
    D = np.zeros((m, 3, 6))  # d p_cam / d eta = R [-[q]x, I]
    D[:, :, 3:] = R
    # R @ (-[q]x) = -[R q]x R ; build per point
    Rq = q @ R.T
    D[:, 0, :3] = -(np.stack([np.zeros(m), -Rq[:, 2], Rq[:, 1]], axis=1) @ R)
    D[:, 1, :3] = -(np.stack([Rq[:, 2], np.zeros(m), -Rq[:, 0]], axis=1) @ R)
    D[:, 2, :3] = -(np.stack([-Rq[:, 1], Rq[:, 0], np.zeros(m)], axis=1) @ R)
    D2 = D.reshape(3 * m, 6)
    return r, D2 @ dX, D2 @ dY, D2 @ dH


def reprojection_residual(
    setup: str,
    X: FloatArray,
    Y: FloatArray,
    H: FloatArray,
    q: FloatArray,
    u_meas: FloatArray,
    K: FloatArray,
    dist: FloatArray | None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Reprojection residuals ``pi(B_pred q_j) - u_j`` stacked (2M,) and Jacobians (2M, 6) w.r.t. X, Y, hand."""
    B, dX, dY, dH = _eta_blocks(setup, X, Y, H)
    R = B[:3, :3]
    pc = q @ R.T + B[:3, 3]
    u, Jp = project_points_with_jacobian(pc, K, dist)
    m = q.shape[0]
    D = np.zeros((m, 3, 6))
    D[:, :, 3:] = R
    for j in range(m):
        D[j, :, :3] = -skew(R @ q[j]) @ R
    D2 = np.einsum("mij,mjk->mik", Jp, D).reshape(2 * m, 6)
    return (u - u_meas).reshape(-1), D2 @ dX, D2 @ dY, D2 @ dH


def reprojection_residual_intrinsics(
    setup: str,
    X: FloatArray,
    Y: FloatArray,
    H: FloatArray,
    q: FloatArray,
    u_meas: FloatArray,
    K: FloatArray,
    dist: FloatArray | None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`reprojection_residual` and its Jacobian (2M, 9) w.r.t. the intrinsics
    ``(fx, fy, cx, cy, k1, k2, p1, p2, k3)`` (:data:`calgraph.estimation.geometry.camera.INTRINSICS`)."""
    r, jx, jy, jh = reprojection_residual(setup, X, Y, H, q, u_meas, K, dist)
    B = _inv(X) @ (_inv(H) if setup == "eye_in_hand" else H) @ Y
    pc = q @ B[:3, :3].T + B[:3, 3]
    return r, jx, jy, jh, intrinsics_jacobian(pc, K, dist).reshape(-1, 9)


# ---------------------------------------------------------------------------------------------
# measurements per station
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Station:
    kind: str
    B_meas: FloatArray | None = None
    q: FloatArray | None = None
    obs: FloatArray | None = None


def _stations(data: HandEyeData, residual: str) -> list[_Station]:
    n = data.n_stations
    if residual == "pose":
        assert data.T_cam_target is not None
        return [_Station("pose", B_meas=np.asarray(data.T_cam_target[i], dtype=float)) for i in range(n)]
    q = np.asarray(data.target_points, dtype=float)
    obs_all = np.asarray(data.observed_points if residual == "position" else data.pixels, dtype=float)
    out = []
    for i in range(n):
        seen = np.all(np.isfinite(obs_all[i]), axis=1)
        out.append(_Station(residual, q=q[seen], obs=obs_all[i][seen]))
    return out


def _station_eval(
    data: HandEyeData, st: _Station, X: FloatArray, Y: FloatArray, H: FloatArray, jacobians: bool = True
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    if st.kind == "pose":
        assert st.B_meas is not None
        return pose_residual(data.setup, X, Y, H, st.B_meas, jacobians=jacobians)
    assert st.q is not None and st.obs is not None
    if st.kind == "position":
        return position_residual(data.setup, X, Y, H, st.q, st.obs)
    assert data.K is not None
    return reprojection_residual(data.setup, X, Y, H, st.q, st.obs, np.asarray(data.K, dtype=float), data.dist)


def _station_sigmas(data: HandEyeData, st: _Station) -> FloatArray:
    s = data.sigmas
    if st.kind == "pose":
        return np.array([s.cam_rot_rad] * 3 + [s.cam_trans_m] * 3)
    assert st.obs is not None
    if st.kind == "position":
        return np.full(st.obs.size, s.point_m)
    return np.full(st.obs.size, s.pixel_px)


def _hand_sigmas(data: HandEyeData) -> FloatArray:
    s = data.sigmas
    return np.array([s.hand_rot_rad] * 3 + [s.hand_trans_m] * 3)
