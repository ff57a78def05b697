"""SE-Sync weights, cost and certificate of global optimality for pose graphs.

Convention (Rosen, Carlone, Bandeira, Leonard, "SE-Sync: A certifiably correct
algorithm for synchronization over the special Euclidean group", IJRR 2019,
eq. 9 and Sec. 4): for edges ``(i, j)`` with measurement ``(R~_ij, t~_ij)``

    f(R, t) = sum_ij kappa_ij ||R_j - R_i R~_ij||_F^2 + tau_ij ||t_j - t_i - R_i t~_ij||^2

(no 1/2; chordal rotation term), with isotropic weights from the edge's
information matrix (translation block ``I_tt``, rotation block ``I_RR``):
2-D ``tau = 2 / tr(I_tt^-1)``, ``kappa = I_33``; 3-D ``tau = 3 / tr(I_tt^-1)``,
``kappa = 3 / (2 tr(I_RR^-1))``.

Certificate (Rosen et al. 2019, Sec. 4.1, Thm. 7 and Alg. 2): write
``f = tr(M X^T X)`` with ``X = [t_1 .. t_n, R_1 .. R_n]`` (d x n(1+d)) and the
sparse data matrix ``M = sum_e kappa_e A_e A_e^T + tau_e b_e b_e^T``. At a
candidate ``X``, the Lagrange multipliers of ``R_i^T R_i = I`` are
``Lambda_i = Sym(R_i^T (X M)_{R_i})``; ``X`` is a global optimum if
``S = M - BlockDiag(0, Lambda) >= 0``. (SE-Sync states the test on the
translation-marginalised ``Q - Lambda``; by the generalised Schur complement
(``L(W_tau) >= 0`` with its null space ``1`` annihilated by the coupling
block) ``S >= 0`` iff ``Q - Lambda >= 0``, so the sparse ``S`` is tested
directly.) Positive semi-definiteness up to ``-delta`` is decided exactly by
the inertia of a symmetric sparse ``LDL^T`` of ``S + delta I`` (Sylvester's
law): no eigenvalue iteration that could stop early.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import matrices_from_quat_xyzw
from calgraph.estimation.posegraph.graph import PoseGraph, check_pose_only

__all__ = ["sesync_weights", "sesync_cost", "data_matrix", "Certificate", "certify", "rotations_translations"]

FloatArray = NDArray[np.float64]


def sesync_weights(graph: PoseGraph) -> tuple[FloatArray, FloatArray]:
    """Isotropic SE-Sync weights ``(tau (m,), kappa (m,))`` from each edge's information (module docstring)."""
    info = np.stack([e.information for e in graph.edges])
    if graph.dim == 2:
        Itt = info[:, :2, :2]
        tau = 2.0 / np.trace(np.linalg.inv(Itt), axis1=1, axis2=2)
        kappa = info[:, 2, 2].copy()
    else:
        Itt, IRR = info[:, :3, :3], info[:, 3:, 3:]
        tau = 3.0 / np.trace(np.linalg.inv(Itt), axis1=1, axis2=2)
        kappa = 3.0 / (2.0 * np.trace(np.linalg.inv(IRR), axis1=1, axis2=2))
    return tau, kappa


def rotations_translations(dim: int, poses: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(n, d, d) rotations and (n, d) translations of model poses (n, 3) or (n, 7)."""
    poses = np.asarray(poses, dtype=float)
    if dim == 2:
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
        return R, poses[:, :2]
    return matrices_from_quat_xyzw(poses[:, 3:]), poses[:, :3]


def _edge_arrays(
    graph: PoseGraph, index: dict[int, int]
) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray, FloatArray]:
    i = np.array([index[e.i] for e in graph.edges])
    j = np.array([index[e.j] for e in graph.edges])
    Rij, tij = rotations_translations(graph.dim, np.stack([e.measurement for e in graph.edges]))
    return i, j, Rij, tij


def sesync_cost(graph: PoseGraph, poses: dict[int, FloatArray]) -> float:
    """SE-Sync objective ``f`` (module docstring) of ``poses`` (id -> model pose) on ``graph``."""
    ids = sorted(poses)
    index = {v: k for k, v in enumerate(ids)}
    missing = [v for v in graph.vertex_ids() if v not in index]
    if missing:
        raise InputError(f"no pose for vertices {missing[:5]}", field="poses")
    R, t = rotations_translations(graph.dim, np.stack([poses[v] for v in ids]))
    i, j, Rij, tij = _edge_arrays(graph, index)
    tau, kappa = sesync_weights(graph)
    rot = R[j] - R[i] @ Rij
    tr = t[j] - t[i] - np.einsum("mab,mb->ma", R[i], tij)
    return float(np.sum(kappa * np.sum(rot**2, axis=(1, 2))) + np.sum(tau * np.sum(tr**2, axis=1)))


def data_matrix(graph: PoseGraph, ids: list[int]) -> sp.csc_matrix:
    """SE-Sync data matrix ``M`` (n(1+d) square, sparse) with ``f = tr(M X^T X)``, ``X = [t, R]``.

    Columns ``0..n-1`` are translations, ``n + d*k .. n + d*k + d - 1`` rotation ``k``
    (vertex ``ids[k]``).
    """
    d = graph.dim
    n = len(ids)
    index = {v: k for k, v in enumerate(ids)}
    i, j, Rij, tij = _edge_arrays(graph, index)
    tau, kappa = sesync_weights(graph)
    m = len(i)
    rows, cols, vals = [], [], []
    # rotation term: columns of A_e (d per edge): +I at block j, -R_ij at block i
    for c in range(d):
        col = np.arange(m) * d + c
        for r in range(d):
            rows.append(n + d * j + r)
            cols.append(col)
            vals.append(np.sqrt(kappa) * (1.0 if r == c else 0.0))
            rows.append(n + d * i + r)
            cols.append(col)
            vals.append(-np.sqrt(kappa) * Rij[:, r, c])
    # translation term: b_e: +1 at t_j, -1 at t_i, -t_ij at the rotation block of i
    base = d * m
    col = base + np.arange(m)
    rows += [j, i]
    cols += [col, col]
    vals += [np.sqrt(tau), -np.sqrt(tau)]
    for r in range(d):
        rows.append(n + d * i + r)
        cols.append(col)
        vals.append(-np.sqrt(tau) * tij[:, r])
    B = sp.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n * (1 + d), base + m)
    )
    return (B @ B.T).tocsc()


@dataclass(frozen=True)
class Certificate:
    """Outcome of the optimality check.

    ``certified``: True (global optimum of the SE-Sync problem, up to
    ``tolerance``), False (the certificate matrix has ``negative_eigenvalues``
    eigenvalues below ``-tolerance``: a saddle or local optimum, or the
    relaxation is not tight, or the point is not stationary), None (could not be decided, see ``reason``).
    ``stationarity``: max-norm of ``X S`` (half the Riemannian gradient) relative to ``max(diag M)``;
    certification needs it at most ``grad_tol`` (:func:`certify`). ``duality_gap``: ``f(X) - tr(Lambda)``; when
    ``S >= 0``, ``tr(Lambda)`` is a lower bound on the optimum (weak duality),
    so the gap bounds the suboptimality of ``X``; certification also requires
    ``gap <= gap_tol * f(X)``. ``min_eigenvalue``: smallest eigenvalue of ``S``
    found by shift-invert Lanczos (informative; the verdict uses the exact
    inertia).
    """

    certified: bool | None
    sesync_cost: float
    tolerance: float
    negative_eigenvalues: int | None
    min_eigenvalue: float | None
    stationarity: float
    reason: str
    duality_gap: float = float("nan")


def certify(
    graph: PoseGraph,
    poses: dict[int, FloatArray],
    *,
    rel_tol: float = 1e-6,
    gap_tol: float = 1e-6,
    grad_tol: float = 1e-6,
    estimate_min_eigenvalue: bool = False,
) -> Certificate:
    """Verify that ``poses`` are a global minimiser of the SE-Sync objective of ``graph``.

    Parameters
    ----------
    graph
        The pose graph (its information matrices give the SE-Sync weights).
    poses
        Candidate solution, id -> model pose; should be a critical point of
        :func:`sesync_cost` (e.g. from ``solve_posegraph(..., weights="sesync")``).
    rel_tol
        ``delta = rel_tol * max(diag(M))``: eigenvalues of ``S`` down to
        ``-delta`` count as zero.
    gap_tol
        Certification also needs ``f(X) - tr(Lambda) <= gap_tol * max(f(X), delta)``.
    grad_tol
        ... and stationarity: ``max|X S| / max(diag(M))`` (the Riemannian gradient is ``2 X S``;
        the scale is that of ``delta``) at most ``grad_tol``. Without it a point that is not
        critical can pass: the inertia test allows eigenvalues down to ``-delta`` and the gap is
        ``tr(X S X^T)``, so a perturbed optimum whose translations are refit (gap ~ 0) and whose ``S``
        dips less than ``delta`` below zero was certified (on MIT, a 0.01 rad perturbation at 2.8 times
        the optimal cost). Solver outputs here reach 1e-16 .. 2e-8.
    estimate_min_eigenvalue
        Also estimate ``lambda_min(S)`` by shift-invert Lanczos (capped at 50
        restarts; None if it does not converge). The verdict never depends on it.
    """
    check_pose_only(graph, "the SE-Sync certificate")
    ids = sorted(poses)
    d = graph.dim
    n = len(ids)
    M = data_matrix(graph, ids)
    R, t = rotations_translations(d, np.stack([poses[v] for v in ids]))
    X = np.concatenate([t.T, np.concatenate(list(R), axis=1)], axis=1)  # d x n(1+d)
    XM = (M.T @ X.T).T  # M symmetric
    blocks = XM[:, n:].reshape(d, n, d).transpose(1, 0, 2)  # (n, d, d): (XM)_{R_k}
    Lam = np.einsum("kab,kac->kbc", R, blocks)
    Lam = 0.5 * (Lam + Lam.transpose(0, 2, 1))
    rr = np.repeat(np.arange(n), d * d).reshape(n, d, d)
    rows = n + d * rr + np.arange(d)[None, :, None]
    cols = n + d * rr + np.arange(d)[None, None, :]
    Lfull = sp.csc_matrix((Lam.ravel(), (rows.ravel(), cols.ravel())), shape=M.shape)
    S = (M - Lfull).tocsc()
    scale = float(np.abs(M.diagonal()).max())
    stationarity = float(np.abs(S @ X.T).max()) / scale
    cost = sesync_cost(graph, poses)
    gap = cost - float(np.trace(Lam, axis1=1, axis2=2).sum())
    delta = rel_tol * scale
    A = (S + delta * sp.identity(S.shape[0], format="csc")).tocsc()
    try:
        lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError as exc:
        return Certificate(None, cost, delta, None, None, stationarity, f"sparse factorisation failed: {exc}", gap)
    if not np.array_equal(lu.perm_r, lu.perm_c):
        why = "LDL^T pivoted off the diagonal; inertia unknown"
        return Certificate(None, cost, delta, None, None, stationarity, why, gap)
    pivots = lu.U.diagonal()
    n_neg = int(np.sum(pivots < 0))
    min_eig: float | None
    min_eig = None
    if estimate_min_eigenvalue:
        try:  # shift-invert reuses a factorisation of S + 10 delta I; capped, informative only
            w = spla.eigsh(
                S,
                k=min(d + 3, S.shape[0] - 1),
                sigma=-delta * 10,
                which="LM",
                return_eigenvectors=False,
                maxiter=50,
                tol=1e-8,
            )
            min_eig = float(np.min(w))
        except Exception:  # noqa: BLE001  (informative only)
            min_eig = None
    gap_ok = gap <= gap_tol * max(cost, delta)
    if stationarity > grad_tol:
        why = (
            f"not a critical point: the Riemannian gradient 2 X S has max|X S| = {stationarity:.3g} max(diag M), "
            f"over {grad_tol:g} (optimise further)"
            + (f"; S = M - Lambda has {n_neg} eigenvalue(s) below -{delta:.3g}" if n_neg else "")
        )
        return Certificate(False, cost, delta, n_neg, min_eig, stationarity, why, gap)
    if n_neg == 0 and gap_ok:
        why = f"S = M - Lambda is positive semidefinite; duality gap {gap:.3g} (global optimum)"
        return Certificate(True, cost, delta, 0, min_eig, stationarity, why, gap)
    if n_neg == 0:
        why = (
            f"S = M - Lambda is positive semidefinite but the duality gap {gap:.3g} exceeds {gap_tol:g} * f: "
            f"the candidate is within {gap:.3g} of the global optimum, not yet at it (optimise further)"
        )
        return Certificate(False, cost, delta, 0, min_eig, stationarity, why, gap)
    why = f"S = M - Lambda has {n_neg} eigenvalue(s) below -{delta:.3g}: not certified as the global optimum"
    return Certificate(False, cost, delta, n_neg, min_eig, stationarity, why, gap)
