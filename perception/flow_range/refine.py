"""Warped Gauss-Newton refinement of the inverse range.

Each step warps every other frame onto the reference with the current range
and the exact finite motion, then solves the same closed form for the
correction. After warping the residual displacement is near zero, so the
reference gradient alone linearises the constraint and ``N = g_ref . u_trans_unit``
(hence ``W[N^2]`` and the noise std) is fixed across iterations. Warping is
OpenCV's Lanczos remap, which rounds positions to 1/32 px; the rounding
residual is added back to first order with the gradient (exact to
(1/64 px)^2), so the warp has no quantisation bias.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.geometry import CameraModel
from calgraph.perception.flow_range._jit import device, kernel, prange
from calgraph.perception.flow_range.derivatives import _Window
from calgraph.perception.flow_range.motion import PairMotion, _project_at, _projection, stacked_flows
from calgraph.perception.flow_range.result import fuse_add, fuse_final

__all__ = ["Linearisation", "linearise", "gauss_newton_step"]

#: float64, or float32 for the images the estimator works on (image noise >> 1e-7)
FloatArray = NDArray[np.floating[Any]]

#: Stacked over the pairs, each (P, H, W) float32: ``N = g_ref . u_trans_unit``, ``W[N^2]``, ``W2[N^2 var_It]``
#: (the correction's std is ``sqrt(corr W2[N^2 var_It]) / W[N^2]``) and ``W[|g|^2 |u_trans_unit|^2]`` (the
#: aperture cosine^2 is ``W[N^2] / W[|g|^2 |u|^2]``).
Linearisation = tuple[FloatArray, FloatArray, FloatArray, FloatArray]


@kernel
def _linearisation_terms(
    gx: FloatArray, gy: FloatArray, flows: FloatArray, var_It: np.float32, N: FloatArray, out: FloatArray
) -> None:
    """Per pair ``N = g . u_trans_unit`` into ``N`` (P, H, W) and ``N^2``, ``N^2 var_It`` and
    ``|g|^2 |u_trans_unit|^2`` into ``out`` (P, 3, H, W), float32; ``flows`` from :func:`~.motion.stacked_flows`."""
    h, w = gx.shape
    t0, t1 = flows.shape[1] - 2, flows.shape[1] - 1
    for i in prange(h):
        for j in range(w):
            g0, g1 = gx[i, j], gy[i, j]
            for p in range(flows.shape[0]):
                b0, b1 = flows[p, t0, i, j], flows[p, t1, i, j]
                Np = g0 * b0 + g1 * b1
                NN = Np * Np
                N[p, i, j] = Np
                out[p, 0, i, j] = NN
                out[p, 1, i, j] = NN * var_It
                out[p, 2, i, j] = (g0 * g0 + g1 * g1) * (b0 * b0 + b1 * b1)


def linearise(
    gx_ref: FloatArray, gy_ref: FloatArray, pairs: Sequence[PairMotion], window: _Window, var_It: float
) -> Linearisation:
    """The fixed linearisation of every pair at the reference gradient (``gx_ref``, ``gy_ref`` (H, W) float32)."""
    h, w = gx_ref.shape
    n = len(pairs)
    N, WNN, W2var, Wgu = (np.empty((n, h, w), dtype=np.float32) for _ in range(4))
    terms = np.empty((n, 3, h, w), dtype=np.float32)
    _linearisation_terms(gx_ref, gy_ref, stacked_flows(pairs), np.float32(var_It), N, terms)
    for p in range(n):
        window.sum(terms[p, 0], out=WNN[p])
        window.sum_sq(terms[p, 1], out=W2var[p])
        window.sum(terms[p, 2], out=Wgu[p])
    return N, WNN, W2var, Wgu


def fill_value(inv_range: FloatArray) -> np.float32:
    """The median of the finite positive values of ``inv_range`` (1 if none), float32.

    Only pixels that are not finite and positive take it, so it is 1 (unused) when every pixel is
    (the fine pyramid levels start from an upsampled range that is): the median is not computed then.
    """
    good = np.isfinite(inv_range) & (inv_range > 0)
    if good.all() or not good.any():
        return np.float32(1.0)
    return np.float32(np.median(inv_range[good]))


@device
def _start_inverse_range(x: np.float32, q_lo: np.float32, fill: np.float32) -> np.float32:
    """The inverse range a step starts from: ``max(x, q_lo)``, or ``fill`` where ``x`` is not finite and > 0."""
    y = max(x, q_lo)
    if not ((x > 0) & (x < np.inf)):
        y = fill
    return y


@device
def _rint(x: float) -> float:
    """``numpy.rint`` of a float64 (round half to even) by adding and subtracting 2^52, without a library call.

    For ``|x| < 2^52`` the sum lands where float64 spacing is 1, so the addition rounds ``x`` to an integer in the
    current (nearest, ties to even) mode and the subtraction is exact; larger values, inf and NaN are returned as
    they are (only the sign of a zero result may differ from ``numpy.rint``).
    """
    big = 4503599627370496.0  # 2^52
    y = (x - big) + big
    if x >= 0:
        y = (x + big) - big
    if not abs(x) < big:
        y = x
    return y


@device
def _landing(
    inv_range: FloatArray,
    q_lo: np.float32,
    fill: np.float32,
    dc: FloatArray,
    T: FloatArray,
    p: int,
    model: int,
    prm: FloatArray,
    i: int,
    j: int,
    h: int,
    w: int,
) -> tuple[float, float, bool]:
    """Pixel (col, row) of frame k where reference pixel (i, j) lands at the current range, and whether it is
    inside frame k (float64; ``T[p]`` (4, 4) maps reference-camera points into camera k: the stack and an
    index, as a view per pixel would cost a reference count).

    The range is ``1 / max(inv_range, q_lo)``, ``1 / fill`` where the inverse range is not finite and > 0.
    """
    r = np.float32(1.0) / _start_inverse_range(inv_range[i, j], q_lo, fill)
    d0, d1, d2 = dc[0, i, j], dc[1, i, j], dc[2, i, j]
    X0 = r * (T[p, 0, 0] * d0 + T[p, 0, 1] * d1 + T[p, 0, 2] * d2) + T[p, 0, 3]
    X1 = r * (T[p, 1, 0] * d0 + T[p, 1, 1] * d1 + T[p, 1, 2] * d2) + T[p, 1, 3]
    X2 = r * (T[p, 2, 0] * d0 + T[p, 2, 1] * d1 + T[p, 2, 2] * d2) + T[p, 2, 3]
    pc, pr = _project_at(model, prm, X0, X1, X2)
    inside = (pc >= 0) & (pc <= w - 1) & (pr >= 0) & (pr <= h - 1)  # False for NaN
    return pc, pr, inside


@kernel
def _warp_maps(
    inv_range: FloatArray,
    q_lo: np.float32,
    fill: np.float32,
    dc: FloatArray,
    T_k_ref: FloatArray,
    model: int,
    prm: FloatArray,
    gx: FloatArray,
    gy: FloatArray,
    maps: FloatArray,
    corr: NDArray[np.float64],
    inside: NDArray[np.bool_],
) -> None:
    """Where each reference pixel lands in every other frame k (``T_k_ref`` (P, 4, 4)) at the current range.

    Writes the OpenCV remap maps (col, row) into ``maps`` (P, 2, H, W) float32 (0 outside frame k), the
    inside-frame-k mask into ``inside`` (P, H, W) and into ``corr`` (P, H, W) float64 the first-order
    correction ``g_ref . (position - position rounded to 1/32 px)`` for OpenCV's rounding of the position.
    """
    h, w = inv_range.shape
    for i in prange(h):
        for j in range(w):
            for p in range(T_k_ref.shape[0]):
                pc, pr, ok = _landing(inv_range, q_lo, fill, dc, T_k_ref, p, model, prm, i, j, h, w)
                fx = pc - _rint(pc * 32.0) / 32.0
                fy = pr - _rint(pr * 32.0) / 32.0
                corr[p, i, j] = gx[i, j] * fx + gy[i, j] * fy
                inside[p, i, j] = ok
                if not ok:
                    pc, pr = 0.0, 0.0
                maps[p, 0, i, j] = pc
                maps[p, 1, i, j] = pr


@kernel
def _residual_terms(
    warped: FloatArray,
    s_ref: FloatArray,
    corr: NDArray[np.float64],
    inside: NDArray[np.bool_],
    N: FloatArray,
    out: FloatArray,
) -> None:
    """``N e`` into ``out`` (P, H, W) float32: ``e`` the warped frame (P, H, W) plus the rounding correction
    ``corr`` (from :func:`_warp_maps`) minus the reference, 0 outside frame k."""
    h, w = s_ref.shape
    zero = np.float32(0.0)
    for i in prange(h):
        for p in range(warped.shape[0]):
            for j in range(w):
                e = np.float32(warped[p, i, j] + corr[p, i, j]) - s_ref[i, j]
                if not inside[p, i, j]:
                    e = zero
                out[p, i, j] = N[p, i, j] * e


@kernel
def _step_and_fuse(
    inv_range: FloatArray,
    q_lo: np.float32,
    fill: np.float32,
    WNe: FloatArray,
    WNN: FloatArray,
    W2var: FloatArray,
    corr: np.float32,
    inside: NDArray[np.bool_],
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """The corrections ``-W[N e] / W[N^2]`` of the pairs (P, H, W) fused where inside their frame, added to the
    current inverse range; its std and the pixels outside every other frame.

    A correction's std is ``sqrt(corr W2[N^2 var_It]) / W[N^2]`` (``W2var`` the window sums ``W2[N^2 var_It]``).
    """
    n_pairs, h, w = WNe.shape
    q_new = np.empty((h, w), dtype=np.float32)
    inv_std = np.empty((h, w), dtype=np.float32)
    outside = np.empty((h, w), dtype=np.bool_)
    zero, one, nan = np.float32(0.0), np.float32(1.0), np.float32(np.nan)
    for i in prange(h):
        for j in range(w):
            r = one / _start_inverse_range(inv_range[i, j], q_lo, fill)
            num, den = zero, zero
            out = True
            for p in range(n_pairs):
                est = -WNe[p, i, j] / WNN[p, i, j]
                if not inside[p, i, j]:
                    est = nan
                std = np.sqrt(corr * W2var[p, i, j]) / WNN[p, i, j]
                num, den = fuse_add(num, den, est, std, one)
                out = out & (not inside[p, i, j])
            delta, s = fuse_final(num, den, one)
            q_new[i, j] = one / r + delta
            inv_std[i, j] = s
            outside[i, j] = out
    return q_new, inv_std, outside


def gauss_newton_step(
    inv_range: FloatArray,
    q_lo: float,
    pre: Mapping[int, tuple[FloatArray, FloatArray, FloatArray]],
    ref: int,
    pairs: Sequence[PairMotion],
    lin: Linearisation,
    dc: FloatArray,
    camera: CameraModel,
    window: _Window,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """One warped step: the new inverse range (H, W, 1/m), its std, and the pixels outside every other frame.

    Non-positive or non-finite inverse ranges are replaced by the median of the
    good ones (1 if none) and the inverse range is clipped at ``q_lo`` before warping.
    """
    s_ref, gx_ref, gy_ref = pre[ref]
    h, w = s_ref.shape
    inv_range = np.ascontiguousarray(inv_range, dtype=np.float32)
    fill = fill_value(inv_range)
    q_lo32 = np.float32(q_lo)
    model, prm = _projection(camera, (h, w))
    N, WNN, W2var, _ = lin
    n = len(pairs)
    maps = np.empty((n, 2, h, w), dtype=np.float32)
    T_k_ref = np.ascontiguousarray([pair.T_k_ref for pair in pairs], dtype=np.float64)
    corr = np.empty((n, h, w), dtype=np.float64)
    inside = np.empty((n, h, w), dtype=np.bool_)
    _warp_maps(inv_range, q_lo32, fill, dc, T_k_ref, model, prm, gx_ref, gy_ref, maps, corr, inside)
    warped = np.empty((n, h, w), dtype=np.float32)
    for p, pair in enumerate(pairs):
        cv2.remap(
            pre[pair.k][0], maps[p, 0], maps[p, 1], cv2.INTER_LANCZOS4, dst=warped[p], borderMode=cv2.BORDER_REPLICATE
        )
    Ne = np.empty((n, h, w), dtype=np.float32)
    _residual_terms(warped, s_ref, corr, inside, N, Ne)
    WNe = np.empty((n, h, w), dtype=np.float32)
    for p in range(n):
        window.sum(Ne[p], out=WNe[p])
    return _step_and_fuse(inv_range, q_lo32, fill, WNe, WNN, W2var, np.float32(window.corr), inside)
