"""Independent re-solve of a pose graph's objective in CasADi/IPOPT (small graphs, cross-check).

The objective is the one :func:`calgraph.estimation.posegraph.build.build_graph` gives gtsam
with ``weights="file"``: ``0.5 * sum_e r_e^T I_e r_e`` with
``r_e = Log(Z_ij^-1 T_i^-1 T_j)`` (Pose2/Pose3 Logmap, gtsam's tangent order),
gauge fixed by holding the anchor pose (smallest or first fixed id) at its start.
Written from the formulas, not from gtsam, so agreement is evidence for both.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.casadi_lie import perturbed_pose, pose3_log, solve_least_squares
from calgraph.estimation.errors import InputError
from calgraph.estimation.posegraph.build import between_information_gtsam
from calgraph.estimation.posegraph.graph import PoseGraph, pose_from_matrix, pose_matrix

__all__ = ["CasadiSolution", "solve_posegraph_casadi", "pose2_log"]

FloatArray = NDArray[np.float64]


def pose2_log(theta: ca.MX, t: ca.MX) -> ca.MX:
    """gtsam's ``Pose2.Logmap`` of ``(theta, t)``: ``(V(theta)^-1 t, theta)``.

    ``V^-1 = (w/2) [[cot(w/2), 1], [-1, cot(w/2)]]`` with ``w = theta``.
    """
    h = theta / 2
    a = ca.if_else(theta * theta < 1e-10, 1 - theta * theta / 12, h * ca.cos(h) / ca.sin(h), True)
    return ca.vertcat(a * t[0] + h * t[1], -h * t[0] + a * t[1], theta)


@dataclass
class CasadiSolution:
    """Optimised poses (id -> model pose) and the cost in gtsam's 0.5 * sum convention."""

    poses: dict[int, FloatArray]
    cost: float
    iterations: int


def solve_posegraph_casadi(
    graph: PoseGraph, initial: dict[int, FloatArray], *, max_edges: int = 2000
) -> CasadiSolution:
    """Minimise the file-weighted pose-graph objective with IPOPT from ``initial`` (id -> model pose)."""
    if len(graph.edges) > max_edges:
        raise InputError(f"CasADi cross-check is for small graphs (<= {max_edges} edges), got {len(graph.edges)}")
    d = graph.dim
    ids = graph.vertex_ids()
    anchor = min(graph.fixed) if graph.fixed else ids[0]
    free = [v for v in ids if v != anchor]
    col = {v: k for k, v in enumerate(free)}
    nv = 3 if d == 2 else 6
    T0 = {v: pose_matrix(initial[v]) for v in ids}
    L = [np.linalg.cholesky(between_information_gtsam(graph, e)) for e in graph.edges]

    def pose_of(x: ca.MX, v: int) -> tuple[ca.MX, ca.MX]:
        if d == 2:
            if v == anchor:
                p = initial[v]
                return ca.DM(float(p[2])), ca.DM(p[:2])
            k = col[v] * 3
            return x[k + 2], x[k : k + 2]
        if v == anchor:
            return ca.DM(T0[v][:3, :3]), ca.DM(T0[v][:3, 3])
        k = col[v] * 6
        return perturbed_pose(T0[v], x[k : k + 6])

    def residual(x: ca.MX) -> ca.MX:
        rs = []
        for e, Le in zip(graph.edges, L, strict=True):
            Z = pose_matrix(e.measurement)
            if d == 2:
                thi, ti = pose_of(x, e.i)
                thj, tj = pose_of(x, e.j)
                c, s = ca.cos(thi), ca.sin(thi)
                Ri_T = ca.vertcat(ca.horzcat(c, s), ca.horzcat(-s, c))
                t_rel = Ri_T @ (tj - ti)
                Rz_T = ca.DM(Z[:2, :2].T)
                dth = thj - thi - float(np.arctan2(Z[1, 0], Z[0, 0]))
                err_th = ca.atan2(ca.sin(dth), ca.cos(dth))
                r = pose2_log(err_th, Rz_T @ (t_rel - ca.DM(Z[:2, 2])))
            else:
                Ri, ti = pose_of(x, e.i)
                Rj, tj = pose_of(x, e.j)
                Rz_T = ca.DM(Z[:3, :3].T)
                R_err = Rz_T @ (Ri.T @ Rj)
                t_err = Rz_T @ (Ri.T @ (tj - ti) - ca.DM(Z[:3, 3]))
                r = pose3_log(R_err, t_err)
            rs.append(ca.DM(Le.T) @ r)
        return ca.vertcat(*rs)

    x0 = np.zeros(nv * len(free))
    if d == 2:
        for v in free:
            x0[col[v] * 3 : col[v] * 3 + 3] = initial[v]
    res = solve_least_squares(residual, nv * len(free), x0)
    out: dict[int, FloatArray] = {anchor: np.asarray(initial[anchor], dtype=float).copy()}
    for v in free:
        xv = res.x[col[v] * nv : col[v] * nv + nv]
        if d == 2:
            out[v] = xv.copy()
        else:
            R, t = perturbed_pose(T0[v], ca.DM(xv))
            T = np.eye(4)
            U, _, Vt = np.linalg.svd(np.asarray(ca.DM(R), dtype=float))
            T[:3, :3] = U @ Vt
            T[:3, 3] = np.asarray(ca.DM(t), dtype=float).reshape(3)
            out[v] = pose_from_matrix(T)
    return CasadiSolution(out, res.cost, res.iterations)
