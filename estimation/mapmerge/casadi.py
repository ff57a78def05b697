"""CasADi/IPOPT re-solve of the map-merge factor graph's objective, compared with gtsam's optimum."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from calgraph.estimation.geometry import as_transform, pose_error, transform_from_rt
from calgraph.estimation.mapmerge.graph import TransformEstimate
from calgraph.estimation.mapmerge.localmap import LocalMap

__all__ = ["cross_check_casadi"]


def cross_check_casadi(
    map_a: LocalMap,
    map_b: LocalMap,
    matches: ArrayLike,
    est: TransformEstimate,
    T_init: ArrayLike,
    *,
    robust_k: float = 3.0,
) -> dict[str, float]:
    """Re-solve the factor graph's objective with CasADi/IPOPT from ``T_init`` and compare with ``est``.

    Objective: ``sum rho(||W_a (a_i - L)||) + rho(||W_b (T^{-1} L - b_j)||)``
    with ``W = chol(C)^{-1}`` and gtsam's Huber / Cauchy ``rho`` (or
    ``e^2 / 2``). Poses are perturbed as gtsam retracts them
    (:func:`calgraph.estimation.casadi_lie.perturbed_pose`; ``(x, y, theta)`` for Pose2).

    Returns ``rot_diff_deg``, ``trans_diff_m`` (CasADi vs gtsam), ``landmark_diff_m``,
    ``cost_casadi``, ``cost_gtsam`` (gtsam's ``graph.error`` at its optimum).
    """
    import casadi as ca

    from calgraph.estimation.casadi_lie import minimize, perturbed_pose
    from calgraph.estimation.robust import casadi_cost

    M = np.asarray(matches, dtype=np.int64).reshape(-1, 2)
    planar = est.planar
    dim = 2 if planar else 3
    T0 = as_transform(T_init, field="T_init")
    Ca, Cb = map_a.covariances(), map_b.covariances()
    npose = 3 if planar else 6
    n = npose + dim * len(M)
    x = ca.MX.sym("x", n)
    if planar:
        th = float(np.arctan2(T0[1, 0], T0[0, 0])) + x[2]
        R = ca.vertcat(ca.horzcat(ca.cos(th), -ca.sin(th)), ca.horzcat(ca.sin(th), ca.cos(th)))
        t = ca.vertcat(T0[0, 3] + x[0], T0[1, 3] + x[1])
    else:
        R, t = perturbed_pose(T0, x[0:6])

    f = 0
    for m, (i, j) in enumerate(M):
        L0 = map_a.points[i, :dim]
        Lm = ca.DM(L0) + x[npose + dim * m : npose + dim * (m + 1)]
        Wa = np.linalg.inv(np.linalg.cholesky(Ca[i, :dim, :dim]))
        Wb = np.linalg.inv(np.linalg.cholesky(Cb[j, :dim, :dim]))
        ra = ca.DM(Wa) @ (ca.DM(map_a.points[i, :dim]) - Lm)
        rb = ca.DM(Wb) @ (R.T @ (Lm - t) - ca.DM(map_b.points[j, :dim]))
        f += casadi_cost(ca.dot(ra, ra), est.robust, robust_k) + casadi_cost(ca.dot(rb, rb), est.robust, robust_k)
    # IPOPT's KKT tolerance: at 1e-12 it ran out of iterations on victoria_split from a start 1e-15 away
    # from one where it converged; at 1e-10 it stops at the same optimum (8.9e-9 deg from gtsam's)
    sol = minimize(x, f, name="the map-merge cost", max_iterations=500, tolerance=1e-10)
    xs = sol.x
    if planar:
        thv = float(np.arctan2(T0[1, 0], T0[0, 0])) + xs[2]
        Tc = transform_from_rt(
            np.array([[np.cos(thv), -np.sin(thv), 0], [np.sin(thv), np.cos(thv), 0], [0, 0, 1.0]]),
            [T0[0, 3] + xs[0], T0[1, 3] + xs[1], 0.0],
        )
    else:
        Rv, tv = perturbed_pose(T0, ca.DM(xs[:6]))
        Tc = transform_from_rt(np.asarray(ca.evalf(Rv)), np.asarray(ca.evalf(tv)).reshape(3))
    L = np.array([map_a.points[i, :dim] + xs[npose + dim * m : npose + dim * (m + 1)] for m, (i, _j) in enumerate(M)])
    rot, tr = pose_error(Tc, est.T_a_b)
    return {
        "rot_diff_deg": float(np.rad2deg(rot)),
        "trans_diff_m": tr,
        "landmark_diff_m": float(np.abs(L - est.landmarks[:, :dim]).max()),
        "cost_casadi": sol.cost,
        "cost_gtsam": float(est.solve.final_error),
    }
