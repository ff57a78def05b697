"""Lie-group building blocks in CasADi, for re-solving factor graphs outside gtsam.

Every factor-graph problem in calgraph can be re-solved here from the same
start so that two independent solvers can be compared. Poses are
parameterised as gtsam does: ``R = R0 @ Exp(dw)``, ``t = t0 + R0 @ dt``
(a right perturbation of ``T0``), so that the CasADi variables are the same
tangent-space coordinates gtsam optimises over.

The residual functions match gtsam's: ``Rot3.Logmap`` for rotations and
``Pose3.localCoordinates`` (= ``Logmap`` of the relative pose) where gtsam
uses it, with the same whitening.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import SolverError

__all__ = [
    "skew",
    "so3_exp",
    "so3_log",
    "so3_left_jacobian_inverse",
    "pose3_log",
    "perturbed_pose",
    "LeastSquaresResult",
    "solve_least_squares",
    "minimize",
]

_SMALL = 1e-8


def skew(w: Any) -> Any:
    """3x3 skew-symmetric matrix of a 3-vector (CasADi or numpy)."""
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def so3_exp(w: Any) -> Any:
    """Rotation matrix ``Exp(w)`` (Rodrigues), smooth through ``w = 0``."""
    th2 = ca.dot(w, w)
    th = ca.sqrt(th2 + 1e-300)
    a = ca.if_else(th2 < _SMALL, 1 - th2 / 6 + th2 * th2 / 120, ca.sin(th) / th, True)
    b = ca.if_else(th2 < _SMALL, 0.5 - th2 / 24 + th2 * th2 / 720, (1 - ca.cos(th)) / th2, True)
    W = skew(w)
    return ca.DM.eye(3) + a * W + b * (W @ W)


def so3_log(R: Any) -> Any:
    """Rotation vector ``Log(R)`` of a 3x3 rotation, via the quaternion (smooth near identity).

    Valid for rotation angles below pi (the quaternion's scalar part stays
    positive), which holds for residuals near an optimum.
    """
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    w = 0.5 * ca.sqrt(ca.fmax(1 + tr, 1e-300))
    v = ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]) / (4 * w)
    s2 = ca.dot(v, v)
    s = ca.sqrt(s2 + 1e-300)
    f = ca.if_else(s2 < _SMALL, (1 - s2 / (3 * w * w)) / w, ca.atan2(s, w) / s, True)
    return 2 * f * v


def so3_left_jacobian_inverse(w: Any) -> Any:
    """Inverse of the SO(3) left Jacobian at ``w``: maps ``t`` to the translation part of ``Pose3.Logmap``."""
    th2 = ca.dot(w, w)
    th = ca.sqrt(th2 + 1e-300)
    c = ca.if_else(
        th2 < _SMALL,
        1.0 / 12 + th2 / 720,
        (1 / th2) - (1 + ca.cos(th)) / (2 * th * ca.sin(th)),
        True,
    )
    W = skew(w)
    return ca.DM.eye(3) - 0.5 * W + c * (W @ W)


def pose3_log(R: Any, t: Any) -> Any:
    """gtsam's ``Pose3.Logmap`` of ``(R, t)``: a 6-vector, rotation first."""
    w = so3_log(R)
    return ca.vertcat(w, so3_left_jacobian_inverse(w) @ t)


def perturbed_pose(T0: NDArray[np.float64], d: Any) -> tuple[Any, Any]:
    """``(R, t)`` of ``T0 * Exp([dw, dt])`` to first order as gtsam retracts a Pose3.

    gtsam's default Pose3 retraction is the exponential map; here the
    translation uses ``t0 + R0 @ J(dw) dt`` with the exact SO(3) left Jacobian.
    """
    R0 = ca.DM(T0[:3, :3])
    t0 = ca.DM(T0[:3, 3])
    dw, dt = d[0:3], d[3:6]
    th2 = ca.dot(dw, dw)
    th = ca.sqrt(th2 + 1e-300)
    b = ca.if_else(th2 < _SMALL, 0.5 - th2 / 24, (1 - ca.cos(th)) / th2, True)
    c = ca.if_else(th2 < _SMALL, 1.0 / 6 - th2 / 120, (th - ca.sin(th)) / (th2 * th), True)
    W = skew(dw)
    J = ca.DM.eye(3) + b * W + c * (W @ W)
    return R0 @ so3_exp(dw), t0 + R0 @ (J @ dt)


@dataclass
class LeastSquaresResult:
    """Solution of ``min 0.5 * ||r(x)||^2`` by CasADi/IPOPT."""

    x: NDArray[np.float64]
    cost: float
    iterations: int
    success: bool


#: IPOPT exits that mean converged; "search direction too small" is its report once the step is
#: below machine precision at an optimum.
_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Search_Direction_Becomes_Too_Small")


def minimize(
    x: Any,
    f: Any,
    x0: NDArray[np.float64] | None = None,
    *,
    name: str = "calgraph",
    max_iterations: int = 200,
    tolerance: float = 1e-12,
) -> LeastSquaresResult:
    """Minimise the CasADi expression ``f`` over the symbol ``x`` (SX or MX) with IPOPT, exact Hessian.

    Raises :class:`SolverError` naming ``name`` when IPOPT does not converge.
    """
    opts = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.max_iter": max_iterations,
        "ipopt.tol": tolerance,
        "ipopt.acceptable_tol": 1e-9,
    }
    solver = ca.nlpsol(re.sub(r"\W", "_", name), "ipopt", {"x": x, "f": f}, opts)
    start = np.zeros(x.shape[0]) if x0 is None else np.asarray(x0, dtype=float)
    sol = solver(x0=start)
    stats = solver.stats()
    if stats.get("return_status") not in _CONVERGED:
        raise SolverError(f"CasADi/IPOPT did not converge on {name}: {stats.get('return_status')}")
    return LeastSquaresResult(
        x=np.asarray(sol["x"], dtype=float).reshape(-1),
        cost=float(sol["f"]),
        iterations=int(stats.get("iter_count", -1)),
        success=True,
    )


def solve_least_squares(
    residual: Callable[[Any], Any],
    n: int,
    x0: NDArray[np.float64] | None = None,
    *,
    max_iterations: int = 200,
    tolerance: float = 1e-12,
) -> LeastSquaresResult:
    """Minimise ``0.5 * ||residual(x)||^2`` over ``x`` in R^n with IPOPT (exact Hessian).

    ``residual`` maps a CasADi ``MX`` n-vector to a residual vector.
    Raises :class:`SolverError` when IPOPT does not converge.
    """
    x = ca.MX.sym("x", n)
    r = residual(x)
    return minimize(x, 0.5 * ca.dot(r, r), x0, name="calgraph_ls", max_iterations=max_iterations, tolerance=tolerance)
