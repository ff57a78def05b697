"""The closed form (*) of Raviv & Albus: ``1/rho = -(It + g . u_rot) / (g . u_trans_unit)``, per pixel or windowed.

Per pair (reference r, other k) the temporal derivative is ``S*I_k - S*I_r``
and the spatial gradient the average of the two frames' gradients (the
time-centred averaging of Horn & Schunck 1981). With ``window_sigma_px > 0``
the constraint is solved in a Gaussian window by least squares,
``1/rho = -W[N e] / W[N^2]`` with ``N = g . u_trans_unit``, ``e = It + g . u_rot``
(the range analogue of Lucas & Kanade 1981). Pairs are fused in inverse range.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.perception.flow_range._jit import kernel, prange
from calgraph.perception.flow_range.derivatives import _Window
from calgraph.perception.flow_range.motion import PairMotion
from calgraph.perception.flow_range.result import fuse_add, fuse_final, nan_to_num32

__all__ = ["inverse_range_from_derivatives", "closed_form_inverse_range"]

#: float64, or float32 for the images the estimator works on (image noise >> 1e-7)
FloatArray = NDArray[np.floating[Any]]


def inverse_range_from_derivatives(
    Ix: ArrayLike, Iy: ArrayLike, It: ArrayLike, rot_flow: ArrayLike, trans_flow_unit: ArrayLike
) -> FloatArray:
    """The closed form (*) per pixel: ``1/rho = -(It + g . u_rot) / (g . u_trans_unit)``, 1/m.

    ``Ix``, ``Iy`` (H, W) intensity per pixel (column and row direction),
    ``It`` (H, W) intensity per frame, flows (H, W, 2) from :func:`motion_field`.
    Pixels where ``g . u_trans_unit == 0`` get NaN (use :func:`range_from_flow`
    for masks and confidence).
    """
    Ix, Iy, It = (np.asarray(a, dtype=float) for a in (Ix, Iy, It))
    a = np.asarray(rot_flow, dtype=float)
    b = np.asarray(trans_flow_unit, dtype=float)
    num = It + Ix * a[..., 0] + Iy * a[..., 1]
    den = Ix * b[..., 0] + Iy * b[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = -num / den
    out[den == 0] = np.nan
    return out


@kernel
def _pair_products(
    s_ref: FloatArray,
    gx_ref: FloatArray,
    gy_ref: FloatArray,
    s_k: FloatArray,
    gx_k: FloatArray,
    gy_k: FloatArray,
    flow: FloatArray,
    var_It: np.float32,
    var_g: np.float32,
    out: FloatArray,
) -> None:
    """The per-pixel terms of the windowed closed form of one pair, float32, written into ``out``.

    ``out`` (2, H, W) gets ``N^2`` and ``N e``; (4, H, W) also ``N^2 var_r`` (the residual's noise
    variance ``var_It + |u|^2 var_g``, with a rough ``|u|^2`` for a range of ~2 m) and
    ``|g|^2 |u_trans_unit|^2`` (the aperture cosine's denominator). ``N = g . u_trans_unit``,
    ``e = It + g . u_rot``, ``g`` the average of the two frames' gradients, ``It = S*I_k - S*I_r``.
    """
    h, w = s_ref.shape
    noise = out.shape[0] == 4
    half, quarter = np.float32(0.5), np.float32(0.25)
    for i in prange(h):
        for j in range(w):
            Ix = half * (gx_ref[i, j] + gx_k[i, j])
            Iy = half * (gy_ref[i, j] + gy_k[i, j])
            a0, a1, b0, b1 = flow[0, i, j], flow[1, i, j], flow[2, i, j], flow[3, i, j]
            e = (s_k[i, j] - s_ref[i, j]) + Ix * a0 + Iy * a1
            N = Ix * b0 + Iy * b1
            NN = N * N
            out[0, i, j] = NN
            out[1, i, j] = N * e
            if noise:
                flow2 = a0 * a0 + a1 * a1 + quarter * (b0 * b0 + b1 * b1)
                out[2, i, j] = NN * (var_It + flow2 * var_g)
                out[3, i, j] = (Ix * Ix + Iy * Iy) * (b0 * b0 + b1 * b1)


@kernel
def _solve_and_fuse(sums: FloatArray, corr: np.float32) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Closed form ``-W[N e] / W[N^2]`` per pair from the window sums, fused over the pairs (float32).

    ``sums`` (P, 2 or 4, H, W): ``W[N^2]``, ``W[N e]`` and, with noise, ``W2[N^2 var_r]`` (not yet
    times ``corr``) and ``W[|g|^2 |u_trans_unit|^2]``. With noise the std is
    ``sqrt(corr W2[N^2 var_r]) / W[N^2]``; without, relative weights ``1 / sqrt(W[N^2])``. Returns the
    fused inverse range, its std, and the best aperture cosine^2 ``W[N^2] / W[|g|^2 |u|^2]`` (zeros without noise).
    """
    n_pairs, planes, h, w = sums.shape
    noise = planes == 4
    inv = np.empty((h, w), dtype=np.float32)
    inv_std = np.empty((h, w), dtype=np.float32)
    cos2_best = np.empty((h, w), dtype=np.float32)
    zero, one = np.float32(0.0), np.float32(1.0)
    for i in prange(h):
        for j in range(w):
            num, den, best = zero, zero, zero
            for p in range(n_pairs):
                WNN = sums[p, 0, i, j]
                est = -sums[p, 1, i, j] / WNN
                if noise:
                    std = np.sqrt(corr * sums[p, 2, i, j]) / WNN
                    best = max(best, nan_to_num32(WNN / sums[p, 3, i, j]))
                else:
                    std = one / np.sqrt(WNN)
                num, den = fuse_add(num, den, est, std, one)
            inv[i, j], inv_std[i, j] = fuse_final(num, den, one)
            cos2_best[i, j] = best
    return inv, inv_std, cos2_best


def closed_form_inverse_range(
    pre: Mapping[int, tuple[FloatArray, FloatArray, FloatArray]],
    ref: int,
    pairs: Sequence[PairMotion],
    window: _Window,
    var_It: float,
    var_g: float,
    *,
    with_noise: bool,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The closed form on the unwarped frames, fused over the pairs.

    Parameters
    ----------
    pre
        Smoothed intensity and (col, row) gradients (H, W) float32 of every frame by index.
    ref, pairs
        The reference frame and the pairs' motions.
    window, var_It, var_g
        Window sums and the noise variances of the temporal derivative and of one gradient component.
    with_noise
        True: std from the image noise and the aperture cosine^2 (the final
        estimate). False: relative weights only (a start value for the warped steps).

    Returns
    -------
    (H, W) fused inverse range (1/m), its std, and the best aperture cosine^2 over the pairs (zeros without
    noise), float32.
    """
    h, w = pre[ref][0].shape
    s_ref, gx_ref, gy_ref = pre[ref]
    planes = 4 if with_noise else 2
    terms = np.empty((planes, h, w), dtype=np.float32)
    sums = np.empty((len(pairs), planes, h, w), dtype=np.float32)
    for p, pair in enumerate(pairs):
        s_k, gx_k, gy_k = pre[pair.k]
        _pair_products(s_ref, gx_ref, gy_ref, s_k, gx_k, gy_k, pair.flow, np.float32(var_It), np.float32(var_g), terms)
        window.sum(terms[0], out=sums[p, 0])
        window.sum(terms[1], out=sums[p, 1])
        if with_noise:
            window.sum_sq(terms[2], out=sums[p, 2])
            window.sum(terms[3], out=sums[p, 3])
    return _solve_and_fuse(sums, np.float32(window.corr))
