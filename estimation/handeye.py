"""One-stage hand/eye calibration as a factor graph: identification Jacobians, observability, covariance.

The model (see :mod:`estimation.handeye_linear` for the setups): for every station i::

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

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from calgraph.datasets.handeye_types import HandEyeData, HandEyeSigmas
from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import (
    adjoint,
    distortion5,
    invert_transform,
    project_points_with_jacobian,
    skew,
    so3_log,
    transform_from_rt,
    twist_from_transform,
)
from calgraph.estimation.handeye_linear import LINEAR_METHODS, check_handeye_data, equation_terms, solve_linear
from calgraph.estimation.robust import check_kernel, robust_noise
from calgraph.estimation.solve import optimize

__all__ = [
    "RESIDUALS",
    "ROBUST_KERNELS",
    "METHODS",
    "Observability",
    "HandEyeResult",
    "pose_residual",
    "position_residual",
    "reprojection_residual",
    "camera_poses_from_points",
    "initial_guess",
    "build_graph",
    "stacked_jacobian",
    "analyse_observability",
    "check_motion_spread",
    "calibrate",
    "X_KEY",
    "Y_KEY",
    "hand_key",
]

FloatArray = NDArray[np.float64]

RESIDUALS = ("pose", "position", "reprojection")
ROBUST_KERNELS = ("huber", "cauchy")
METHODS = ("graph", *LINEAR_METHODS)

X_KEY = gtsam.symbol("x", 0)
Y_KEY = gtsam.symbol("y", 0)


def hand_key(i: int) -> int:
    """gtsam key of the true hand pose of station ``i``."""
    return int(gtsam.symbol("h", i))


# ---------------------------------------------------------------------------------------------
# Lie-group pieces in numpy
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


# ---------------------------------------------------------------------------------------------
# measurements per station, initial guess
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


def camera_poses_from_points(data: HandEyeData, residual: str) -> FloatArray:
    """Per-station ``T_cam_target`` (N, 4, 4) from points (Kabsch) or pixels (OpenCV PnP), for the initial guess."""
    from calgraph.estimation.geometry import umeyama

    out = []
    for st in _stations(data, residual):
        assert st.q is not None and st.obs is not None
        if residual == "position":
            al = umeyama(st.obs, st.q)  # maps target points onto camera-frame points
            out.append(np.asarray(al.T_a_b, dtype=float))
        else:
            import cv2

            assert data.K is not None
            ok, rvec, tvec = cv2.solvePnP(
                st.q.astype(np.float64),
                st.obs.astype(np.float64),
                np.asarray(data.K, dtype=float),
                distortion5(data.dist),
                flags=cv2.SOLVEPNP_ITERATIVE,
            )
            if not ok:
                raise DegenerateError("camera pose", "OpenCV solvePnP failed on a station")
            R, _ = cv2.Rodrigues(rvec)
            out.append(transform_from_rt(R, tvec.reshape(3)))
    return np.stack(out)


def initial_guess(
    data: HandEyeData, residual: str = "pose", method: str = "axyb", *, check: bool = True
) -> tuple[FloatArray, FloatArray]:
    """Closed-form ``(X, Y)`` to start the graph from (camera poses from points/pixels first if needed).

    ``check=False`` skips re-validating data that :func:`calibrate` has already checked.
    """
    if residual != "pose":
        from dataclasses import replace

        data = replace(data, T_cam_target=camera_poses_from_points(data, residual))
    return solve_linear(data, method, check=check or residual != "pose")


# ---------------------------------------------------------------------------------------------
# the graph
# ---------------------------------------------------------------------------------------------
def _noise(sigmas: FloatArray, robust: str | None, robust_k: float | None) -> Any:
    base = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas, dtype=float))
    return robust_noise(base, check_kernel(robust, ROBUST_KERNELS), robust_k)


def _make_factor(data: HandEyeData, st: _Station, i: int, noise: Any, hand_fixed: FloatArray | None) -> Any:
    if hand_fixed is None:
        keys = [X_KEY, Y_KEY, hand_key(i)]
    else:
        keys = [X_KEY, Y_KEY]

    if st.kind == "pose":
        assert st.B_meas is not None
        Bm_inv = gtsam.Pose3(st.B_meas).inverse()
        Hf = None if hand_fixed is None else gtsam.Pose3(hand_fixed)
        setup = data.setup

        def pose_error(this: Any, values: Any, jac: Any) -> FloatArray:
            H = Hf if Hf is not None else values.atPose3(keys[2])
            out = _pose_residual_gtsam(setup, values.atPose3(X_KEY), values.atPose3(Y_KEY), H, Bm_inv, jac is not None)
            if jac is not None:
                jac[0] = out[1]
                jac[1] = out[2]
                if Hf is None:
                    jac[2] = out[3]
            return out[0]

        return gtsam.CustomFactor(noise, keys, pose_error)

    def error(this: Any, values: Any, jac: Any) -> FloatArray:
        X = values.atPose3(X_KEY).matrix()
        Y = values.atPose3(Y_KEY).matrix()
        H = hand_fixed if hand_fixed is not None else values.atPose3(hand_key(i)).matrix()
        r, jx, jy, jh = _station_eval(data, st, X, Y, H, jac is not None)
        if jac is not None:
            jac[0] = jx
            jac[1] = jy
            if hand_fixed is None:
                jac[2] = jh
        return r

    return gtsam.CustomFactor(noise, keys, error)


def _check_hand_covariances(data: HandEyeData, covs: FloatArray | None) -> FloatArray | None:
    if covs is None:
        return None
    C = np.asarray(covs, dtype=float)
    if C.shape != (data.n_stations, 6, 6) or not np.all(np.isfinite(C)):
        raise InputError(
            f"hand covariances must be finite ({data.n_stations}, 6, 6), got {C.shape}", field="hand_covariances"
        )
    for i, c in enumerate(C):
        if np.abs(c - c.T).max() > 1e-12 * max(np.abs(c).max(), 1e-300) or np.linalg.eigvalsh(c).min() <= 0:
            raise InputError(f"hand covariance {i} is not symmetric positive definite", field="hand_covariances")
    return C


def build_graph(
    data: HandEyeData,
    X0: FloatArray,
    Y0: FloatArray,
    *,
    residual: str = "pose",
    robust: str | None = None,
    robust_k: float | None = None,
    errors_in_variables: bool = True,
    hand_covariances: FloatArray | None = None,
) -> tuple[Any, Any]:
    """The factor graph and initial values: X, Y (and hand poses with priors when ``errors_in_variables``).

    ``hand_covariances`` (N, 6, 6), optional: full covariance of each hand pose error (rotation
    first, hand frame, right perturbation), e.g. joint noise through the arm's Jacobian; the
    isotropic ``data.sigmas.hand_*`` are used when None.
    """
    hand_covs = _check_hand_covariances(data, hand_covariances)
    graph = gtsam.NonlinearFactorGraph()
    initial = gtsam.Values()
    initial.insert(X_KEY, gtsam.Pose3(X0))
    initial.insert(Y_KEY, gtsam.Pose3(Y0))
    H = np.asarray(data.T_base_hand, dtype=float)
    hand_noise = gtsam.noiseModel.Diagonal.Sigmas(_hand_sigmas(data))
    for i, st in enumerate(_stations(data, residual)):
        noise = _noise(_station_sigmas(data, st), robust, robust_k)
        if errors_in_variables:
            initial.insert(hand_key(i), gtsam.Pose3(H[i]))
            hn = hand_noise if hand_covs is None else gtsam.noiseModel.Gaussian.Covariance(hand_covs[i])
            graph.add(gtsam.PriorFactorPose3(hand_key(i), gtsam.Pose3(H[i]), hn))
            graph.add(_make_factor(data, st, i, noise, None))
        else:
            graph.add(_make_factor(data, st, i, noise, H[i]))
    return graph, initial


# ---------------------------------------------------------------------------------------------
# observability
# ---------------------------------------------------------------------------------------------
_PARAM_NAMES = [
    *(f"rotation of X about {a}" for a in "xyz"),
    *(f"translation of X along {a}" for a in "xyz"),
    *(f"rotation of Y about {a}" for a in "xyz"),
    *(f"translation of Y along {a}" for a in "xyz"),
]


@dataclass
class Observability:
    """The stacked identification Jacobian's spectrum at the initial estimate (hand poses at their measurements).

    ``singular_values`` (12,) of the whitened Jacobian w.r.t. ``(xi_X, xi_Y)`` with columns
    scaled to unit norm; ``rank`` the numerical rank; ``condition_number`` = s_max / s_min;
    ``unobservable`` names the null directions (empty when full rank); ``weak`` names the axes of
    X whose 1-sigma (from ``inv(J^T J)``, hand poses fixed) exceeds ``weak_ratio`` times the median
    of the same kind (rotation or translation): observable, but poorly excited.
    """

    rank: int
    n_params: int
    singular_values: FloatArray
    condition_number: float
    unobservable: list[str] = field(default_factory=list)
    rotation_spread_deg: FloatArray | None = None
    weak: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "rank": self.rank,
            "n_params": self.n_params,
            "singular_values": self.singular_values,
            "condition_number": self.condition_number,
            "unobservable": list(self.unobservable),
            "rotation_spread_deg": self.rotation_spread_deg,
            "weak": list(self.weak),
        }


def stacked_jacobian(
    data: HandEyeData,
    X: FloatArray,
    Y: FloatArray,
    residual: str = "pose",
    *,
    with_hands: bool = False,
    hand_covariances: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Whitened stacked residual (R,) and Jacobian of all stations.

    Columns: ``(xi_X, xi_Y)`` (12), plus ``xi_H_i`` (6 each) and the hand priors' rows when
    ``with_hands`` (then the residual is evaluated with the hands at their measured values).
    This is the Fisher information's square root at ``(X, Y, H)``: ``J^T J`` is the
    information matrix of the Gaussian model.
    """
    H = np.asarray(data.T_base_hand, dtype=float)
    stations = _stations(data, residual)
    n = len(stations)
    ncol = 12 + (6 * n if with_hands else 0)
    rows_r: list[FloatArray] = []
    rows_J: list[FloatArray] = []
    hs = _hand_sigmas(data)
    for i, st in enumerate(stations):
        r, jx, jy, jh = _station_eval(data, st, X, Y, H[i])
        w = 1.0 / _station_sigmas(data, st)
        J = np.zeros((r.size, ncol))
        J[:, :6] = jx * w[:, None]
        J[:, 6:12] = jy * w[:, None]
        if with_hands:
            J[:, 12 + 6 * i : 18 + 6 * i] = jh * w[:, None]
        rows_r.append(r * w)
        rows_J.append(J)
        if with_hands:
            Jp = np.zeros((6, ncol))
            if hand_covariances is None:
                Jp[:, 12 + 6 * i : 18 + 6 * i] = np.diag(1.0 / hs)
            else:  # whitening W with W^T W = inv(cov)
                Jp[:, 12 + 6 * i : 18 + 6 * i] = np.linalg.inv(np.linalg.cholesky(hand_covariances[i]))
            rows_r.append(np.zeros(6))
            rows_J.append(Jp)
    return np.concatenate(rows_r), np.vstack(rows_J)


def check_motion_spread(data: HandEyeData, *, min_spread_deg: float = 1.0) -> FloatArray:
    """Refuse motions that cannot determine X; returns the rms relative rotation per principal axis (deg, (3,)).

    The relative hand rotations ``Log(R_Ai^T R_Aj)`` over all pairs are stacked and their
    singular values divided by sqrt(pairs) give the rms rotation about each principal axis.

    Raises
    ------
    DegenerateError
        Pure translations (largest spread below ``min_spread_deg``), or rotations all about
        one axis (second spread below it): the translation of X along that axis is then
        unobservable (Tsai & Lenz 1989, Chen 1991).
    """
    A, _ = equation_terms(data)
    R = A[:, :3, :3]
    n = R.shape[0]
    w = np.array([so3_log(R[i].T @ R[j]) for i in range(n) for j in range(i + 1, n)])
    _, s, Vt = np.linalg.svd(w, full_matrices=False)
    spread = np.degrees(s / np.sqrt(max(w.shape[0], 1)))
    spread = np.pad(spread, (0, 3 - spread.size))
    frame = "hand" if data.setup == "eye_in_hand" else "base"
    if spread[0] < min_spread_deg:
        raise DegenerateError(
            "translation of X",
            f"the hand motions are pure translations "
            f"(rms relative rotation {spread[0]:.3f} deg < {min_spread_deg} deg)",
        )
    if spread[1] < min_spread_deg:
        axis = np.round(Vt[0], 3).tolist()
        raise DegenerateError(
            f"translation of X along the rotation axis {axis} ({frame} frame)",
            f"all hand rotations are about one axis "
            f"(spread about the other axes {spread[1]:.3f} deg < {min_spread_deg} deg)",
        )
    return spread


def _describe(v: FloatArray) -> str:
    """Name a null direction of the 12 parameters by its dominant block and axis."""
    blocks = [v[0:3], v[3:6], v[6:9], v[9:12]]
    names = ["rotation of X", "translation of X", "rotation of Y", "translation of Y"]
    norms = np.array([np.linalg.norm(b) for b in blocks])
    parts = []
    for k in np.argsort(-norms):
        if norms[k] < 0.2 * norms.max():
            break
        d = blocks[k] / norms[k]
        parts.append(f"{names[k]} along {np.round(d, 3).tolist()}")
    return " coupled with ".join(parts)


def analyse_observability(
    data: HandEyeData,
    X: FloatArray,
    Y: FloatArray,
    residual: str = "pose",
    *,
    rank_tol: float = 1e-6,
    weak_ratio: float = 5.0,
    min_spread_deg: float = 1.0,
    raise_on_degenerate: bool = True,
) -> Observability:
    """Rank, singular values and condition number of the stacked identification Jacobian.

    The motion spread test (:func:`check_motion_spread`) runs first and names the classic
    degenerate motions; then the Jacobian's SVD (columns scaled to unit norm, rank tolerance
    ``rank_tol`` relative to the largest singular value) catches any other null direction,
    named by its dominant parameters. Raises :class:`DegenerateError` unless
    ``raise_on_degenerate`` is False.
    """
    spread = None
    if raise_on_degenerate:
        spread = check_motion_spread(data, min_spread_deg=min_spread_deg)
    _, J = stacked_jacobian(data, X, Y, residual)
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    _, s, Vt = np.linalg.svd(J / scale, full_matrices=False)
    tol = rank_tol * s[0]
    rank = int(np.sum(s > tol))
    cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    null = [_describe(Vt[k] / scale) for k in range(rank, 12)]
    weak: list[str] = []
    if rank == 12:
        sig = np.sqrt(np.diag(np.linalg.inv(J.T @ J)))
        for lo, kind, unit, f in (
            (0, "rotation of X about", "deg", np.degrees(1.0)),
            (3, "translation of X along", "mm", 1e3),
        ):
            block = sig[lo : lo + 3]
            med = float(np.median(block))
            for a, v in zip("xyz", block, strict=True):
                if v > weak_ratio * med:
                    weak.append(f"{kind} {a} (1-sigma {f * v:.3g} {unit}, {v / med:.1f}x the median axis)")
    obs = Observability(rank, 12, s, cond, null, spread, weak)
    if raise_on_degenerate and null:
        raise DegenerateError(null[0], f"the identification Jacobian has rank {rank} < 12 (condition {cond:.3g})")
    return obs


# ---------------------------------------------------------------------------------------------
# the estimator
# ---------------------------------------------------------------------------------------------
@dataclass
class HandEyeResult:
    """A calibration: ``X``, ``Y`` (4, 4) with 6x6 covariances (rotation first, rad and m, right
    perturbation); 1-sigma per axis; per-station residuals; solver statistics.

    ``station_residuals`` is a list of dicts per station: for the pose residual ``rot_deg`` and
    ``trans_mm`` of ``B_meas^-1 B_pred`` with the *measured* hand pose; for points ``rms_mm``, for
    pixels ``rms_px``; and ``chi2``, the station's whitened squared residual at the solution
    (station factor plus hand prior), large for outlier stations.
    """

    X: FloatArray
    Y: FloatArray
    method: str
    residual: str
    setup: str
    cov_X: FloatArray | None = None
    cov_Y: FloatArray | None = None
    iterations: int = 0
    initial_cost: float = float("nan")
    final_cost: float = float("nan")
    costs: list[float] = field(default_factory=list)
    station_residuals: list[dict[str, float]] = field(default_factory=list)
    T_base_hand: FloatArray | None = None
    X_init: FloatArray | None = None
    Y_init: FloatArray | None = None
    observability: Observability | None = None
    time_s: float = 0.0
    solve_time_s: float = 0.0

    @property
    def sigma_rot_deg(self) -> FloatArray | None:
        """1-sigma rotation of X about its own x, y, z axes, degrees (3,)."""
        return None if self.cov_X is None else np.degrees(np.sqrt(np.diag(self.cov_X)[:3]))

    @property
    def sigma_trans_m(self) -> FloatArray | None:
        """1-sigma translation of X along its own x, y, z axes, metres (3,)."""
        return None if self.cov_X is None else np.sqrt(np.diag(self.cov_X)[3:])

    @property
    def sigma_rot_deg_Y(self) -> FloatArray | None:
        return None if self.cov_Y is None else np.degrees(np.sqrt(np.diag(self.cov_Y)[:3]))

    @property
    def sigma_trans_m_Y(self) -> FloatArray | None:
        return None if self.cov_Y is None else np.sqrt(np.diag(self.cov_Y)[3:])


def station_residuals(
    data: HandEyeData, X: FloatArray, Y: FloatArray, residual: str, T_base_hand_est: FloatArray | None = None
) -> list[dict[str, float]]:
    """Per-station residual summary at ``(X, Y)`` (see :class:`HandEyeResult`)."""
    H = np.asarray(data.T_base_hand, dtype=float)
    out = []
    hs = _hand_sigmas(data)
    for i, st in enumerate(_stations(data, residual)):
        r, *_ = _station_eval(data, st, X, Y, H[i], False)
        row: dict[str, float] = {}
        if residual == "pose":
            row["rot_deg"] = float(np.degrees(np.linalg.norm(r[:3])))
            row["trans_mm"] = float(1e3 * np.linalg.norm(r[3:]))
        elif residual == "position":
            row["rms_mm"] = float(1e3 * np.sqrt(np.mean(r.reshape(-1, 3) ** 2) * 3))
        else:
            row["rms_px"] = float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2) * 2))
        Hi = H[i] if T_base_hand_est is None else T_base_hand_est[i]
        r2, *_ = _station_eval(data, st, X, Y, Hi, False)
        chi2 = float(np.sum((r2 / _station_sigmas(data, st)) ** 2))
        if T_base_hand_est is not None:
            chi2 += float(np.sum((twist_from_transform(invert_transform(H[i]) @ Hi) / hs) ** 2))
        row["chi2"] = chi2
        out.append(row)
    return out


def calibrate(
    data: HandEyeData,
    *,
    method: str = "graph",
    residual: str = "pose",
    robust: str | None = None,
    robust_k: float | None = None,
    errors_in_variables: bool = True,
    hand_covariances: FloatArray | None = None,
    init: str = "axyb",
    optimizer: str = "lm",
    max_iterations: int = 100,
    covariance: bool = True,
    check_observability: bool = True,
    on_iteration: Callable[[int, float, float], None] | None = None,
) -> HandEyeResult:
    """Calibrate X (and Y) from a session.

    Parameters
    ----------
    data
        The session (:class:`datasets.handeye_types.HandEyeData`).
    method
        ``"graph"`` (one-stage factor graph, the default) or a closed form
        (``"tsai"``, ``"park"``, ``"daniilidis"``, ``"axyb"``).
    residual
        ``"pose"``, ``"position"`` or ``"reprojection"`` (graph only; closed forms need poses,
        which are then computed per station from points or pixels).
    robust, robust_k
        Optional ``"huber"`` / ``"cauchy"`` kernel on each station's whitened residual, and its
        threshold (default 1.345 / 2.3849, in sigmas).
    errors_in_variables
        Keep each true hand pose as a variable with a prior at its measured value (maximum
        likelihood when the hand poses are noisy). False fixes the hand poses.
    hand_covariances
        Optional (N, 6, 6) covariance of each hand pose (see :func:`build_graph`).
    init
        Closed form used for the initial guess.
    covariance
        Compute the marginal covariances of X and Y (gtsam.Marginals; graph only: the closed
        forms report none).
    check_observability
        Run :func:`analyse_observability` first and refuse degenerate problems.

    Raises
    ------
    InputError, DegenerateError, SolverError
    """
    t0 = time.perf_counter()
    if residual not in RESIDUALS:
        raise InputError(f"unknown residual {residual!r}; expected one of {RESIDUALS}", field="--residual")
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; expected one of {METHODS}", field="--method")
    check_handeye_data(data, need=residual)
    X0, Y0 = initial_guess(data, residual, init if method == "graph" else method, check=False)
    obs = analyse_observability(data, X0, Y0, residual) if check_observability else None
    if method != "graph":
        # a closed form has no likelihood of its own: no covariance is claimed for it
        return HandEyeResult(
            X=X0,
            Y=Y0,
            method=method,
            residual=residual,
            setup=data.setup,
            station_residuals=station_residuals(data, X0, Y0, residual),
            X_init=X0,
            Y_init=Y0,
            observability=obs,
            time_s=time.perf_counter() - t0,
        )
    graph, initial = build_graph(
        data,
        X0,
        Y0,
        residual=residual,
        robust=robust,
        robust_k=robust_k,
        errors_in_variables=errors_in_variables,
        hand_covariances=hand_covariances,
    )
    sol = optimize(graph, initial, method=optimizer, max_iterations=max_iterations, on_iteration=on_iteration)
    v = sol.values
    X = v.atPose3(X_KEY).matrix()
    Y = v.atPose3(Y_KEY).matrix()
    Hest = None
    if errors_in_variables:
        Hest = np.stack([v.atPose3(hand_key(i)).matrix() for i in range(data.n_stations)])
    cov_X: FloatArray | None = None
    cov_Y: FloatArray | None = None
    if covariance:
        marg = gtsam.Marginals(graph, v)
        cov_X = np.asarray(marg.marginalCovariance(X_KEY))
        cov_Y = np.asarray(marg.marginalCovariance(Y_KEY))
    return HandEyeResult(
        X=X,
        Y=Y,
        method="graph",
        residual=residual,
        setup=data.setup,
        cov_X=cov_X,
        cov_Y=cov_Y,
        iterations=sol.iterations,
        initial_cost=sol.initial_error,
        final_cost=sol.final_error,
        costs=sol.costs,
        station_residuals=station_residuals(data, X, Y, residual, Hest),
        T_base_hand=Hest,
        X_init=X0,
        Y_init=Y0,
        observability=obs,
        time_s=time.perf_counter() - t0,
        solve_time_s=sol.time_s,
    )


__all__ += ["station_residuals"]


# ---------------------------------------------------------------------------------------------
# noise levels from the data (variance component estimation)
# ---------------------------------------------------------------------------------------------
@dataclass
class SigmaEstimate:
    """Estimated noise (a :class:`HandEyeSigmas`) and the per-iteration history of the variance factors."""

    sigmas: HandEyeSigmas
    history: list[dict[str, float]]
    converged: bool


def estimate_sigmas(
    data: HandEyeData,
    residual: str = "pose",
    *,
    iterations: int = 20,
    tol: float = 1e-3,
) -> SigmaEstimate:
    """Rescale the measurement sigmas to the session by variance component estimation.

    Förstner's iterative estimator (W. Förstner 1979, "Ein Verfahren zur Schätzung von Varianz-
    und Kovarianzkomponenten", AVN; K.-R. Koch, "Parameter Estimation and Hypothesis Testing in
    Linear Models", 1999, sec. 3.6). The residual rows of the errors-in-variables system form
    groups, each with an unknown variance factor: for pose measurements the rotation rows (hand
    priors and camera, together) and the translation rows (together); for points or pixels one
    group of all rows. (The split between hand and camera noise is only weakly determined by one
    session, so their ratio is kept as given.) With ``J`` the whitened Jacobian at the solution and
    ``h`` the diagonal of its hat matrix ``J (J^T J)^-1 J^T``, a group's redundancy is
    ``r_g = sum_g (1 - h_i)`` and its factor is ``(sum_g e_i^2) / r_g``; the sigmas are rescaled
    until every factor is 1 (within ``tol``).

    The rotation/translation weighting is what moves the estimate; a common factor only rescales
    the reported covariance. Use ``calibrate(replace(data, sigmas=est.sigmas))``.
    """
    from dataclasses import replace

    check_handeye_data(data, need=residual)
    sig = data.sigmas
    history: list[dict[str, float]] = []
    H_meas = np.asarray(data.T_base_hand, dtype=float)
    converged = False
    for _ in range(iterations):
        d = replace(data, sigmas=sig)
        res = calibrate(d, residual=residual, covariance=False, check_observability=False)
        assert res.T_base_hand is not None
        r, J = stacked_jacobian(replace(d, T_base_hand=res.T_base_hand), res.X, res.Y, residual, with_hands=True)
        hs = _hand_sigmas(d)
        groups: dict[str, list[int]] = {"rot": [], "trans": []} if residual == "pose" else {"all": []}
        row = 0
        for i, st in enumerate(_stations(d, residual)):
            m = _station_sigmas(d, st).size
            if residual == "pose":
                groups["rot"] += list(range(row, row + 3))
                groups["trans"] += list(range(row + 3, row + 6))
            else:
                groups["all"] += list(range(row, row + m))
            row += m
            # stacked_jacobian's prior rows carry zero residual (hands at their measurement): fill them
            r[row : row + 6] = twist_from_transform(_inv(H_meas[i]) @ res.T_base_hand[i]) / hs
            if residual == "pose":
                groups["rot"] += list(range(row, row + 3))
                groups["trans"] += list(range(row + 3, row + 6))
            else:
                groups["all"] += list(range(row, row + 6))
            row += 6
        Q, _ = np.linalg.qr(J)
        h = np.sum(Q * Q, axis=1)
        factors: dict[str, float] = {}
        for g, idx in groups.items():
            red = float(np.sum(1.0 - h[idx]))
            if red < 1.0:
                raise DegenerateError(f"noise level of the {g} measurements", f"redundancy {red:.2f} < 1")
            factors[g] = float(np.sum(r[idx] ** 2) / red)
        history.append(factors)
        fr = np.sqrt(factors.get("rot", factors.get("all", 1.0)))
        ft = np.sqrt(factors.get("trans", factors.get("all", 1.0)))
        fa = np.sqrt(factors.get("all", 1.0))
        sig = replace(
            sig,
            hand_rot_rad=sig.hand_rot_rad * fr,
            hand_trans_m=sig.hand_trans_m * ft,
            cam_rot_rad=sig.cam_rot_rad * fr,
            cam_trans_m=sig.cam_trans_m * ft,
            point_m=sig.point_m * (fa if residual == "position" else 1.0),
            pixel_px=sig.pixel_px * (fa if residual == "reprojection" else 1.0),
        )
        if max(abs(v - 1.0) for v in factors.values()) < tol:
            converged = True
            break
    return SigmaEstimate(sigmas=sig, history=history, converged=converged)


__all__ += ["SigmaEstimate", "estimate_sigmas"]
