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

from calgraph.perception.flow_range.derivatives import _Window
from calgraph.perception.flow_range.motion import PairMotion
from calgraph.perception.flow_range.result import fuse_inverse_range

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


def _windowed_solve(
    Ix: FloatArray,
    Iy: FloatArray,
    e: FloatArray,
    trans: tuple[FloatArray, FloatArray],
    flow_var: FloatArray | None,
    window: _Window,
    var_It: float,
    var_g: float,
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """Closed form (*) windowed: -W[N e] / W[N^2], its std and the aperture cosine^2.

    With ``flow_var`` None (a start value for the warped iterations) only
    relative weights ``1 / sqrt(W[N^2])`` are returned as std, and no cosine.
    """
    b0, b1 = trans
    N = Ix * b0 + Iy * b1
    with np.errstate(divide="ignore", invalid="ignore"):
        NN = N * N
        WNN = window.sum(NN)
        est = -window.sum(N * e) / WNN
        if flow_var is None:
            return est, 1.0 / np.sqrt(WNN), None
        var_r = var_It + flow_var * var_g
        std = np.sqrt(window.sum_sq(NN * var_r)) / WNN
        cos2 = WNN / window.sum((Ix * Ix + Iy * Iy) * (b0 * b0 + b1 * b1))
    return est, std, cos2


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
        Smoothed intensity and (col, row) gradients (H, W) of every frame by index.
    ref, pairs
        The reference frame and the pairs' motions.
    window, var_It, var_g
        Window sums and the noise variances of the temporal derivative and of one gradient component.
    with_noise
        True: std from the image noise and the aperture cosine^2 (the final
        estimate). False: relative weights only (a start value for the warped steps).

    Returns
    -------
    (H, W) fused inverse range (1/m), its std, and the best aperture cosine^2 over the pairs (zeros without noise).
    """
    h, w = pre[ref][0].shape
    s_ref, gx_ref, gy_ref = pre[ref]
    estimates, stds = [], []
    cos2_best = np.zeros((h, w), dtype=np.float32)
    for pair in pairs:
        s_k, gx_k, gy_k = pre[pair.k]
        Ix, Iy = 0.5 * (gx_ref + gx_k), 0.5 * (gy_ref + gy_k)
        a0, a1 = pair.rot
        b0, b1 = pair.trans
        e = (s_k - s_ref) + Ix * a0 + Iy * a1
        flow2 = a0 * a0 + a1 * a1 + 0.25 * (b0 * b0 + b1 * b1)  # rough |u|^2 (range ~2 m) for the noise term
        est, std, cos2 = _windowed_solve(Ix, Iy, e, pair.trans, flow2 if with_noise else None, window, var_It, var_g)
        estimates.append(est)
        stds.append(std)
        if cos2 is not None:
            cos2_best = np.fmax(cos2_best, np.nan_to_num(cos2))
    inv_range, inv_std = fuse_inverse_range(estimates, stds)
    return inv_range, inv_std, cos2_best
