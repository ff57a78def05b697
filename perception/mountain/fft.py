"""Approximate mountain function on uniform grids: cloud-in-cell binning and FFT convolution.

``mode="approx"`` (uniform grids): linear (cloud-in-cell) binning of the
points onto a grid ``refine`` times finer than the node grid, then one FFT
convolution with the kernel. Its error bound is computed, per node, by a
second FFT convolution of the per-cell interpolation-error bound (see
:func:`approx_mountain`), and reported.

References
----------
[YF94] R. R. Yager, D. P. Filev, "Approximate clustering via the mountain
       method", IEEE Trans. Systems, Man, and Cybernetics 24(8):1279-1284, 1994.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.perception.mountain.checks import FloatArray, _as_points, _check_norm, _kernel_exponent, _positive
from calgraph.perception.mountain.grids import _check_axes, _is_uniform

__all__ = ["ApproxMountain", "approx_mountain"]

#: Node-spacing blocks on each side of a node whose error bound is resolved per fine cell.
_NEAR = 2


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
