"""Riemannian Newton on the SE-Sync objective: second-order convergence to the optimum a certificate checks.

gtsam's Gauss-Newton and LM on the SE-Sync objective (Frobenius factors) converge only linearly:
the objective is a non-zero-residual least-squares problem, and Gauss-Newton drops the curvature of
the rotation constraint (on sphere2500 the error halves every two iterations, 37 iterations to a
relative change of 1e-10). The exact Riemannian Hessian is cheap here and is the certificate's own
matrix: with ``f(X) = tr(X M X^T)``, ``X = [t_1 .. t_n, R_1 .. R_n]`` (d x n(1+d), the data matrix
``M`` of :func:`~calgraph.estimation.posegraph.certificate.data_matrix`) and a tangent direction
``V = [dt_1 .. dt_n, R_1 W_1 .. R_n W_n]`` (``W_k`` skew), the second derivative of ``f`` along
``t + s dt, R_k exp(s W_k)`` is ``2 tr(V S V^T)`` with ``S = M - BlockDiag(0, Lambda)`` and
``Lambda_k = Sym(R_k^T (X M)_{R_k})`` (Rosen et al. 2019, Sec. 4.1). In tangent coordinates
``xi`` (``dt_k`` and the ``d(d-1)/2`` rotation coordinates of ``W_k``, ``V = J xi``) Newton's step
solves ``2 J^T (I_d (x) S) J xi = -J^T vec(2 X M)``, one sparse factorisation per step, with one
pose held fixed (the gauge). Each step is accepted only if ``f`` decreases (else damped, as LM).
At a certified optimum ``S >= 0``, so near it the system is positive definite and the iteration
converges quadratically.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from calgraph.estimation.geometry import so3_exp_batch
from calgraph.estimation.posegraph.certificate import data_matrix, rotations_translations, sesync_cost
from calgraph.estimation.posegraph.graph import PoseGraph

__all__ = ["NewtonResult", "riemannian_newton"]

FloatArray = NDArray[np.float64]


@dataclass
class NewtonResult:
    """Outcome of :func:`riemannian_newton`: poses, SE-Sync cost per iteration, gradient norm, time."""

    poses: dict[int, FloatArray]
    costs: list[float]
    iterations: int
    gradient_norm: float
    converged: bool
    time_s: float


def _generators(d: int) -> FloatArray:
    """(k, d, d) basis of so(d): one generator in 2-D, three (hat e_x, e_y, e_z) in 3-D."""
    if d == 2:
        return np.array([[[0.0, -1.0], [1.0, 0.0]]])
    G = np.zeros((3, 3, 3))
    for a, (i, j) in enumerate([(2, 1), (0, 2), (1, 0)]):
        G[a, i, j], G[a, j, i] = 1.0, -1.0
    return G


def _tangent_map(R: FloatArray, n: int, d: int) -> sp.csr_matrix:
    """``J`` (d N x n dof) mapping tangent coordinates to the ambient ``vec_rows(V)``, ``N = n (1 + d)``."""
    N = n * (1 + d)
    G = _generators(d)
    r = G.shape[0]
    dof = d + r
    rows, cols, vals = [], [], []
    k = np.arange(n)
    for a in range(d):  # translations: V[a, k] = dt_k[a]
        rows.append(a * N + k)
        cols.append(k * dof + a)
        vals.append(np.ones(n))
    RG = np.einsum("kac,ecb->keab", R, G)  # (n, r, d, d): R_k G_e
    for e in range(r):
        for a in range(d):
            for b in range(d):
                rows.append(a * N + n + d * k + b)
                cols.append(k * dof + d + e)
                vals.append(RG[:, e, a, b])
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(d * N, n * dof))


def _cost_and_parts(M: sp.csc_matrix, X: FloatArray, n: int, d: int) -> tuple[float, FloatArray, sp.csc_matrix]:
    """``(f, X M, S)`` at ``X``."""
    XM = np.asarray((M @ X.T).T)
    f = float(np.sum(X * XM))
    R = X[:, n:].reshape(d, n, d).transpose(1, 0, 2)
    blocks = XM[:, n:].reshape(d, n, d).transpose(1, 0, 2)
    Lam = np.einsum("kab,kac->kbc", R, blocks)
    Lam = 0.5 * (Lam + Lam.transpose(0, 2, 1))
    rr = np.repeat(np.arange(n), d * d).reshape(n, d, d)
    rws = n + d * rr + np.arange(d)[None, :, None]
    cls = n + d * rr + np.arange(d)[None, None, :]
    S = (M - sp.csc_matrix((Lam.ravel(), (rws.ravel(), cls.ravel())), shape=M.shape)).tocsc()
    return f, XM, S


def _retract(X: FloatArray, xi: FloatArray, n: int, d: int) -> FloatArray:
    dof = d + (1 if d == 2 else 3)
    Z = xi.reshape(n, dof)
    Y = X.copy()
    Y[:, :n] += Z[:, :d].T
    R = X[:, n:].reshape(d, n, d).transpose(1, 0, 2)
    if d == 2:
        c, s = np.cos(Z[:, 2]), np.sin(Z[:, 2])
        E = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    else:
        E = so3_exp_batch(Z[:, 3:6])
    Rn = np.einsum("kab,kbc->kac", R, E)
    Y[:, n:] = Rn.transpose(1, 0, 2).reshape(d, n * d)
    return Y


class _ReorderedLU:
    """Sparse ``A x = b`` for a sequence of symmetric matrices with one sparsity pattern (the Newton systems):
    SuperLU's fill-reducing ordering (MMD on ``A + A^T``) is computed at the first factorisation and
    reused, each later matrix permuted once and factorised in that order ("NATURAL"), with the same fill.
    (sphere2500's 15k x 15k system: 0.68 s instead of 0.80 s per factorisation, steps equal to 1e-11.)"""

    def __init__(self) -> None:
        self._q: NDArray[np.intp] | None = None

    def solve(self, A: sp.csc_matrix, b: FloatArray) -> FloatArray:
        """``A^-1 b`` (raises RuntimeError if SuperLU finds ``A`` singular)."""
        opts = {"diag_pivot_thresh": 0.0, "options": {"SymmetricMode": True}}
        if self._q is None:
            lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", **opts)
            self._q = np.argsort(lu.perm_c)  # column perm_c[k] of L U is column k of A
            return np.asarray(lu.solve(b))
        q = self._q
        lu = spla.splu(A[q][:, q].tocsc(), permc_spec="NATURAL", **opts)
        x = np.empty_like(b)
        x[q] = lu.solve(np.ascontiguousarray(b[q]))
        return x


def riemannian_newton(
    graph: PoseGraph,
    initial: dict[int, FloatArray],
    *,
    max_iterations: int = 50,
    gradient_tol: float = 1e-10,
    anchor: int | None = None,
) -> NewtonResult:
    """Minimise the SE-Sync objective from ``initial`` by Riemannian Newton (module docstring).

    Stops when the tangent gradient's max-norm is at most ``gradient_tol * max(diag M)`` (relative),
    when ``f`` no longer decreases in floating point, or after ``max_iterations``. ``anchor``: the pose
    held fixed (default: the smallest fixed id, else the smallest id). Returns model poses and the cost
    (SE-Sync convention, no 1/2) before each step and at the end.
    """
    from calgraph.estimation.posegraph.init import translations_given_rotations

    t0 = time.perf_counter()
    d = graph.dim
    ids = sorted(initial)
    n = len(ids)
    M = data_matrix(graph, ids)
    R, t = rotations_translations(d, np.stack([initial[v] for v in ids]))
    X = np.concatenate([t.T, np.concatenate(list(R), axis=1)], axis=1)
    dof = d + (1 if d == 2 else 3)
    root = anchor if anchor is not None else (min(graph.fixed) if graph.fixed else ids[0])
    keep = np.ones(n * dof, dtype=bool)
    keep[ids.index(root) * dof : (ids.index(root) + 1) * dof] = False
    scale = float(np.abs(M.diagonal()).max())
    f, XM, S = _cost_and_parts(M, X, n, d)
    costs = [f]
    mu = 0.0
    gnorm = float("inf")
    converged = False
    it = 0
    lin = _ReorderedLU()
    while it < max_iterations:
        Rk = X[:, n:].reshape(d, n, d).transpose(1, 0, 2)
        J = _tangent_map(Rk, n, d)
        g = np.asarray(J.T @ (2.0 * XM).ravel())[keep]
        gnorm = float(np.abs(g).max()) / scale
        if gnorm <= gradient_tol:
            converged = True
            break
        K = sp.kron(sp.identity(d, format="csr"), S, format="csr")
        H = (2.0 * (J.T @ (K @ J))).tocsc()[keep][:, keep]
        Hd = H.diagonal()
        while True:
            A = H if mu == 0.0 else (H + mu * sp.diags(np.maximum(Hd, 1e-12 * scale))).tocsc()
            try:
                step = lin.solve(A, -g)
            except RuntimeError:
                step = None
            if step is not None and np.all(np.isfinite(step)):
                if -0.5 * float(g @ step) <= 1e-15 * max(f, 1e-300):  # predicted decrease below rounding
                    fy = f
                    break
                xi = np.zeros(n * dof)
                xi[keep] = step
                Y = _retract(X, xi, n, d)
                fy, XMy, Sy = _cost_and_parts(M, Y, n, d)
                if fy <= f:
                    break
            mu = max(10.0 * mu, 1e-6)
            if mu > 1e8:
                break
        if mu > 1e8 or fy == f:
            converged = converged or fy == f
            break
        it += 1
        decrease = f - fy
        X, f, XM, S = Y, fy, XMy, Sy
        costs.append(f)
        mu = 0.0 if mu <= 1e-6 else mu / 10.0
        if decrease <= 1e-15 * max(f, 1e-300):
            converged = True
            break
    # the translations exactly optimal for the final rotations (one sparse linear solve): the Newton
    # steps leave them stationary only to the factorisation's accuracy, which the duality gap sees
    Rk = X[:, n:].reshape(d, n, d).transpose(1, 0, 2)
    poses = translations_given_rotations(
        graph, {v: Rk[k] for k, v in enumerate(ids)}, root=root, t_root=X[:, ids.index(root)]
    )
    if it == 0:  # the refit is the one step taken
        costs.append(sesync_cost(graph, poses))
        it = 1
    else:  # part of the last step
        costs[-1] = sesync_cost(graph, poses)
    return NewtonResult(poses, costs, it, gnorm, converged, time.perf_counter() - t0)
