"""Mountain-method clustering (Yager & Filev 1994), subtractive clustering (Chiu 1994), Fuzzy C-Means.

The mountain method [YF94] builds a density-like "mountain" over a set of
candidate cluster centres (a grid of nodes over the data's bounding box, or
any user-given set) and peels off cluster centres one at a time:

- mountain function, [YF94] eq. (1):  ``M_1(N) = sum_k exp(-alpha * d(x_k, N))``
- destruction, [YF94] eq. (2):
  ``M_k(N) = max(M_{k-1}(N) - M*_{k-1} * exp(-beta * d(N*_{k-1}, N)), 0)``
  where ``N*_{k-1}`` is the node of the highest value ``M*_{k-1}`` of ``M_{k-1}``;
- stop when ``M*_1 / M*_k > delta`` or after ``max_centers`` centres.

``d`` is the p-norm distance ``||x - N||_p`` (p = 1 or 2). The exponent of
[YF94] is the distance itself, not its square (``kernel="distance"``, the
default). The Gaussian variant with the squared distance used by much of the
later literature, and by Chiu's subtractive clustering, is ``kernel="squared"``
(``exp(-alpha * ||x - N||_p^2)``).

Ties. The centre of step k is the node of lowest flat index (C order over the
grid, i.e. lexicographically smallest ``(i_1, ..., i_s)``; for a candidate set,
the lowest row) among the nodes whose value is within ``tie_rtol * M*_k`` of
the maximum ``M*_k``. The tolerance makes the choice independent of the
summation order (and thus of the order of the points), which changes the
values by rounding only.

Speed. The exact mountain function costs O(n * nodes * s):

- p = 2: chunked BLAS, ``||x||^2 + ||N||^2 - 2 x.N`` on centred coordinates,
  clamped at 0, with the entries whose squared distance is small against
  ``||x||^2 + ||N||^2`` (where cancellation loses digits) recomputed directly;
- on a grid, the kernels that factorise over the axes, ``p = 1`` with
  ``kernel="distance"`` (``exp(-alpha sum_j |dx_j|)``) and ``p = 2`` with
  ``kernel="squared"`` (the Gaussian), are evaluated exactly as a tensor
  contraction ``M[i_1, ..., i_s] = sum_k prod_j E_j[k, i_j]`` (one GEMM per chunk);
- ``mode="approx"`` (uniform grids): linear (cloud-in-cell) binning of the
  points onto a grid ``refine`` times finer than the node grid, then one FFT
  convolution with the kernel. Its error bound is computed, per node, by a
  second FFT convolution of the per-cell interpolation-error bound (see
  :func:`approx_mountain`), and reported.

References
----------
[YF94] R. R. Yager, D. P. Filev, "Approximate clustering via the mountain
       method", IEEE Trans. Systems, Man, and Cybernetics 24(8):1279-1284, 1994.
[Chiu94] S. L. Chiu, "Fuzzy model identification based on cluster estimation",
       J. Intelligent and Fuzzy Systems 2(3):267-278, 1994.
[Bez81] J. C. Bezdek, "Pattern Recognition with Fuzzy Objective Function
       Algorithms", Plenum, 1981 (FCM, objective J_m).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import DegenerateError, InputError

__all__ = [
    "object_centers",
    "ObjectCenters",
    "MountainClustering",
    "SubtractiveClustering",
    "FuzzyCMeans",
    "ApproxMountain",
    "ScaleParameters",
    "grid_axes",
    "grid_nodes",
    "kernel_sums",
    "grid_mountain",
    "approx_mountain",
    "suggest_parameters",
    "fcm_memberships",
    "fcm_objective",
]

FloatArray = NDArray[np.float64]

#: Entries of one distance block (chunk_points x candidates): 4 M doubles = 32 MB.
_BLOCK_ENTRIES = 4_000_000
#: Squared distances below this fraction of ||x||^2 + ||N||^2 are recomputed directly.
_CANCEL_RTOL = 1e-4
#: Entries of a block that should stay in cache for the elementwise passes (2 MB).
_CACHE_ENTRIES = 262_144
#: Node-spacing blocks on each side of a node whose error bound is resolved per fine cell.
_NEAR = 2


# ----------------------------------------------------------------------------- validation


def _as_points(X: ArrayLike, name: str = "points") -> FloatArray:
    try:
        P = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"points must be numeric: {exc}", field=name) from None
    if P.ndim == 1:
        P = P[:, None]
    if P.ndim != 2:
        raise InputError(f"expected points of shape (n, s), got {P.shape}", field=name)
    if P.shape[0] == 0:
        raise InputError("the point set is empty", field=name)
    if P.shape[1] == 0:
        raise InputError("points have no coordinates (s = 0)", field=name)
    bad = ~np.isfinite(P).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"point {i} is not finite: {P[i].tolist()}", field=name)
    return P


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"must be a finite number > 0, got {value}", field=name)
    return v


def _check_norm(p: int, kernel: str) -> None:
    if p not in (1, 2):
        raise InputError(f"norm must be 1 or 2, got {p}", field="norm")
    if kernel not in ("distance", "squared"):
        raise InputError(f"kernel must be 'distance' or 'squared', got {kernel!r}", field="kernel")


def _kernel_exponent(kernel: str) -> int:
    return 1 if kernel == "distance" else 2


# ----------------------------------------------------------------------------- grids


def grid_axes(
    points: ArrayLike,
    n_nodes: int | Sequence[int],
    bounds: ArrayLike | None = None,
) -> list[FloatArray]:
    """Uniform node coordinates along each axis of the data's bounding box (or of ``bounds``).

    Parameters
    ----------
    points
        (n, s) data, used for the bounding box when ``bounds`` is None.
    n_nodes
        r (same on every axis) or (r_1, ..., r_s); each >= 2 (>= 1 on a flat axis).
    bounds
        (s, 2) rows ``(lo_j, hi_j)`` with ``lo_j < hi_j``, or None.

    Returns
    -------
    list of s arrays, axis j of shape (r_j,), from lo_j to hi_j inclusive.
    """
    P = _as_points(points)
    s = P.shape[1]
    r = np.broadcast_to(np.asarray(n_nodes, dtype=int), (s,)) if np.ndim(n_nodes) == 0 else np.asarray(n_nodes)
    if r.shape != (s,):
        raise InputError(f"need 1 or {s} node counts, got {np.ravel(n_nodes).tolist()}", field="grid")
    if bounds is None:
        lo, hi = P.min(axis=0), P.max(axis=0)
    else:
        B = np.asarray(bounds, dtype=float)
        if B.shape != (s, 2) or not np.isfinite(B).all():
            raise InputError(f"bounds must be {s} finite (lo, hi) pairs, got shape {B.shape}", field="bounds")
        lo, hi = B[:, 0], B[:, 1]
        if (hi <= lo).any():
            j = int(np.flatnonzero(hi <= lo)[0])
            raise InputError(f"axis {j}: lo must be < hi, got lo={lo[j]}, hi={hi[j]}", field="bounds")
    axes = []
    for j in range(s):
        rj = int(r[j])
        if lo[j] == hi[j]:  # all data on one value: one node is the whole axis
            axes.append(np.array([lo[j]]))
            continue
        if rj < 2:
            raise InputError(f"axis {j}: need at least 2 nodes, got {rj}", field="grid")
        axes.append(np.linspace(lo[j], hi[j], rj))
    return axes


def grid_nodes(axes: Sequence[ArrayLike]) -> FloatArray:
    """All nodes of the tensor grid, (prod r_j, s), in C order (the last axis varies fastest)."""
    mesh = np.meshgrid(*[np.asarray(a, dtype=float) for a in axes], indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def _check_axes(axes: Sequence[ArrayLike], s: int) -> list[FloatArray]:
    if len(axes) != s:
        raise InputError(f"need {s} grid axes for {s}-D points, got {len(axes)}", field="axes")
    out = []
    for j, a in enumerate(axes):
        a = np.asarray(a, dtype=float)
        if a.ndim != 1 or a.size == 0 or not np.isfinite(a).all():
            raise InputError(f"axis {j} must be a non-empty finite 1-D array", field="axes")
        if a.size > 1 and (np.diff(a) <= 0).any():
            raise InputError(f"axis {j} must be strictly increasing", field="axes")
        out.append(a)
    return out


def _is_uniform(a: FloatArray) -> bool:
    if a.size < 2:
        return False
    d = np.diff(a)
    return bool(np.all(np.abs(d - d.mean()) <= 1e-9 * abs(d.mean())))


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


# ----------------------------------------------------------------------------- approximate evaluation


@dataclass(frozen=True)
class ApproxMountain:
    """Result of :func:`approx_mountain`.

    ``mountain`` (r_1, ..., r_s) approximate values; ``error_bound`` same shape,
    a rigorous bound on ``|approx - exact|`` at each node (binning error, plus
    a bound on the FFT rounding); ``max_error_bound`` its maximum;
    ``relative_error_bound`` = ``max_error_bound / (max(mountain) - max_error_bound)``,
    a bound on ``max|approx - exact| / max(exact)``; ``refine`` the fine-grid factor used.
    """

    mountain: FloatArray
    error_bound: FloatArray
    max_error_bound: float
    relative_error_bound: float
    refine: int


def _kernel_of_offsets(offsets: list[FloatArray], alpha: float, p: int, q: int) -> FloatArray:
    mesh = np.meshgrid(*offsets, indexing="ij")
    d = np.zeros(mesh[0].shape)
    for m in mesh:
        d += m * m if p == 2 else np.abs(m)
    if p == 2:
        np.sqrt(d, out=d)
    return np.exp(-alpha * d**q)


def _wrapped_kernel(h: FloatArray, L: list[int], P: list[int], alpha: float, p: int, q: int) -> FloatArray:
    """The kernel on lattice offsets ``-(L_j-1) .. L_j-1``, stored at ``offset mod P_j`` (zero elsewhere).

    The kernel depends on ``|offset_j|`` only: it is evaluated on one orthant and gathered.
    """
    quadrant = _kernel_of_offsets([np.arange(Lj) * h[j] for j, Lj in enumerate(L)], alpha, p, q)
    idx, keep = [], []
    for Lj, Pj in zip(L, P, strict=True):
        k = np.arange(Pj)
        a = np.minimum(k, Pj - k)  # |offset| of residue k
        idx.append(np.minimum(a, Lj - 1))
        keep.append((a <= Lj - 1).astype(float))
    out = quadrant[np.ix_(*idx)]
    for j, kj in enumerate(keep):
        out *= kj.reshape((1,) * j + (-1,) + (1,) * (len(L) - j - 1))
    return out


def _cell_error_bound(
    h: FloatArray, extent: FloatArray, u_axes: list[NDArray[np.int64]], alpha: float, p: int, q: int
) -> FloatArray:
    """Bound on |K(x - N) - sum_c w_c K(g_c - N)| for a point x in the box ``[u, u + 1] * extent``.

    ``h`` is the spacing of the fine lattice on which ``x`` is interpolated (``extent = h`` for
    one fine cell, or a multiple for a block of cells: the bound then holds for every cell of
    the block). ``u_axes`` are the integer box offsets per axis, relative to the node N.
    Two bounds, the smaller is taken:

    - monotone: ``K`` decreases with ``d`` and the interpolant is a convex combination of
      corner values, so the error is at most ``K(d_min) - K(d_max)`` over the box;
    - second order (tensor-product linear interpolation of a C^2 function):
      ``(1/8) sum_j h_j^2 max |d^2 K / dx_j^2|``, with
      ``p=2, q=1``: ``|K_jj| <= e^{-alpha d}(alpha^2 + alpha/d)``;
      ``p=2, q=2``: ``|K_jj| <= e^{-alpha d^2}(2 alpha + 4 alpha^2 d^2)`` (at d_min and d_max);
      ``p=1, q=1``: ``|K_jj| = alpha^2 K`` inside every cell (the kinks of |dx_j| lie on cell faces
      because N is a lattice node); ``p=1, q=2`` uses the monotone bound only.
    """
    lo_list, hi_list = [], []
    for j, u in enumerate(u_axes):
        a, b = u * extent[j], (u + 1.0) * extent[j]
        lo_list.append(np.where((a <= 0) & (b >= 0), 0.0, np.minimum(np.abs(a), np.abs(b))))
        hi_list.append(np.maximum(np.abs(a), np.abs(b)))
    lo_m = np.meshgrid(*lo_list, indexing="ij")
    hi_m = np.meshgrid(*hi_list, indexing="ij")
    if p == 2:
        dmin = np.sqrt(sum(m * m for m in lo_m))
        dmax = np.sqrt(sum(m * m for m in hi_m))
    else:
        dmin = sum(lo_m)
        dmax = sum(hi_m)
    k_near = np.exp(-alpha * dmin**q)
    bound = k_near - np.exp(-alpha * dmax**q)
    h2 = float(np.sum(h**2)) / 8.0
    with np.errstate(divide="ignore"):
        if p == 2 and q == 1:
            second = h2 * k_near * (alpha**2 + alpha / dmin)
        elif p == 2 and q == 2:
            second = h2 * k_near * (2 * alpha + 4 * alpha**2 * dmax**2)
        elif p == 1 and q == 1:
            second = h2 * alpha**2 * k_near
        else:
            second = np.full_like(bound, np.inf)
    return np.asarray(np.minimum(bound, second))


def approx_mountain(
    points: ArrayLike,
    axes: Sequence[ArrayLike],
    alpha: float,
    *,
    p: int = 2,
    kernel: str = "distance",
    refine: int | None = None,
    tol: float = 1e-3,
    max_refine: int = 16,
    max_fine_nodes: int = 4_000_000,
) -> ApproxMountain:
    """Approximate mountain function on a uniform grid: linear binning + FFT convolution.

    The node grid (spacing ``H_j``) is refined ``refine`` times (spacing ``h_j = H_j / refine``,
    extended to cover every point); each point spreads unit mass onto the 2^s corners of its
    fine cell with multilinear (cloud-in-cell) weights; the mountain at the nodes is the
    convolution of that mass with the kernel sampled on the fine lattice (circular FFT of
    period >= 2 L_j - 1 per axis, which equals the linear convolution where it is read).

    Error bound. A point in a fine cell contributes ``sum_c w_c K(g_c - N)`` instead of
    ``K(x - N)``; :func:`_cell_error_bound` bounds that difference by cell offset. The bound
    at node N is the sum over points of their cell's bound, computed on node-spacing
    blocks (the per-block maximum of the cell bound, times the number of points in the
    block): one small convolution. It is rigorous, not an estimate; a term for the FFT's
    rounding is added. Being a worst case per point it ignores the cancellation between the
    convex (radial) and concave (tangential) directions of the kernel: measured errors are
    10-100x below it when the kernel's 1/e radius is about 2 node spacings (see
    docs/benchmarks.md), so ``refine=None`` (certify ``tol``) can pick a large factor there;
    ``refine=2..4`` is the fast setting without the certificate.

    Which paths are exact: :func:`grid_mountain` is exact (to rounding) for every norm and
    kernel; its separable GEMM contraction applies to ``p=1, exp(-alpha d)`` and
    ``p=2, exp(-alpha d^2)`` only, the others use blocked broadcasting. This function is
    approximate for all four, with the bound above.

    Parameters
    ----------
    axes
        s uniform axes (each >= 2 nodes). Non-uniform grids need the exact path.
    refine
        fine cells per node spacing (>= 1); None: the smallest value whose bound meets ``tol``
        (up to ``max_refine``).
    tol
        target for the relative error bound ``max|approx - exact| / max(exact)`` when
        ``refine`` is None.

    Returns
    -------
    :class:`ApproxMountain`.
    """
    import scipy.fft as sfft

    X = _as_points(points)
    A = _check_axes(axes, X.shape[1])
    alpha = _positive(alpha, "alpha")
    tol = _positive(tol, "tol")
    _check_norm(p, kernel)
    q = _kernel_exponent(kernel)
    if refine is not None and refine < 1:
        raise InputError(f"refine must be >= 1, got {refine}", field="refine")
    for j, a in enumerate(A):
        if not _is_uniform(a):
            raise InputError(f"approximate mode needs a uniform grid with >= 2 nodes; axis {j} is not", field="axes")
    s, n = X.shape[1], X.shape[0]
    H = np.array([a[1] - a[0] for a in A])
    a0 = np.array([a[0] for a in A])
    r = np.array([a.size for a in A])
    # node-spacing blocks: the block of a point, and points per block (for the bound)
    T = (X - a0) / H
    blk = np.floor(T).astype(int)
    b0 = np.minimum(blk.min(axis=0), 0)
    nb = np.maximum(blk.max(axis=0), r - 1) - b0 + 1
    bstr = np.array([int(np.prod(nb[j + 1 :])) for j in range(s)])
    block_counts = np.bincount((blk - b0) @ bstr, minlength=int(np.prod(nb))).reshape(tuple(nb)).astype(float)
    # a lower bound on max(exact M): the exact value at the node nearest the fullest block
    top = np.unravel_index(int(np.argmax(block_counts)), block_counts.shape)
    node = np.clip(np.array(top) + b0, 0, r - 1)
    diff = X - (a0 + node * H)
    dist = np.sqrt(np.einsum("ij,ij->i", diff, diff)) if p == 2 else np.abs(diff).sum(axis=1)
    m_low = float(np.exp(-alpha * dist**q).sum())

    Lb = [int(v) for v in nb]
    near = np.arange(-_NEAR, _NEAR)  # block offsets resolved cell by cell (around the node's corner)

    def bound_for(f: int) -> FloatArray:
        """Per-node error bound for refine factor f: fine cells near the node, blocks far from it."""
        h = H / f
        # far field: block offsets U, every point of the block bounded by the block's bound
        U = [np.arange(-Lb[j], Lb[j]) for j in range(s)]
        bb = _cell_error_bound(h, H, U, alpha, p, q)
        bb[np.ix_(*[np.isin(u, near) for u in U])] = 0.0
        P = [sfft.next_fast_len(2 * Lb[j] + 1, real=True) for j in range(s)]
        kb = np.zeros(P)
        kb[np.ix_(*[(-u) % P[j] for j, u in enumerate(U)])] = bb  # conv[t] uses offset t - B = -U
        conv = sfft.irfftn(sfft.rfftn(block_counts, P) * sfft.rfftn(kb, P), P)
        sel = tuple(np.arange(r[j]) - b0[j] for j in range(s))
        out = np.maximum(conv[np.ix_(*sel)], 0.0)
        # near field: points counted per fine cell inside their block
        c = np.clip(np.floor((T - blk) * f).astype(int), 0, f - 1)
        key = ((blk - b0) @ bstr) * f**s + c @ np.array([f ** (s - 1 - j) for j in range(s)])
        fine = np.bincount(key, minlength=int(np.prod(nb)) * f**s).reshape(tuple(nb) + (f,) * s).astype(float)
        u_in = np.arange(f)
        padded = np.pad(np.zeros(tuple(nb)), [(_NEAR, _NEAR)] * s)  # shape nb + 2 NEAR; index of block B is B + NEAR
        for Uc in np.ndindex(*(2 * _NEAR,) * s):
            Uv = np.array(Uc) - _NEAR
            bu = _cell_error_bound(h, h, [Uv[j] * f + u_in for j in range(s)], alpha, p, q)
            G = np.tensordot(fine, bu, axes=s)  # (nb...): sum over cells of block B
            padded[...] = 0.0
            padded[tuple(slice(_NEAR, _NEAR + nb[j]) for j in range(s))] = G
            # node i needs block B = i - b0 + U, at padded index i - b0 + U + NEAR
            out += padded[np.ix_(*[np.arange(r[j]) - b0[j] + Uv[j] + _NEAR for j in range(s)])]
        return out

    if refine is None:
        # the largest factor whose fine grid stays within max_fine_nodes
        max_refine = max(1, min(max_refine, int((max_fine_nodes / float(np.prod(nb + 1))) ** (1.0 / s))))
        f = 1
        while True:
            B = bound_for(f)
            if float(B.max()) <= tol * m_low or f >= max_refine:
                break
            # the bound falls like h^2 away from the nodes: jump to the predicted factor
            f = min(max_refine, max(f + 1, math.ceil(f * math.sqrt(float(B.max()) / (tol * m_low)))))
    else:
        f = int(refine)
        B = bound_for(f)

    h = H / f
    t0 = np.minimum(0, np.floor((X.min(axis=0) - a0) / h).astype(int))
    t1 = np.maximum((r - 1) * f, np.ceil((X.max(axis=0) - a0) / h).astype(int))
    L = [int(v) for v in (t1 - t0 + 1)]
    if int(np.prod(L)) > max_fine_nodes:
        raise InputError(
            f"approximate mode would need a {'x'.join(map(str, L))} fine grid (> {max_fine_nodes} nodes); "
            "use fewer nodes, a smaller refine, or the exact mode",
            field="refine",
        )
    t = (X - (a0 + t0 * h)) / h
    cell = np.clip(np.floor(t).astype(int), 0, np.array(L) - 2)
    frac = t - cell
    strides = np.array([int(np.prod(L[j + 1 :])) for j in range(s)])
    base = cell @ strides
    mass = np.zeros(int(np.prod(L)))
    wts = (1.0 - frac, frac)
    for corner in np.ndindex(*(2,) * s):
        w = wts[corner[0]][:, 0].copy()
        for j in range(1, s):
            w *= wts[corner[j]][:, j]
        mass += np.bincount(base + int(np.dot(corner, strides)), weights=w, minlength=mass.size)
    mass = mass.reshape(L)
    # Circular convolution of period P_j >= 2 L_j - 1 equals the linear one on [0, L_j):
    # every offset t - u (t, u in [0, L_j)) maps to a distinct residue mod P_j.
    P = [sfft.next_fast_len(2 * Lj - 1, real=True) for Lj in L]
    K = _wrapped_kernel(h, L, P, alpha, p, q)
    conv = sfft.irfftn(sfft.rfftn(mass, P) * sfft.rfftn(K), P)
    sel = tuple(np.arange(r[j]) * f - t0[j] for j in range(s))
    M = np.maximum(conv[np.ix_(*sel)], 0.0)
    # FFT rounding: ~ eps * log2(size) * (sum of inputs) * max kernel, with a safety factor of 10
    B = B + 2 * 10.0 * np.finfo(float).eps * math.log2(max(2, int(np.prod(P)))) * n
    max_b = float(B.max())
    denom = max(m_low, float(M.max()) - max_b)
    rel = max_b / denom if denom > 0 else math.inf
    return ApproxMountain(M, B, max_b, rel, f)


# ----------------------------------------------------------------------------- parameter rule


@dataclass(frozen=True)
class ScaleParameters:
    """alpha, beta, delta from the data's scale (see :func:`suggest_parameters`)."""

    alpha: float
    beta: float
    delta: float
    radius: float
    background: float


def _kernel_integral(alpha: float, s: int, p: int, q: int) -> float:
    """``int_{R^s} exp(-alpha ||x||_p^q) dx`` in closed form."""
    if p == 2:
        surface = 2.0 * math.pi ** (s / 2) / math.gamma(s / 2)  # area of the unit (s-1)-sphere
        # int_0^inf exp(-alpha r^q) r^(s-1) dr = Gamma(s/q) / (q alpha^(s/q))
        return surface * math.gamma(s / q) / (q * alpha ** (s / q))
    # p = 1: the cross-polytope ||x||_1 <= r has volume (2r)^s / s!
    return (2.0**s / math.gamma(s)) * math.gamma(s / q) / (q * alpha ** (s / q))


def suggest_parameters(
    points: ArrayLike,
    *,
    bandwidth_factor: float = 1.0,
    p: int = 2,
    kernel: str = "distance",
    squash: float | None = None,
    background_factor: float = 2.0,
) -> ScaleParameters:
    """A documented rule for alpha, beta, delta from the data's scale.

    - bandwidth: Scott's rule ``h = bandwidth_factor * mean_j(std_j) * n^(-1/(s+4))``;
    - ``alpha``: the kernel ``exp(-alpha d^q)``, seen as a density, gets the per-axis standard
      deviation h: ``alpha = sqrt(s+1)/h`` (p=2, paper's kernel ``exp(-alpha d)``, whose per-axis
      variance is ``(s+1)/alpha^2``), ``sqrt(2)/h`` (p=1: a Laplace density per axis),
      ``1/(2 h^2)`` (squared kernel: a Gaussian of std h; used for p=1 too, as an approximation);
      ``radius = 1 / alpha^(1/q)`` is where a point's kernel falls to 1/e;
    - ``beta = alpha / squash^q``: the destruction reaches ``squash`` times farther, so the
      next centre is not on the shoulder of the last one. Default ``squash``: 1.5 for the
      squared kernel (Chiu's ``rb = 1.5 ra``); 3 for the paper's kernel, whose cusp at d = 0
      removes too little of a blob's (rounded) mountain at 1.5 (measured on seeded blobs:
      split blobs at 1.5, none at 3);
    - ``delta``: a peak must stand ``background_factor`` times above the mountain that the
      same n points would raise if spread uniformly over the bounding box,
      ``M_bg = n * int K / vol(box)`` (closed-form kernel integral); so
      ``delta = M*_1 / (background_factor * M_bg)``. That needs M*_1, so
      :meth:`MountainClustering.fit` resolves it (``delta="auto"``); here ``background`` is
      ``M_bg`` and ``delta`` the value for the largest possible ``M*_1 = n``.
    """
    P = _as_points(points)
    _check_norm(p, kernel)
    q = _kernel_exponent(kernel)
    n, s = P.shape
    std = P.std(axis=0)
    if not (std > 0).any():
        raise DegenerateError("cluster scale", "all points coincide")
    h = _positive(bandwidth_factor, "bandwidth_factor") * float(std[std > 0].mean()) * n ** (-1.0 / (s + 4))
    if q == 2:
        alpha = 1.0 / (2.0 * h * h)
    else:
        alpha = (math.sqrt(s + 1.0) if p == 2 else math.sqrt(2.0)) / h
    squash = (1.5 if q == 2 else 3.0) if squash is None else _positive(squash, "squash")
    beta = alpha / squash**q
    radius = alpha ** (-1.0 / q)
    span = P.max(axis=0) - P.min(axis=0)
    volume = float(np.prod(np.where(span > 0, span, radius)))
    background = n * _kernel_integral(alpha, s, p, q) / volume
    delta = n / (_positive(background_factor, "background_factor") * background)
    return ScaleParameters(alpha, beta, max(delta, 1.0), radius, background)


# ----------------------------------------------------------------------------- the mountain method


def _pick(values: FloatArray, tie_rtol: float) -> int:
    top = float(values.max())
    return int(np.flatnonzero(values >= top - tie_rtol * abs(top))[0])


class MountainClustering:
    """The mountain method of Yager & Filev (1994), scikit-learn style.

    Parameters
    ----------
    n_nodes
        nodes per axis r (or (r_1, ..., r_s)) of the uniform grid over the bounding box
        (or ``bounds``); ignored when ``axes`` or ``candidates`` is given.
    bounds
        (s, 2) ``(lo, hi)`` rows, or None for the data's bounding box.
    axes
        explicit (possibly non-uniform) node coordinates per axis.
    candidates
        (m, s) arbitrary candidate centres instead of a grid.
    alpha, beta
        kernel rates (> 0) of the mountain and of the destruction; None: :func:`suggest_parameters`.
    delta
        stop when ``M*_1 / M*_k > delta``; None: no ratio test; ``"auto"``: the background rule
        of :func:`suggest_parameters`.
    max_centers
        at most this many centres.
    p, kernel
        distance ``||.||_p`` (1 or 2) and whether the exponent is the distance (paper) or its square.
    mode
        "exact" or "approx" (uniform grids only; FFT convolution, see :func:`approx_mountain`).
    refine, approx_tol
        fine-grid factor of the approximate mode (None: the smallest whose error bound,
        relative to max M_1, is at most ``approx_tol``).
    tie_rtol
        relative tolerance for ties (the lowest flat node index wins).

    Attributes
    ----------
    cluster_centers_ : (k, s) centres, in selection order.
    peaks_ : (k,) ``M*_1, M*_2, ...`` (the value of each centre's mountain when it was selected).
    center_indices_ : (k,) flat node indices of the centres.
    nodes_ : (m, s) candidate nodes; ``grid_axes_`` list of axes, or None for a candidate set.
    mountains_ : list of k arrays, the mountain before each destruction step
        (grid shape (r_1, ..., r_s), or (m,) for a candidate set).
    alpha_, beta_, delta_ : the values used.
    error_bound_ : bound on max |M_1 - exact M_1| (0.0 in exact mode);
        ``relative_error_bound_`` the same relative to max M_1.
    stop_reason_ : "delta", "max_centers" or "exhausted".
    """

    def __init__(
        self,
        n_nodes: int | Sequence[int] = 10,
        *,
        bounds: ArrayLike | None = None,
        axes: Sequence[ArrayLike] | None = None,
        candidates: ArrayLike | None = None,
        alpha: float | None = None,
        beta: float | None = None,
        delta: float | str | None = "auto",
        max_centers: int = 10,
        p: int = 2,
        kernel: str = "distance",
        mode: str = "exact",
        refine: int | None = None,
        approx_tol: float = 1e-3,
        tie_rtol: float = 1e-12,
    ) -> None:
        self.n_nodes = n_nodes
        self.bounds = bounds
        self.axes = axes
        self.candidates = candidates
        self.alpha = alpha
        self.beta = beta
        self.delta = delta
        self.max_centers = max_centers
        self.p = p
        self.kernel = kernel
        self.mode = mode
        self.refine = refine
        self.approx_tol = approx_tol
        self.tie_rtol = tie_rtol

    def fit(self, X: ArrayLike, y: object = None) -> MountainClustering:
        """Find the centres of ``X`` (n, s). Returns self."""
        P = _as_points(X)
        s = P.shape[1]
        _check_norm(self.p, self.kernel)
        if self.mode not in ("exact", "approx"):
            raise InputError(f"mode must be 'exact' or 'approx', got {self.mode!r}", field="mode")
        if int(self.max_centers) < 1:
            raise InputError(f"max_centers must be >= 1, got {self.max_centers}", field="max_centers")
        q = _kernel_exponent(self.kernel)
        rule = None
        if self.alpha is None or self.beta is None or self.delta == "auto":
            rule = suggest_parameters(P, p=self.p, kernel=self.kernel)
        alpha = _positive(rule.alpha if self.alpha is None else self.alpha, "alpha")  # type: ignore[union-attr]
        beta = _positive(rule.beta if self.beta is None else self.beta, "beta")  # type: ignore[union-attr]

        if self.candidates is not None:
            nodes = _as_points(self.candidates, "candidates")
            if nodes.shape[1] != s:
                raise InputError(f"candidates have {nodes.shape[1]} coordinates, points {s}", field="candidates")
            axes = None
            shape: tuple[int, ...] = (nodes.shape[0],)
        else:
            axes = (
                _check_axes(self.axes, s) if self.axes is not None else grid_axes(P, self.n_nodes, bounds=self.bounds)
            )
            nodes = grid_nodes(axes)
            shape = tuple(a.size for a in axes)

        self.error_bound_ = 0.0
        self.relative_error_bound_ = 0.0
        if self.mode == "approx":
            if axes is None:
                raise InputError("approximate mode needs a uniform grid, not a candidate set", field="mode")
            res = approx_mountain(
                P, axes, alpha, p=self.p, kernel=self.kernel, refine=self.refine, tol=float(self.approx_tol)
            )
            M = res.mountain.ravel()
            self.error_bound_ = res.max_error_bound
            self.relative_error_bound_ = res.relative_error_bound
        elif axes is not None:
            M = grid_mountain(P, axes, alpha, p=self.p, kernel=self.kernel).ravel()
        else:
            M = kernel_sums(P, nodes, alpha, p=self.p, kernel=self.kernel)

        if self.delta is None:
            delta = math.inf
        elif self.delta == "auto":
            delta = max(1.0, float(M.max()) / (2.0 * rule.background))  # type: ignore[union-attr]
        else:
            delta = _positive(float(self.delta), "delta")

        centers: list[FloatArray] = []
        peaks: list[float] = []
        idxs: list[int] = []
        mountains: list[FloatArray] = []
        self.stop_reason_ = "max_centers"
        while len(centers) < int(self.max_centers):
            i = _pick(M, self.tie_rtol)
            peak = float(M[i])
            if peak <= 0.0:
                self.stop_reason_ = "exhausted"
                break
            if peaks and peaks[0] / peak > delta:
                self.stop_reason_ = "delta"
                break
            centers.append(nodes[i].copy())
            peaks.append(peak)
            idxs.append(i)
            mountains.append(M.reshape(shape).copy())
            # destruction, [YF94] eq. (2)
            M = np.maximum(M - peak * _node_kernel(nodes, nodes[i], beta, self.p, q), 0.0)

        self.cluster_centers_ = np.array(centers).reshape(-1, s)
        self.peaks_ = np.array(peaks)
        self.center_indices_ = np.array(idxs, dtype=int)
        self.nodes_ = nodes
        self.grid_axes_ = axes
        self.mountains_ = mountains
        self.residual_mountain_ = M.reshape(shape)
        self.alpha_, self.beta_, self.delta_ = alpha, beta, delta
        self.n_features_in_ = s
        return self

    def predict(self, X: ArrayLike) -> NDArray[np.int64]:
        """Index of the nearest centre (p-norm) for each row of ``X`` (n, s)."""
        P = _as_points(X)
        D = _pairwise(P, self.cluster_centers_, self.p)
        return np.argmin(D, axis=1)

    def fit_predict(self, X: ArrayLike, y: object = None) -> NDArray[np.int64]:
        return self.fit(X).predict(X)


def _node_kernel(nodes: FloatArray, center: FloatArray, rate: float, p: int, q: int) -> FloatArray:
    diff = nodes - center
    d = np.sqrt(np.einsum("ij,ij->i", diff, diff)) if p == 2 else np.abs(diff).sum(axis=1)
    return np.exp(-rate * d**q)


def _pairwise(X: FloatArray, C: FloatArray, p: int) -> FloatArray:
    """(n, c) p-norm distances by direct differences (c is small)."""
    diff = X[:, None, :] - C[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff)) if p == 2 else np.abs(diff).sum(axis=2)


# ----------------------------------------------------------------------------- subtractive clustering


class SubtractiveClustering:
    """Chiu's subtractive clustering (1994): the data points are the candidate centres.

    Coordinates are scaled to the unit hypercube of the data's bounding box (as in [Chiu94])
    when ``normalize`` is True; ``ra`` is then a fraction of each axis' range.

    - potential ``P_i = sum_j exp(-a ||x_i - x_j||^2)``, ``a = 4 / ra^2``;
    - revision ``P_i <- P_i - P*_k exp(-b ||x_i - x*_k||^2)``, ``b = 4 / rb^2``, ``rb = squash * ra``;
    - the highest remaining potential ``P*_k`` is accepted if ``P*_k > accept_ratio P*_1``,
      ends the search if ``P*_k < reject_ratio P*_1``; in between it is accepted when
      ``d_min / ra + P*_k / P*_1 >= 1`` (``d_min``: distance to the nearest accepted centre),
      else its potential is set to 0 and the next highest is tried.

    Ties: lowest data index among values within ``tie_rtol`` of the maximum.

    Attributes
    ----------
    cluster_centers_ (k, s), center_indices_ (k,) data indices, potentials_ (k,) ``P*_k``,
    potential_ (n,) the initial potential.
    """

    def __init__(
        self,
        ra: float = 0.5,
        *,
        squash: float = 1.5,
        accept_ratio: float = 0.5,
        reject_ratio: float = 0.15,
        max_centers: int = 50,
        normalize: bool = True,
        tie_rtol: float = 1e-12,
    ) -> None:
        self.ra = ra
        self.squash = squash
        self.accept_ratio = accept_ratio
        self.reject_ratio = reject_ratio
        self.max_centers = max_centers
        self.normalize = normalize
        self.tie_rtol = tie_rtol

    def fit(self, X: ArrayLike, y: object = None) -> SubtractiveClustering:
        P = _as_points(X)
        ra = _positive(self.ra, "ra")
        rb = ra * _positive(self.squash, "squash")
        if not 0 <= self.reject_ratio <= self.accept_ratio <= 1:
            raise InputError(
                f"need 0 <= reject_ratio <= accept_ratio <= 1, got {self.reject_ratio}, {self.accept_ratio}",
                field="accept_ratio",
            )
        lo = P.min(axis=0)
        span = P.max(axis=0) - lo
        scale = np.where(span > 0, span, 1.0) if self.normalize else np.ones(P.shape[1])
        Z = (P - lo) / scale
        a, b = 4.0 / ra**2, 4.0 / rb**2
        pot = kernel_sums(Z, Z, a, p=2, kernel="squared")
        self.potential_ = pot.copy()
        first = None
        idx: list[int] = []
        peaks: list[float] = []
        while len(idx) < int(self.max_centers):
            i = _pick(pot, self.tie_rtol)
            pk = float(pot[i])
            if pk <= 0:
                break
            if first is None:
                first = pk
            if pk > self.accept_ratio * first:
                ok = True
            elif pk < self.reject_ratio * first:
                break
            else:
                dmin = float(np.sqrt(((Z[idx] - Z[i]) ** 2).sum(axis=1)).min()) if idx else math.inf
                ok = dmin / ra + pk / first >= 1.0
            if not ok:
                pot[i] = 0.0
                continue
            idx.append(i)
            peaks.append(pk)
            diff = Z - Z[i]
            pot = pot - pk * np.exp(-b * np.einsum("ij,ij->i", diff, diff))
            pot[i] = 0.0
        self.center_indices_ = np.array(idx, dtype=int)
        self.cluster_centers_ = P[self.center_indices_].reshape(-1, P.shape[1])
        self.potentials_ = np.array(peaks)
        self.n_features_in_ = P.shape[1]
        return self

    def predict(self, X: ArrayLike) -> NDArray[np.int64]:
        return np.argmin(_pairwise(_as_points(X), self.cluster_centers_, 2), axis=1)


# ----------------------------------------------------------------------------- fuzzy c-means


def _sqdist(X: FloatArray, V: FloatArray) -> FloatArray:
    diff = X[:, None, :] - V[None, :, :]
    return np.einsum("ijk,ijk->ij", diff, diff)


def fcm_memberships(X: ArrayLike, centers: ArrayLike, m: float = 2.0) -> FloatArray:
    """FCM memberships [Bez81]: ``u_ik = 1 / sum_j (d_ik / d_jk)^(2/(m-1))``, (n, c), rows sum to 1.

    A point on one or more centres belongs to them in equal shares (the limit of the formula).
    """
    P = _as_points(X)
    V = _as_points(centers, "centers")
    D2 = _sqdist(P, V)
    zero = D2 <= 0.0
    hit = zero.any(axis=1)
    # (d_ik^2 / min_j d_jk^2)^(-1/(m-1)): the row scale cancels and nothing overflows
    dmin = np.where(hit, 1.0, D2.min(axis=1))
    with np.errstate(divide="ignore"):
        W = (D2 / dmin[:, None]) ** (-1.0 / (m - 1.0))
    W[hit] = zero[hit].astype(float)
    return W / W.sum(axis=1, keepdims=True)


def fcm_objective(X: ArrayLike, centers: ArrayLike, U: ArrayLike, m: float = 2.0) -> float:
    """``J_m = sum_k sum_i u_ik^m ||x_k - v_i||^2`` [Bez81]."""
    P = _as_points(X)
    V = _as_points(centers, "centers")
    return float((np.asarray(U, dtype=float) ** m * _sqdist(P, V)).sum())


class FuzzyCMeans:
    """Fuzzy C-Means (Bezdek), alternating optimisation of J_m, vectorised.

    Parameters
    ----------
    n_clusters
        c (ignored when ``init`` is an array, whose rows are the initial centres).
    m
        fuzzifier > 1.
    init
        "random" (seeded random memberships) or a (c, s) array of centres, e.g. the
        mountain centres ``MountainClustering(...).fit(X).cluster_centers_``.
    tol
        stop when the largest membership change is below ``tol``.

    Attributes
    ----------
    cluster_centers_ (c, s), memberships_ (n, c), objective_ (J_m history, one per iteration,
    non-increasing), n_iter_.
    """

    def __init__(
        self,
        n_clusters: int = 2,
        *,
        m: float = 2.0,
        init: str | ArrayLike = "random",
        max_iter: int = 300,
        tol: float = 1e-6,
        seed: int = 0,
    ) -> None:
        self.n_clusters = n_clusters
        self.m = m
        self.init = init
        self.max_iter = max_iter
        self.tol = tol
        self.seed = seed

    def fit(self, X: ArrayLike, y: object = None) -> FuzzyCMeans:
        P = _as_points(X)
        m = float(self.m)
        if not (math.isfinite(m) and m > 1):
            raise InputError(f"fuzzifier m must be > 1, got {self.m}", field="m")
        if isinstance(self.init, str):
            if self.init != "random":
                raise InputError(f"init must be 'random' or an array of centres, got {self.init!r}", field="init")
            c = int(self.n_clusters)
            if not 1 <= c <= P.shape[0]:
                raise InputError(f"n_clusters must be in 1..{P.shape[0]}, got {c}", field="n_clusters")
            U = np.random.default_rng(self.seed).random((P.shape[0], c))
            U /= U.sum(axis=1, keepdims=True)
            V = self._centers(P, U, m)
        else:
            V = _as_points(self.init, "init")
            if V.shape[1] != P.shape[1]:
                raise InputError(f"init centres have {V.shape[1]} coordinates, points {P.shape[1]}", field="init")
            U = np.full((P.shape[0], V.shape[0]), np.inf)  # no memberships yet: never "converged" at once
        history = []
        for _ in range(int(self.max_iter)):
            U_new = fcm_memberships(P, V, m)
            V = self._centers(P, U_new, m)
            history.append(fcm_objective(P, V, U_new, m))
            with np.errstate(invalid="ignore"):
                change = float(np.abs(U_new - U).max())
            U = U_new
            if change < self.tol:
                break
        self.cluster_centers_ = V
        self.memberships_ = U
        self.objective_ = np.array(history)
        self.n_iter_ = len(history)
        self.n_features_in_ = P.shape[1]
        return self

    @staticmethod
    def _centers(P: FloatArray, U: FloatArray, m: float) -> FloatArray:
        Um = U**m
        den = Um.sum(axis=0)
        if (den <= 0).any():
            raise DegenerateError("a fuzzy cluster centre", "no point has membership in it")
        return (Um.T @ P) / den[:, None]

    def predict(self, X: ArrayLike) -> NDArray[np.int64]:
        return np.argmax(fcm_memberships(X, self.cluster_centers_, self.m), axis=1)


# ----------------------------------------------------------------------------- point clouds -> object centres


@dataclass(frozen=True)
class ObjectCenters:
    """Object centres found in a point cloud.

    ``centers_m`` (k, 3) in the frame of the points; ``labels`` (n,) index of each point's centre
    (largest FCM membership); ``peaks`` (k,) mountain heights M*_1, M*_2, ... (a point count scale);
    ``mountain_centers_m`` (k, 3) the grid nodes the mountain method chose (before FCM);
    ``mountain`` the fitted :class:`MountainClustering` (its ``mountains_``, for recording).
    """

    centers_m: FloatArray
    labels: NDArray[np.int64]
    peaks: FloatArray
    mountain_centers_m: FloatArray
    mountain: MountainClustering


def object_centers(
    points_m: ArrayLike,
    *,
    n_nodes: int = 16,
    max_centers: int = 20,
    refine_with_fcm: bool = True,
    bounds: ArrayLike | None = None,
) -> ObjectCenters:
    """Cluster a 3-D point cloud (n, 3), metres, into object centres (for landmarks and obstacles).

    The mountain method on an ``n_nodes``^3 grid over the cloud's bounding box (or ``bounds``),
    Gaussian kernel (``kernel="squared"``, parameters from :func:`suggest_parameters`, stop by the
    background rule), then Fuzzy C-Means started from the mountain centres to move them off the
    grid. Any s-D cloud works; the names assume 3-D.
    """
    P = _as_points(points_m)
    m = MountainClustering(n_nodes, bounds=bounds, kernel="squared", max_centers=max_centers).fit(P)
    C = m.cluster_centers_
    if refine_with_fcm and len(C):
        f = FuzzyCMeans(init=C).fit(P)
        centers, labels = f.cluster_centers_, np.argmax(f.memberships_, axis=1)
    else:
        centers, labels = C, m.predict(P)
    return ObjectCenters(centers, labels.astype(np.int64), m.peaks_, C, m)
