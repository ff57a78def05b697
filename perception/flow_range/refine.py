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
from calgraph.perception.flow_range.derivatives import _Window
from calgraph.perception.flow_range.motion import PairMotion, _project_components
from calgraph.perception.flow_range.result import fuse_inverse_range

__all__ = ["Linearisation", "linearise", "warped_residual", "gauss_newton_step"]

#: float64, or float32 for the images the estimator works on (image noise >> 1e-7)
FloatArray = NDArray[np.floating[Any]]

#: Per pair: ``N = g_ref . u_trans_unit``, ``W[N^2]`` and the std of the correction, each (H, W).
Linearisation = tuple[FloatArray, FloatArray, FloatArray]


def linearise(
    gx_ref: FloatArray,
    gy_ref: FloatArray,
    pairs: Sequence[PairMotion],
    window: _Window,
    var_It: float,
    cos2_best: FloatArray,
) -> tuple[list[Linearisation], FloatArray]:
    """The fixed linearisation of every pair at the reference gradient, and the updated best aperture cosine^2."""
    lin: list[Linearisation] = []
    for pair in pairs:
        b0, b1 = pair.trans
        N = gx_ref * b0 + gy_ref * b1
        with np.errstate(divide="ignore", invalid="ignore"):
            NN = N * N
            WNN = window.sum(NN)
            lin.append((N, WNN, np.sqrt(window.sum_sq(NN * var_It)) / WNN))
            cos2 = WNN / window.sum((gx_ref * gx_ref + gy_ref * gy_ref) * (b0 * b0 + b1 * b1))
        cos2_best = np.fmax(cos2_best, np.nan_to_num(cos2))
    return lin, cos2_best


def warped_residual(
    s_k: FloatArray,
    s_ref: FloatArray,
    gx_ref: FloatArray,
    gy_ref: FloatArray,
    r: FloatArray,
    dc: FloatArray,
    T_k_ref: FloatArray,
    camera: CameraModel,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Frame k's smoothed intensity warped onto the reference at range ``r`` (H, W), minus the reference's.

    ``dc`` (3, H, W) unit rays of the reference camera, ``T_k_ref`` (4, 4) maps
    them into camera k. Returns the residual (0 where the warp leaves frame k) and the inside mask.
    """
    h, w = s_ref.shape
    R, t = T_k_ref[:3, :3], T_k_ref[:3, 3]
    X = [r * (R[i, 0] * dc[0] + R[i, 1] * dc[1] + R[i, 2] * dc[2]) + t[i] for i in range(3)]
    pc, pr = _project_components(camera, X[0], X[1], X[2])
    inside = np.isfinite(pc) & np.isfinite(pr) & (pc >= 0) & (pc <= w - 1) & (pr >= 0) & (pr <= h - 1)
    pc = np.where(inside, pc, 0.0)
    pr = np.where(inside, pr, 0.0)
    warped = cv2.remap(
        s_k,
        pc.astype(np.float32),
        pr.astype(np.float32),
        cv2.INTER_LANCZOS4,
        borderMode=cv2.BORDER_REPLICATE,
    )
    warped += gx_ref * (pc - np.rint(pc * 32.0) / 32.0) + gy_ref * (pr - np.rint(pr * 32.0) / 32.0)
    e = np.where(inside, warped - s_ref, 0.0)
    return e, inside


def gauss_newton_step(
    inv_range: FloatArray,
    q_lo: float,
    pre: Mapping[int, tuple[FloatArray, FloatArray, FloatArray]],
    ref: int,
    pairs: Sequence[PairMotion],
    lin: Sequence[Linearisation],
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
    good = np.isfinite(inv_range) & (inv_range > 0)
    fill = float(np.median(inv_range[good])) if good.any() else 1.0
    r = (1.0 / np.where(good, np.clip(inv_range, q_lo, None), fill)).astype(np.float32)  # current range
    q = 1.0 / r
    deltas, stds = [], []
    outside = np.ones((h, w), dtype=bool)
    for pair, (N, WNN, std) in zip(pairs, lin, strict=True):
        e, inside = warped_residual(pre[pair.k][0], s_ref, gx_ref, gy_ref, r, dc, pair.T_k_ref, camera)
        with np.errstate(divide="ignore", invalid="ignore"):
            est = -window.sum(N * e) / WNN
        deltas.append(np.where(inside, est, np.nan))
        stds.append(np.where(inside, std, np.nan))
        outside &= ~inside
    delta, inv_std = fuse_inverse_range(deltas, stds)
    return q + delta, inv_std, outside
