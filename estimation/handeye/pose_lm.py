"""The one-stage pose-residual graph solved in numpy: every station linearised in one vectorised pass.

The factor graph of :func:`calgraph.estimation.handeye.graph.build_graph` for the pose residual
(``r_i = Log(B_meas_i^-1 X^-1 A_i^-1 Y)`` per station and, with errors in variables, a prior
``Log(H_meas_i^-1 H_i)`` on every hand pose) has one shape: X and Y are shared, every hand pose
touches only its own station. Its normal equations are an arrow: 6x6 hand blocks on the
diagonal, coupled only to the 12 unknowns of (X, Y). :func:`solve_pose_graph` linearises all
stations at once (stacked Jacobians; station residuals and hand priors through one Logmap of a
(2N, 4, 4) stack, :mod:`calgraph.estimation.geometry.lie`), eliminates the hand poses by the Schur
complement (batched 6x6 inverses) and solves the 12x12 reduced system: a fixed number of numpy
calls per linearisation instead of one Python call into a gtsam ``CustomFactor`` per station.

The iteration is gtsam's Levenberg-Marquardt step by step (``LevenbergMarquardtOptimizer`` with
its default parameters: lambda from 1e-5, fixed factor 10, upper bound 1e5, model fidelity
threshold 1e-3, damping ``lambda * I``; ``tryLambda``'s stop on a small cost change and
``checkConvergence`` on the relative and absolute decrease), on the same residuals, the same
Jacobians (``Pose3.LogmapDerivative`` and the adjoints of
:mod:`calgraph.estimation.handeye.residuals`), the same noise models and the same retraction
(``Pose3.retract``: right multiplication by ``Exp``). Only the linear algebra differs (Schur
complement here, multifrontal Cholesky there), so the iterates agree to rounding;
``tests/estimation/handeye/test_handeye_pose_lm.py`` compares the two.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import SolverError
from calgraph.estimation.geometry.lie import (
    adjoint_batch,
    invert_transform_batch,
    se3_exp_batch,
    se3_log_batch,
    se3_log_derivative_batch,
)

__all__ = ["PoseGraphSolution", "solve_pose_graph"]

FloatArray = NDArray[np.float64]

#: gtsam.LevenbergMarquardtParams defaults
LAMBDA_INITIAL = 1e-5
LAMBDA_FACTOR = 10.0
LAMBDA_UPPER = 1e5
MIN_MODEL_FIDELITY = 1e-3
_EPS = float(np.finfo(float).eps)


@dataclass
class PoseGraphSolution:
    """What :func:`solve_pose_graph` found: ``X``, ``Y`` (4, 4), the hand poses (N, 4, 4) or None
    (fixed hands), gtsam-convention costs (0.5 * sum of squared whitened residuals) and, when asked,
    the 12x12 covariance of (X, Y) (rotation first, right perturbation; X block first)."""

    X: FloatArray
    Y: FloatArray
    H: FloatArray | None
    iterations: int
    initial_error: float
    final_error: float
    costs: list[float] = field(default_factory=list)
    cov_XY: FloatArray | None = None


class _Problem:
    """The graph's constants and its vectorised evaluation and linearisation.

    Station residuals and hand priors go through one Logmap of a (2N, 4, 4) stack (and one
    Logmap derivative): numpy's cost here is per call, not per element.
    """

    def __init__(
        self, setup: str, H_meas: FloatArray, B_meas: FloatArray, cam_sigmas: FloatArray, W_hand: FloatArray | None
    ) -> None:
        self.in_hand = setup == "eye_in_hand"
        self.n = len(H_meas)
        self.Hm_inv = invert_transform_batch(H_meas)
        self.Bm_inv = invert_transform_batch(B_meas)
        self.w_cam = 1.0 / np.asarray(cam_sigmas, dtype=float)  # (6,)
        self.eiv = W_hand is not None
        self.W_hand = W_hand  # (6,) diagonal or (N, 6, 6) square-root information, None: fixed hands
        self.full = W_hand is not None and W_hand.ndim == 3
        if W_hand is not None and not self.full:
            self.w_all = np.concatenate(
                [np.broadcast_to(self.w_cam, (self.n, 6)), np.broadcast_to(W_hand, (self.n, 6))]
            )

    def terms(self, X: FloatArray, Y: FloatArray, H: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``B_pred`` (N, 4, 4) and the stack whose Logmaps are the residuals ((2N or N, 4, 4))."""
        Ainv = invert_transform_batch(H) if self.in_hand else H
        B = invert_transform_batch(X) @ Ainv @ Y
        E = self.Bm_inv @ B
        return B, (np.concatenate([E, self.Hm_inv @ H]) if self.eiv else E)

    def whiten(self, r: FloatArray) -> FloatArray:
        if not self.eiv:
            return r * self.w_cam
        if not self.full:
            return r * self.w_all
        assert self.W_hand is not None
        return np.concatenate([r[: self.n] * self.w_cam, np.einsum("kij,kj->ki", self.W_hand, r[self.n :])])

    def error(self, X: FloatArray, Y: FloatArray, H: FloatArray) -> float:
        r = self.whiten(se3_log_batch(self.terms(X, Y, H)[1]))
        return 0.5 * float(np.vdot(r, r))

    def linearise(self, X: FloatArray, Y: FloatArray, H: FloatArray) -> tuple[FloatArray, ...]:
        """Whitened station residuals (N, 6), Jacobians w.r.t. (X, Y) (N, 6, 12) and the hand pose
        (N, 6, 6), the whitened hand priors (N, 6) and their Jacobians (N, 6, 6) (the last three
        empty for fixed hands)."""
        n = self.n
        B, E = self.terms(X, Y, H)
        r = se3_log_batch(E)
        D = se3_log_derivative_batch(r)
        Jl = D[:n] * self.w_cam[:, None]
        Jp = np.empty((n, 6, 12))
        Jp[:, :, :6] = -Jl @ adjoint_batch(invert_transform_batch(B))
        Jp[:, :, 6:] = Jl
        rw = self.whiten(r)
        if not self.eiv:
            return rw, Jp, _NONE, _NONE, _NONE
        Yinv = invert_transform_batch(Y)
        Jh = Jl @ (-adjoint_batch(Yinv @ H) if self.in_hand else adjoint_batch(Yinv))
        if self.full:
            assert self.W_hand is not None
            Dp = self.W_hand @ D[n:]
        else:
            Dp = D[n:] * self.w_all[n:, :, None]
        return rw[:n], Jp, Jh, rw[n:], Dp


_NONE = np.zeros(0)


def _mv(M: NDArray[np.floating[Any]], v: NDArray[np.floating[Any]]) -> FloatArray:
    return (M @ v[..., None])[..., 0]


def solve_pose_graph(
    setup: str,
    X0: FloatArray,
    Y0: FloatArray,
    H_meas: FloatArray,
    B_meas: FloatArray,
    cam_sigmas: FloatArray,
    hand_whiten: FloatArray | None,
    *,
    max_iterations: int = 100,
    relative_tolerance: float = 1e-10,
    absolute_tolerance: float = 1e-12,
    on_iteration: Callable[[int, float, float], None] | None = None,
    covariance: bool = False,
) -> PoseGraphSolution:
    """Levenberg-Marquardt on the pose-residual hand/eye graph, hand poses eliminated per station.

    Parameters
    ----------
    setup
        "eye_in_hand" or "eye_to_hand".
    X0, Y0
        Initial (4, 4) X and Y; the hand poses start at their measurements.
    H_meas, B_meas
        (N, 4, 4) measured ``T_base_hand`` and ``T_cam_target``.
    cam_sigmas
        (6,) 1-sigma of the station residual (rotation rad x3, translation m x3).
    hand_whiten
        Whitening of the hand priors: (6,) inverse 1-sigmas (diagonal noise, the same for every
        station) or (N, 6, 6) square-root information ``R`` (``R^T R = inv(cov)``) per station; None
        keeps the hand poses fixed at their measurements.
    max_iterations, relative_tolerance, absolute_tolerance
        gtsam's stopping rules (as :func:`calgraph.estimation.solve.optimize`).
    on_iteration
        Called with ``(iteration, error_before, error_after)`` after every iteration, as gtsam's
        iteration hook.
    covariance
        Also return the marginal covariance of (X, Y) at the solution: the inverse of the
        hand-eliminated information matrix (what ``gtsam.Marginals`` computes on the graph).

    Raises
    ------
    SolverError
        A non-finite cost or a singular information matrix.
    """
    W = None if hand_whiten is None else np.asarray(hand_whiten, dtype=float)
    prob = _Problem(setup, np.asarray(H_meas, dtype=float), np.asarray(B_meas, dtype=float), cam_sigmas, W)
    eiv = prob.eiv
    X, Y, H = np.array(X0, dtype=float), np.array(Y0, dtype=float), np.array(H_meas, dtype=float)
    err = prob.error(X, Y, H)
    initial_error = err
    lam, iterations = LAMBDA_INITIAL, 0
    costs: list[float] = []
    eye12, eye6 = np.eye(12), np.eye(6)
    new_err = err
    running = err > 0.0 and max_iterations > 0 and np.isfinite(err)
    while running:
        current = new_err
        e, Jp, Jh, p, Dp = prob.linearise(X, Y, H)
        JpT = np.swapaxes(Jp, 1, 2)
        Jflat = Jp.reshape(-1, 12)
        A = Jflat.T @ Jflat  # (12, 12) block of (X, Y)
        gp = Jflat.T @ e.reshape(-1)
        old_lin = 0.5 * float(np.vdot(e, e) + (np.vdot(p, p) if eiv else 0.0))
        if eiv:
            JhT, DpT = np.swapaxes(Jh, 1, 2), np.swapaxes(Dp, 1, 2)
            Hhh = JhT @ Jh + DpT @ Dp  # (N, 6, 6) hand blocks
            Hph = JpT @ Jh  # (N, 12, 6) couplings
            gh = _mv(JhT, e) + _mv(DpT, p)
        while True:  # gtsam's tryLambda until a step is taken or the search stops
            try:
                if eiv:
                    Hinv = np.linalg.inv(Hhh + lam * eye6)
                    K = Hph @ Hinv  # (N, 12, 6)
                    Kf = K.transpose(1, 0, 2).reshape(12, -1)
                    S = A + lam * eye12 - Kf @ Hph.transpose(1, 0, 2).reshape(12, -1).T
                    dp = np.linalg.solve(S, Kf @ gh.reshape(-1) - gp)
                    dh = _mv(Hinv, -gh - dp @ Hph)
                else:
                    dp = np.linalg.solve(A + lam * eye12, -gp)
                solved = bool(np.all(np.isfinite(dp)))
            except np.linalg.LinAlgError:
                solved = False
            step_ok = stop = False
            if solved:
                le = e + Jp @ dp
                if eiv:
                    le += _mv(Jh, dh)
                    lp = p + _mv(Dp, dh)
                    new_lin = 0.5 * float(np.vdot(le, le) + np.vdot(lp, lp))
                else:
                    new_lin = 0.5 * float(np.vdot(le, le))
                lin_change = old_lin - new_lin
                if lin_change >= 0:
                    ex = se3_exp_batch(np.concatenate([dp.reshape(2, 6), dh]) if eiv else dp.reshape(2, 6))
                    Xn, Yn = X @ ex[0], Y @ ex[1]
                    Hn = H @ ex[2:] if eiv else H
                    trial = prob.error(Xn, Yn, Hn)
                    change = err - trial
                    if lin_change > _EPS * old_lin:
                        step_ok = change / lin_change > MIN_MODEL_FIDELITY
                    stop = abs(change) < relative_tolerance * err
            if step_ok:
                X, Y, H, err = Xn, Yn, Hn, trial
                lam /= LAMBDA_FACTOR
                iterations += 1
                break
            if stop:
                break
            lam *= LAMBDA_FACTOR
            if lam >= LAMBDA_UPPER:
                break
        new_err = err
        costs.append(new_err)
        if on_iteration is not None:
            on_iteration(iterations, current, new_err)
        decrease = current - new_err
        converged = new_err <= 0.0 or decrease <= absolute_tolerance or decrease / current <= relative_tolerance
        running = iterations < max_iterations and not converged and bool(np.isfinite(current))
    if not np.isfinite(err):
        raise SolverError("the hand/eye pose graph produced a non-finite cost")
    cov = None
    if covariance:  # inverse of the hand-eliminated information matrix at the solution
        e, Jp, Jh, p, Dp = prob.linearise(X, Y, H)
        JpT = np.swapaxes(Jp, 1, 2)
        info = np.einsum("kij,kjl->il", JpT, Jp)
        try:
            if eiv:
                Hph = JpT @ Jh
                Hhh = np.swapaxes(Jh, 1, 2) @ Jh + np.swapaxes(Dp, 1, 2) @ Dp
                info = info - np.einsum("kij,klj->il", Hph @ np.linalg.inv(Hhh), Hph)
            cov = np.linalg.inv(0.5 * (info + info.T))
        except np.linalg.LinAlgError:
            raise SolverError("the hand/eye information matrix is singular at the solution: no covariance") from None
    return PoseGraphSolution(
        X=X,
        Y=Y,
        H=H if eiv else None,
        iterations=iterations,
        initial_error=initial_error,
        final_error=err,
        costs=costs,
        cov_XY=cov,
    )
