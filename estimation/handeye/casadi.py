"""CasADi cross-check of the one-stage hand/eye estimator: the same cost, an independent solver.

The cost is the one :func:`calgraph.estimation.handeye.graph.build_graph` builds:
``sum_i rho(||W_c r_i||^2) + 0.5 * sum_i ||W_h Log(H_meas_i^-1 H_i)||^2`` (``rho`` the square, or
gtsam's Huber / Cauchy cost), written here
symbolically with :mod:`calgraph.estimation.casadi_lie` (gtsam's retraction and Logmap) and minimised
by IPOPT from the same start as gtsam (closed-form X, Y; measured hand poses). Variables are
the tangent-space coordinates of every pose around that start.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.casadi_lie import LeastSquaresResult, minimize, perturbed_pose, pose3_log
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import distortion5, pose_error, transform_from_rt
from calgraph.estimation.handeye.data import HandEyeData
from calgraph.estimation.handeye.residuals import RESIDUALS, _hand_sigmas, _station_sigmas, _stations
from calgraph.estimation.robust import casadi_cost

__all__ = ["CrossCheck", "casadi_handeye"]

FloatArray = NDArray[np.float64]


@dataclass
class CrossCheck:
    """The CasADi solution and its difference from a reference (gtsam) solution."""

    X: FloatArray
    Y: FloatArray
    cost: float
    iterations: int
    time_s: float
    rot_diff_deg: float = float("nan")
    trans_diff_m: float = float("nan")
    cost_diff: float = float("nan")

    def as_dict(self) -> dict[str, Any]:
        return {
            "X": self.X,
            "Y": self.Y,
            "cost": self.cost,
            "iterations": self.iterations,
            "time_s": self.time_s,
            "rot_diff_deg": self.rot_diff_deg,
            "trans_diff_m": self.trans_diff_m,
            "cost_diff": self.cost_diff,
        }


def _inv(R: Any, t: Any) -> tuple[Any, Any]:
    return R.T, -(R.T @ t)


def _mul(a: tuple[Any, Any], b: tuple[Any, Any]) -> tuple[Any, Any]:
    return a[0] @ b[0], a[0] @ b[1] + a[1]


def _project(p: Any, K: FloatArray, dist: FloatArray) -> Any:
    k1, k2, p1, p2, k3 = (float(v) for v in dist)
    x, y = p[0, :] / p[2, :], p[1, :] / p[2, :]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return ca.vertcat(K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2])  # (2, M)


def _solve_sx(residual: Any, n: int, tolerance: float, robust: str | None = None, k: float = 1.0) -> LeastSquaresResult:
    """``min sum_f rho(||r_f(x)||^2)`` with IPOPT on a scalar (SX) expression graph.

    ``residual(x)`` returns a list of per-factor whitened residual blocks; ``rho`` is the
    plain square (the least-squares cost of :func:`calgraph.estimation.casadi_lie.solve_least_squares`)
    unless a robust kernel is given, which applies to the station blocks (every other block, see
    :func:`casadi_handeye`).

    Same problem as :func:`calgraph.estimation.casadi_lie.solve_least_squares`, built with ``SX`` (much
    faster here: the residual is thousands of small scalar operations), solved by
    :func:`calgraph.estimation.casadi_lie.minimize`.
    """
    x = ca.SX.sym("x", n)
    blocks = residual(x)
    f = 0
    for kind, r in blocks:
        f = f + casadi_cost(ca.dot(r, r), robust if kind == "station" else None, k)
    return minimize(x, f, name="the hand/eye cost", tolerance=tolerance)


def casadi_handeye(
    data: HandEyeData,
    X0: FloatArray,
    Y0: FloatArray,
    *,
    residual: str = "pose",
    errors_in_variables: bool = True,
    reference: tuple[FloatArray, float] | None = None,
    robust: str | None = None,
    robust_k: float | None = None,
    tolerance: float = 1e-9,
) -> CrossCheck:
    """Minimise the one-stage hand/eye cost with CasADi/IPOPT from ``(X0, Y0)`` and the measured hands.

    ``robust``/``robust_k`` apply the same m-estimator as the graph to each station block.
    ``reference`` is ``(X_ref, cost_ref)`` (e.g. gtsam's X and final cost in the same 0.5-sum
    convention); the differences are then filled in. Raises :class:`SolverError` if IPOPT fails.
    """
    if residual not in RESIDUALS:
        raise InputError(f"unknown residual {residual!r}; expected one of {RESIDUALS}", field="--residual")
    H = np.asarray(data.T_base_hand, dtype=float)
    n = data.n_stations
    stations = _stations(data, residual)
    hs = _hand_sigmas(data)
    dim = 12 + (6 * n if errors_in_variables else 0)
    K = None if data.K is None else np.asarray(data.K, dtype=float)
    dist = distortion5(data.dist)

    def residuals(x: Any) -> Any:
        Xp = perturbed_pose(X0, x[0:6])
        Yp = perturbed_pose(Y0, x[6:12])
        Xinv = _inv(*Xp)
        out = []
        for i, st in enumerate(stations):
            if errors_in_variables:
                Hp = perturbed_pose(H[i], x[12 + 6 * i : 18 + 6 * i])
                Hm_inv = _inv(ca.DM(H[i][:3, :3]), ca.DM(H[i][:3, 3]))
                rh = pose3_log(*_mul(Hm_inv, Hp))
                out.append(("prior", rh / ca.DM(hs)))
            else:
                Hp = (ca.DM(H[i][:3, :3]), ca.DM(H[i][:3, 3]))
            Ainv = _inv(*Hp) if data.setup == "eye_in_hand" else Hp
            B = _mul(_mul(Xinv, Ainv), Yp)
            w = ca.DM(1.0 / _station_sigmas(data, st))
            if st.kind == "pose":
                assert st.B_meas is not None
                Bm_inv = _inv(ca.DM(st.B_meas[:3, :3]), ca.DM(st.B_meas[:3, 3]))
                r = pose3_log(*_mul(Bm_inv, B))
            else:
                assert st.q is not None and st.obs is not None
                m = st.q.shape[0]
                pc = B[0] @ ca.DM(st.q.T) + ca.repmat(B[1], 1, m)  # (3, M) camera-frame points
                if st.kind == "position":
                    r = ca.vec(pc - ca.DM(st.obs.T))
                else:
                    assert K is not None
                    r = ca.vec(_project(pc, K, dist) - ca.DM(st.obs.T))
            out.append(("station", r * w))
        return out

    t0 = time.perf_counter()
    k = robust_k if robust_k is not None else {"huber": 1.345, "cauchy": 2.3849}.get(robust or "", 1.0)
    sol = _solve_sx(residuals, dim, tolerance, robust, k)
    elapsed = time.perf_counter() - t0
    d = sol.x
    Xs = perturbed_pose(X0, ca.DM(d[0:6]))
    Ys = perturbed_pose(Y0, ca.DM(d[6:12]))
    X = transform_from_rt(np.asarray(Xs[0]), np.asarray(Xs[1]).reshape(3))
    Y = transform_from_rt(np.asarray(Ys[0]), np.asarray(Ys[1]).reshape(3))
    out = CrossCheck(X=X, Y=Y, cost=sol.cost, iterations=sol.iterations, time_s=elapsed)
    if reference is not None:
        X_ref, cost_ref = reference
        rot_rad, out.trans_diff_m = pose_error(X, X_ref)
        out.rot_diff_deg = float(np.degrees(rot_rad))
        out.cost_diff = float(sol.cost - cost_ref)
    return out
