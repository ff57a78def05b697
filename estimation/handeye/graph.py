"""The one-stage hand/eye factor graph: initial guess, graph build, solve, covariance (:func:`calibrate`).

The model, the three residuals and their identification Jacobians are in
:mod:`calgraph.estimation.handeye.residuals`; unknowns are ``X``, ``Y`` and, with errors in variables
(the default), every true hand pose, each tied to its measured value by a prior.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import distortion5, invert_transform, twist_from_transform
from calgraph.estimation.geometry.lie import invert_transform_batch, se3_log_batch
from calgraph.estimation.handeye.closed_form import check_handeye_data, solve_linear
from calgraph.estimation.handeye.data import HandEyeData, HandEyeSigmas
from calgraph.estimation.handeye.intrinsics import check_sigmas, intrinsics_from_vector, intrinsics_vector
from calgraph.estimation.handeye.observability import Observability, analyse_observability
from calgraph.estimation.handeye.options import METHODS, ROBUST_KERNELS, SOLVERS
from calgraph.estimation.handeye.outliers import OutlierStation, find_outlier_stations, station_dofs
from calgraph.estimation.handeye.pose_lm import solve_pose_graph
from calgraph.estimation.handeye.residuals import (
    RESIDUALS,
    _hand_sigmas,
    _inv,
    _pose_residual_gtsam,
    _Station,
    _station_eval,
    _station_sigmas,
    _stations,
    reprojection_residual_intrinsics,
)
from calgraph.estimation.robust import check_kernel, robust_noise
from calgraph.estimation.solve import optimize

if TYPE_CHECKING:
    from calgraph.estimation.handeye.sigmas import SigmaEstimate

__all__ = [
    "ROBUST_KERNELS",
    "SOLVERS",
    "METHODS",
    "HandEyeResult",
    "camera_poses_from_points",
    "initial_guess",
    "build_graph",
    "calibrate",
    "station_residuals",
    "X_KEY",
    "Y_KEY",
    "K_KEY",
    "hand_key",
    "corner_residuals",
]

FloatArray = NDArray[np.float64]


X_KEY = gtsam.symbol("x", 0)
Y_KEY = gtsam.symbol("y", 0)
K_KEY = gtsam.symbol("k", 0)  # the intrinsics (fx, fy, cx, cy, k1, k2, p1, p2, k3) with refine_intrinsics


def hand_key(i: int) -> int:
    """gtsam key of the true hand pose of station ``i``."""
    return int(gtsam.symbol("h", i))


# ---------------------------------------------------------------------------------------------
# initial guess
# ---------------------------------------------------------------------------------------------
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
            from calgraph.perception.chessboard import solve_pnp

            assert data.K is not None
            T = solve_pnp(
                st.q.astype(np.float64),
                st.obs.astype(np.float64),
                np.asarray(data.K, dtype=float),
                distortion5(data.dist),
            )
            if T is None:
                raise DegenerateError("camera pose", "OpenCV solvePnP failed on a station")
            out.append(T)
    return np.stack(out)


def initial_guess(
    data: HandEyeData, residual: str = "pose", method: str = "axyb", *, check: bool = True
) -> tuple[FloatArray, FloatArray]:
    """Closed-form ``(X, Y)`` to start the graph from (camera poses from points/pixels first if needed).

    ``check=False`` skips re-validating data that :func:`calibrate` has already checked.
    """
    if residual != "pose":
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
        hk = keys[-1]

        def pose_error(this: Any, values: Any, jac: Any) -> FloatArray:
            H = Hf if Hf is not None else values.atPose3(hk)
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


def _make_intrinsics_factor(data: HandEyeData, st: _Station, i: int, noise: Any, hand_fixed: FloatArray | None) -> Any:
    """The reprojection factor of station ``i`` with the intrinsics a variable (key :data:`K_KEY`)."""
    keys = [X_KEY, Y_KEY] + ([hand_key(i)] if hand_fixed is None else []) + [K_KEY]
    assert st.q is not None and st.obs is not None and data.K is not None
    K_like, dist_like, setup, q, u = data.K, data.dist, data.setup, st.q, st.obs

    def error(this: Any, values: Any, jac: Any) -> FloatArray:
        X = values.atPose3(X_KEY).matrix()
        Y = values.atPose3(Y_KEY).matrix()
        H = hand_fixed if hand_fixed is not None else values.atPose3(hand_key(i)).matrix()
        K, dist = intrinsics_from_vector(values.atVector(K_KEY), K_like, dist_like)
        r, jx, jy, jh, jk = reprojection_residual_intrinsics(setup, X, Y, H, q, u, K, dist)
        if jac is not None:
            jac[0] = jx
            jac[1] = jy
            if hand_fixed is None:
                jac[2] = jh
            jac[len(keys) - 1] = jk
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
    refine_intrinsics: bool = False,
    intrinsics_sigmas: FloatArray | None = None,
) -> tuple[Any, Any]:
    """The factor graph and initial values: X, Y (and hand poses with priors when ``errors_in_variables``).

    ``refine_intrinsics`` (reprojection residual only): the camera intrinsics are a variable
    (:data:`K_KEY`) with a prior at ``data.K`` / ``data.dist`` of 1-sigma ``intrinsics_sigmas``
    (9,) (:mod:`calgraph.estimation.handeye.intrinsics`; default there).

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
    pose_noise = _noise(_station_sigmas(data, _Station("pose")), robust, robust_k) if residual == "pose" else None
    make = _make_factor
    if refine_intrinsics:
        if residual != "reprojection" or data.K is None:
            raise InputError(
                "refining the intrinsics needs the reprojection residual and a camera", field="--refine-intrinsics"
            )
        k0 = intrinsics_vector(data.K, data.dist)
        initial.insert(K_KEY, k0)
        sig = check_sigmas(intrinsics_sigmas, data)
        graph.add(gtsam.PriorFactorVector(K_KEY, k0, gtsam.noiseModel.Diagonal.Sigmas(sig)))
        make = _make_intrinsics_factor
    for i, st in enumerate(_stations(data, residual)):
        noise = pose_noise if pose_noise is not None else _noise(_station_sigmas(data, st), robust, robust_k)
        if errors_in_variables:
            Hi = gtsam.Pose3(H[i])
            initial.insert(hand_key(i), Hi)
            hn = hand_noise if hand_covs is None else gtsam.noiseModel.Gaussian.Covariance(hand_covs[i])
            graph.add(gtsam.PriorFactorPose3(hand_key(i), Hi, hn))
            graph.add(make(data, st, i, noise, None))
        else:
            graph.add(make(data, st, i, noise, H[i]))
    return graph, initial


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

    With ``refine_intrinsics``: ``K`` (3, 3) and ``dist`` (5+,) at the solution and
    ``cov_intrinsics`` (9, 9) in the order of :data:`calgraph.estimation.geometry.camera.INTRINSICS`
    (None otherwise). ``corner_residuals`` (N, M, 2) px (reprojection) or (N, M, 3) m (position):
    predicted minus measured per target point at the solution (estimated hand poses and
    intrinsics), NaN where unseen. ``outliers``: the stations flagged by
    :func:`calgraph.estimation.handeye.outliers.find_outlier_stations` (kept in the solve).
    ``sigmas``: the measurement noise the solve weighted with (``data.sigmas``, or the estimated
    ones with ``estimate_noise``, whose iteration is in ``noise_estimate``).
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
    K: FloatArray | None = None
    dist: FloatArray | None = None
    cov_intrinsics: FloatArray | None = None
    corner_residuals: FloatArray | None = None
    outliers: list[OutlierStation] = field(default_factory=list)
    sigmas: HandEyeSigmas | None = None
    noise_estimate: SigmaEstimate | None = None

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
    stations = _stations(data, residual)
    if residual == "pose":
        return _pose_station_residuals(data, stations, X, Y, H, T_base_hand_est)
    out = []
    hs = _hand_sigmas(data)
    for i, st in enumerate(stations):
        r, *_ = _station_eval(data, st, X, Y, H[i], False)
        row: dict[str, float] = {}
        if residual == "position":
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


def corner_residuals(
    data: HandEyeData, X: FloatArray, Y: FloatArray, residual: str, T_base_hand_est: FloatArray | None = None
) -> FloatArray | None:
    """Predicted minus measured per target point (N, M, 2) px or (N, M, 3) m, NaN where unseen; None for poses.

    At ``(X, Y)`` with the estimated hand poses when given (else the measured ones), with
    ``data.K`` / ``data.dist`` (pass the refined ones in ``data`` to see the refined model).
    """
    if residual == "pose":
        return None
    H = np.asarray(data.T_base_hand if T_base_hand_est is None else T_base_hand_est, dtype=float)
    obs_all = np.asarray(data.observed_points if residual == "position" else data.pixels, dtype=float)
    out = np.full(obs_all.shape, np.nan)
    for i, st in enumerate(_stations(data, residual)):
        r, *_ = _station_eval(data, st, X, Y, H[i], False)
        seen = np.all(np.isfinite(obs_all[i]), axis=1)
        out[i][seen] = r.reshape(-1, obs_all.shape[2])
    return out


def _pose_station_residuals(
    data: HandEyeData,
    stations: list[_Station],
    X: FloatArray,
    Y: FloatArray,
    H: FloatArray,
    T_base_hand_est: FloatArray | None,
) -> list[dict[str, float]]:
    """:func:`station_residuals` for the pose residual, every station in one vectorised pass."""
    in_hand = data.setup == "eye_in_hand"
    front = invert_transform_batch(np.asarray(data.T_cam_target, dtype=float)) @ _inv(X)
    sig = _station_sigmas(data, stations[0])

    def resid(hands: FloatArray) -> FloatArray:
        return se3_log_batch(front @ (invert_transform_batch(hands) if in_hand else hands) @ Y)

    r = resid(H)
    rot = np.degrees(np.linalg.norm(r[:, :3], axis=1))
    trans = 1e3 * np.linalg.norm(r[:, 3:], axis=1)
    if T_base_hand_est is None:
        chi2 = np.sum((r / sig) ** 2, axis=1)
    else:
        Hest = np.asarray(T_base_hand_est, dtype=float)
        prior = se3_log_batch(invert_transform_batch(H) @ Hest) / _hand_sigmas(data)
        chi2 = np.sum((resid(Hest) / sig) ** 2, axis=1) + np.sum(prior**2, axis=1)
    return [
        {"rot_deg": float(a), "trans_mm": float(b), "chi2": float(c)}
        for a, b, c in zip(rot.tolist(), trans.tolist(), chi2.tolist(), strict=True)
    ]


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
    solver: str = "auto",
    refine_intrinsics: bool = False,
    intrinsics_sigmas: FloatArray | None = None,
    station_names: list[str] | None = None,
    estimate_noise: str | None = None,
) -> HandEyeResult:
    """Calibrate X (and Y) from a session.

    Parameters
    ----------
    data
        The session (:class:`calgraph.estimation.handeye.data.HandEyeData`).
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
    solver
        ``"gtsam"``: the factor graph of :func:`build_graph` through gtsam's optimiser;
        ``"schur"``: the same graph and the same Levenberg-Marquardt iteration in numpy, all
        stations linearised at once and the hand poses eliminated per station
        (:func:`calgraph.estimation.handeye.pose_lm.solve_pose_graph`; pose residual, no robust
        kernel, ``optimizer="lm"`` only); ``"auto"`` (default): ``"schur"`` where it applies.
    refine_intrinsics, intrinsics_sigmas
        Reprojection residual: make the camera intrinsics and distortion a variable with a prior at
        ``data.K`` / ``data.dist`` (1-sigma ``intrinsics_sigmas`` (9,), default
        :func:`calgraph.estimation.handeye.intrinsics.default_intrinsics_sigmas`); the result has
        the refined ``K``, ``dist`` and ``cov_intrinsics``.
    station_names
        Names for the outlier report (e.g. image names), in data order.
    estimate_noise
        None (default): weight with ``data.sigmas``. ``"auto"``, ``"rot_trans"`` or ``"sources"``
        (:data:`calgraph.estimation.handeye.sigmas.SIGMA_GROUPS`): first estimate the noise levels
        from the session by variance component estimation
        (:func:`calgraph.estimation.handeye.sigmas.estimate_sigmas`, on the errors-in-variables
        model with the given intrinsics and no kernel), then solve with the estimated sigmas and
        the options given here; the result's ``sigmas`` and ``noise_estimate`` hold them
        (``"hand_axes"``: per-axis hand sigmas, used as diagonal ``hand_covariances``, so not
        together with them). Graph only (a closed form does not weight its measurements).

    Raises
    ------
    InputError, DegenerateError, SolverError
    """
    t0 = time.perf_counter()
    if residual not in RESIDUALS:
        raise InputError(f"unknown residual {residual!r}; expected one of {RESIDUALS}", field="--residual")
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; expected one of {METHODS}", field="--method")
    if solver not in SOLVERS:
        raise InputError(f"unknown solver {solver!r}; expected one of {SOLVERS}", field="solver")
    if refine_intrinsics and (residual != "reprojection" or method != "graph"):
        raise InputError(
            "--refine-intrinsics needs the graph with the reprojection residual (--residual reprojection)",
            field="--refine-intrinsics",
        )
    schur_ok = residual == "pose" and robust is None and optimizer == "lm"
    if solver == "schur" and not schur_ok:
        raise InputError(
            "solver 'schur' solves the pose residual without a robust kernel by Levenberg-Marquardt only",
            field="solver",
        )
    noise_estimate = None
    if estimate_noise is not None:
        from calgraph.estimation.handeye.sigmas import SIGMA_GROUPS, estimate_sigmas

        if estimate_noise not in SIGMA_GROUPS:
            raise InputError(
                f"unknown sigma groups {estimate_noise!r}; expected one of {SIGMA_GROUPS}", field="--sigma-groups"
            )
        if method != "graph":
            raise InputError(
                "estimating the noise weights the graph's factors; a closed form uses no weights",
                field="--estimate-sigmas",
            )
        if hand_covariances is not None:
            raise InputError(
                "estimating the noise replaces the given hand covariances; pass one of them", field="hand_covariances"
            )
        noise_estimate = estimate_sigmas(data, residual, groups=estimate_noise)
        data = replace(data, sigmas=noise_estimate.sigmas)
        hand_covariances = noise_estimate.hand_covariances(data.n_stations)
    check_handeye_data(data, need=residual)
    X0, Y0 = initial_guess(data, residual, init if method == "graph" else method, check=False)
    obs = analyse_observability(data, X0, Y0, residual) if check_observability else None
    if method != "graph":
        # a closed form has no likelihood of its own: no covariance is claimed for it
        solved = _Solved(X=X0, Y=Y0)
    elif schur_ok and solver != "gtsam":
        solved = _solve_schur(
            data, X0, Y0, errors_in_variables, hand_covariances, max_iterations, covariance, on_iteration
        )
    else:
        solved = _solve_gtsam(
            data,
            X0,
            Y0,
            residual=residual,
            robust=robust,
            robust_k=robust_k,
            errors_in_variables=errors_in_variables,
            hand_covariances=hand_covariances,
            refine_intrinsics=refine_intrinsics,
            intrinsics_sigmas=intrinsics_sigmas,
            optimizer=optimizer,
            max_iterations=max_iterations,
            covariance=covariance,
            on_iteration=on_iteration,
        )
    # residuals with the solution's own intrinsics (the refined ones with refine_intrinsics)
    model = data if solved.K is None else replace(data, K=solved.K, dist=solved.dist)
    rows = station_residuals(model, solved.X, solved.Y, residual, solved.hands)
    return HandEyeResult(
        X=solved.X,
        Y=solved.Y,
        method=method,
        residual=residual,
        setup=data.setup,
        cov_X=solved.cov_X,
        cov_Y=solved.cov_Y,
        iterations=solved.iterations,
        initial_cost=solved.initial_cost,
        final_cost=solved.final_cost,
        costs=solved.costs,
        station_residuals=rows,
        T_base_hand=solved.hands,
        X_init=X0,
        Y_init=Y0,
        observability=obs,
        time_s=time.perf_counter() - t0,
        solve_time_s=solved.solve_time_s,
        K=solved.K,
        dist=solved.dist,
        cov_intrinsics=solved.cov_K,
        corner_residuals=corner_residuals(model, solved.X, solved.Y, residual, solved.hands),
        outliers=find_outlier_stations(
            rows,
            station_dofs(data, residual),
            names=station_names,
            robust=robust if method == "graph" else None,  # a closed form applies no kernel
            robust_k=robust_k,
        ),
        sigmas=data.sigmas,
        noise_estimate=noise_estimate,
    )


@dataclass
class _Solved:
    """What a solve found, before the residual summaries: the fields :func:`calibrate` fills in
    :class:`HandEyeResult` (a closed form sets only ``X`` and ``Y``)."""

    X: FloatArray
    Y: FloatArray
    cov_X: FloatArray | None = None
    cov_Y: FloatArray | None = None
    iterations: int = 0
    initial_cost: float = float("nan")
    final_cost: float = float("nan")
    costs: list[float] = field(default_factory=list)
    hands: FloatArray | None = None
    solve_time_s: float = 0.0
    K: FloatArray | None = None
    dist: FloatArray | None = None
    cov_K: FloatArray | None = None


def _solve_gtsam(
    data: HandEyeData,
    X0: FloatArray,
    Y0: FloatArray,
    *,
    residual: str,
    robust: str | None,
    robust_k: float | None,
    errors_in_variables: bool,
    hand_covariances: FloatArray | None,
    refine_intrinsics: bool,
    intrinsics_sigmas: FloatArray | None,
    optimizer: str,
    max_iterations: int,
    covariance: bool,
    on_iteration: Callable[[int, float, float], None] | None,
) -> _Solved:
    """:func:`calibrate`'s graph path through :func:`build_graph` and gtsam's optimiser."""
    graph, initial = build_graph(
        data,
        X0,
        Y0,
        residual=residual,
        robust=robust,
        robust_k=robust_k,
        errors_in_variables=errors_in_variables,
        hand_covariances=hand_covariances,
        refine_intrinsics=refine_intrinsics,
        intrinsics_sigmas=intrinsics_sigmas,
    )
    sol = optimize(graph, initial, method=optimizer, max_iterations=max_iterations, on_iteration=on_iteration)
    v = sol.values
    out = _Solved(
        X=v.atPose3(X_KEY).matrix(),
        Y=v.atPose3(Y_KEY).matrix(),
        iterations=sol.iterations,
        initial_cost=sol.initial_error,
        final_cost=sol.final_error,
        costs=sol.costs,
        solve_time_s=sol.time_s,
    )
    if errors_in_variables:
        out.hands = np.stack([v.atPose3(hand_key(i)).matrix() for i in range(data.n_stations)])
    if covariance:
        marg = gtsam.Marginals(graph, v)
        out.cov_X = np.asarray(marg.marginalCovariance(X_KEY))
        out.cov_Y = np.asarray(marg.marginalCovariance(Y_KEY))
        if refine_intrinsics:
            out.cov_K = np.asarray(marg.marginalCovariance(K_KEY))
    if refine_intrinsics:
        assert data.K is not None
        out.K, out.dist = intrinsics_from_vector(v.atVector(K_KEY), data.K, data.dist)
    return out


def _solve_schur(
    data: HandEyeData,
    X0: FloatArray,
    Y0: FloatArray,
    errors_in_variables: bool,
    hand_covariances: FloatArray | None,
    max_iterations: int,
    covariance: bool,
    on_iteration: Callable[[int, float, float], None] | None,
) -> _Solved:
    """:func:`calibrate`'s graph path for the pose residual, solved by :func:`solve_pose_graph`."""
    t1 = time.perf_counter()
    hand_covs = _check_hand_covariances(data, hand_covariances)
    sqrt_info: FloatArray | None = None
    if errors_in_variables:
        if hand_covs is None:
            sqrt_info = 1.0 / _hand_sigmas(data)
        else:  # R with R^T R = inv(cov), as gtsam.noiseModel.Gaussian.Covariance whitens
            sqrt_info = np.swapaxes(np.linalg.cholesky(np.linalg.inv(hand_covs)), 1, 2)
    assert data.T_cam_target is not None
    sol = solve_pose_graph(
        data.setup,
        X0,
        Y0,
        np.asarray(data.T_base_hand, dtype=float),
        np.asarray(data.T_cam_target, dtype=float),
        _station_sigmas(data, _Station("pose")),
        sqrt_info,
        max_iterations=max_iterations,
        on_iteration=on_iteration,
        covariance=covariance,
    )
    out = _Solved(
        X=sol.X,
        Y=sol.Y,
        iterations=sol.iterations,
        initial_cost=sol.initial_error,
        final_cost=sol.final_error,
        costs=sol.costs,
        hands=sol.H,
        solve_time_s=time.perf_counter() - t1,
    )
    if sol.cov_XY is not None:
        out.cov_X, out.cov_Y = sol.cov_XY[:6, :6].copy(), sol.cov_XY[6:, 6:].copy()
    return out
