"""Exact evaluation of the mountain function ``M(N) = sum_k exp(-alpha * d(x_k, N)^q)``, [YF94] eq. (1).

Speed. The exact mountain function costs O(n * nodes * s):

- p = 2: chunked BLAS, ``||x||^2 + ||N||^2 - 2 x.N`` on centred coordinates,
  clamped at 0, with the entries whose squared distance is small against
  ``||x||^2 + ||N||^2`` (where cancellation loses digits) recomputed directly;
- on a grid, the kernels that factorise over the axes, ``p = 1`` with
  ``kernel="distance"`` (``exp(-alpha sum_j |dx_j|)``) and ``p = 2`` with
  ``kernel="squared"`` (the Gaussian), are evaluated exactly as a tensor
  contraction ``M[i_1, ..., i_s] = sum_k prod_j E_j[k, i_j]`` (one GEMM per chunk).

References
----------
[YF94] R. R. Yager, D. P. Filev, "Approximate clustering via the mountain
       method", IEEE Trans. Systems, Man, and Cybernetics 24(8):1279-1284, 1994.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from calgraph.estimation.errors import InputError
from calgraph.perception.mountain.checks import FloatArray, _as_points, _check_norm, _kernel_exponent, _positive
from calgraph.perception.mountain.grids import _check_axes

__all__ = ["kernel_sums", "grid_mountain"]

#: Entries of one distance block (chunk_points x candidates): 4 M doubles = 32 MB.
_BLOCK_ENTRIES = 4_000_000
#: Squared distances below this fraction of ||x||^2 + ||N||^2 are recomputed directly.
_CANCEL_RTOL = 1e-4
#: Entries of a block that should stay in cache for the elementwise passes (2 MB).
_CACHE_ENTRIES = 262_144


# ----------------------------------------------------------------------------- exact evaluation


def kernel_sums(
    points: ArrayLike,
    candidates: ArrayLike,
    alpha: float,
    *,
    p: int = 2,
    kernel: str = "distance",
    weights: ArrayLike | None = None,
) -> FloatArray:
    """Exact ``M(c_j) = sum_k w_k exp(-alpha d(x_k, c_j)^q)`` for every candidate, chunked.

    ``d`` is the p-norm distance; ``q = 1`` for ``kernel="distance"`` ([YF94] eq. 1),
    ``q = 2`` for ``kernel="squared"``.

    Parameters
    ----------
    points
        (n, s) data.
    candidates
        (m, s) candidate centres (grid nodes, or data points for subtractive clustering).
    alpha
        > 0, in 1 / (data unit)^q.
    weights
        (n,) non-negative point weights (default 1).

    Returns
    -------
    (m,) mountain values.

    Notes
    -----
    p = 2 uses ``||x||^2 + ||c||^2 - 2 x.c`` (one GEMM per block) on coordinates
    centred at the candidates' mean; where the result is below
    ``1e-4 (||x||^2 + ||c||^2)`` the difference is recomputed directly, so the
    relative error of each distance stays at the level of a direct evaluation.
    """
    X = _as_points(points)
    C = _as_points(candidates, "candidates")
    if C.shape[1] != X.shape[1]:
        raise InputError(f"candidates have {C.shape[1]} coordinates, points {X.shape[1]}", field="candidates")
    alpha = _positive(alpha, "alpha")
    _check_norm(p, kernel)
    q = _kernel_exponent(kernel)
    w = None if weights is None else np.asarray(weights, dtype=float).reshape(-1)
    if w is not None and w.shape[0] != X.shape[0]:
        raise InputError(f"need {X.shape[0]} weights, got {w.shape[0]}", field="weights")
    n, m = X.shape[0], C.shape[0]
    origin = C.mean(axis=0)
    Xc, Cc = X - origin, C - origin
    cc = np.einsum("ij,ij->i", Cc, Cc)
    out = np.zeros(m)
    rows = max(1, _CACHE_ENTRIES // max(m, 1))
    for a in range(0, n, rows):
        xb = Xc[a : a + rows]
        if p == 2:
            xx = np.einsum("ij,ij->i", xb, xb)
            D = xb @ Cc.T
            D *= -2.0
            D += xx[:, None]
            D += cc[None, :]
            scale = xx[:, None] + cc[None, :]
            risky = np.nonzero(D < _CANCEL_RTOL * scale)
            if risky[0].size:
                diff = xb[risky[0]] - Cc[risky[1]]
                D[risky] = np.einsum("ij,ij->i", diff, diff)
            if q == 1:
                np.sqrt(D, out=D)
        else:
            D = np.abs(xb[:, 0, None] - Cc[None, :, 0])
            for j in range(1, X.shape[1]):
                D += np.abs(xb[:, j, None] - Cc[None, :, j])
            if q == 2:
                np.square(D, out=D)
        D *= -alpha
        np.exp(D, out=D)
        out += D.sum(axis=0) if w is None else w[a : a + rows] @ D
    return out


def _separable(p: int, kernel: str) -> bool:
    return (p == 1 and kernel == "distance") or (p == 2 and kernel == "squared")


def grid_mountain(
    points: ArrayLike,
    axes: Sequence[ArrayLike],
    alpha: float,
    *,
    p: int = 2,
    kernel: str = "distance",
    weights: ArrayLike | None = None,
) -> FloatArray:
    """Exact mountain function on a tensor grid (uniform or not), shape (r_1, ..., r_s).

    Kernels that factorise over the axes (``p=1, kernel="distance"`` and
    ``p=2, kernel="squared"``) are evaluated as ``sum_k prod_j E_j[k, i_j]``
    with ``E_j[k, i] = exp(-alpha |x_kj - a_j[i]|^q)``, one GEMM per chunk of points;
    the others through :func:`kernel_sums` over the flattened nodes.
    """
    X = _as_points(points)
    A = _check_axes(axes, X.shape[1])
    alpha = _positive(alpha, "alpha")
    _check_norm(p, kernel)
    shape = tuple(a.size for a in A)
    q = _kernel_exponent(kernel)
    w = None if weights is None else np.asarray(weights, dtype=float).reshape(-1)
    if not _separable(p, kernel) or X.shape[1] == 1:
        return _grid_broadcast(X, A, alpha, p, q, w).reshape(shape)
    rest = int(np.prod(shape[1:]))
    rows = max(1, _BLOCK_ENTRIES // max(rest + shape[0], 1))
    out = np.zeros((shape[0], rest))
    for a in range(0, X.shape[0], rows):
        xb = X[a : a + rows]
        E = [np.exp(-alpha * np.abs(xb[:, j, None] - A[j][None, :]) ** q) for j in range(X.shape[1])]
        kr = E[1]
        for Ej in E[2:]:  # Khatri-Rao (row-wise Kronecker) product of E_2 ... E_s
            kr = (kr[:, :, None] * Ej[:, None, :]).reshape(kr.shape[0], -1)
        left = E[0] if w is None else E[0] * w[a : a + rows, None]
        out += left.T @ kr
    return out.reshape(shape)


def _grid_broadcast(
    X: FloatArray, A: list[FloatArray], alpha: float, p: int, q: int, w: FloatArray | None
) -> FloatArray:
    """Exact non-separable kernel on a grid: per-axis differences summed by broadcasting.

    ``alpha^(2/q) (x_kj - a_j[i])^2`` (p = 2) or ``alpha^(1/q) |x_kj - a_j[i]|`` (p = 1) per axis,
    added over the axes into a (chunk, nodes) block that fits in cache, then one ``sqrt``
    (p = 2, q = 1) or square (p = 1, q = 2) and one ``exp``. The differences are taken
    coordinate by coordinate, so there is no cancellation (unlike the GEMM expansion).
    """
    m = int(np.prod([a.size for a in A]))
    rows = max(1, _CACHE_ENTRIES // m)
    out = np.zeros(m)
    scale = alpha ** (1.0 / q)  # so that the final transform yields alpha * d^q
    block = np.empty((rows, m))
    for a0 in range(0, X.shape[0], rows):
        xb = X[a0 : a0 + rows]
        B = block[: xb.shape[0]]
        view = B.reshape((xb.shape[0],) + tuple(a.size for a in A))
        for j, a in enumerate(A):
            t = scale * (xb[:, j, None] - a[None, :])
            t = t * t if p == 2 else np.abs(t)
            idx = (slice(None),) + tuple(slice(None) if i == j else None for i in range(len(A)))
            if j == 0:
                view[...] = t[idx]
            else:
                view += t[idx]
        if p == 2 and q == 1:
            np.sqrt(B, out=B)
        elif p == 1 and q == 2:
            np.square(B, out=B)
        np.negative(B, out=B)
        np.exp(B, out=B)
        out += B.sum(axis=0) if w is None else w[a0 : a0 + rows] @ B
    return out
