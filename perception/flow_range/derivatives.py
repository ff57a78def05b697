"""Image derivatives and noise: Gaussian smoothing and gradients, window sums, the image-noise estimate.

Each frame is smoothed with a Gaussian (``smoothing_sigma_px``); the spatial
gradient is its derivative-of-Gaussian. Window sums (``window_sigma_px``) are
the Gaussian-weighted neighbourhood sums of the least-squares form of the
constraint. Separable filters run in OpenCV (float32).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from functools import cache
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.perception.flow_range._jit import kernel, prange

__all__ = ["estimate_noise_sigma"]

#: float64, or float32 for the images the estimator works on (image noise >> 1e-7)
FloatArray = NDArray[np.floating[Any]]


@kernel
def _noise_rows(f: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per row: the sum of ``|[[1, -2, 1], [-2, 4, -2], [1, -2, 1]] * f|`` over the interior, min and max of ``f``."""
    h, w = f.shape
    acc = np.empty(h, dtype=np.float64)
    lo = np.empty(h, dtype=np.float64)
    hi = np.empty(h, dtype=np.float64)
    for i in prange(h):
        lo[i] = f[i, 0]
        hi[i] = f[i, 0]
        for j in range(w):
            lo[i] = min(lo[i], f[i, j])
            hi[i] = max(hi[i], f[i, j])
        s = 0.0
        if 0 < i < h - 1:
            for j in range(1, w - 1):
                a, b, c = f[i - 1, j - 1], f[i - 1, j], f[i - 1, j + 1]
                d, e, g = f[i, j - 1], f[i, j], f[i, j + 1]
                p, q, r = f[i + 1, j - 1], f[i + 1, j], f[i + 1, j + 1]
                s += abs((a + c + p + r) - 2.0 * (b + d + g + q) + 4.0 * e)
        acc[i] = s
    return acc, lo, hi


def estimate_noise_sigma(frame: ArrayLike) -> float:
    """Standard deviation of additive white image noise (Immerkaer 1996, eq. 8), intensity units.

    Smooth texture leaks into the estimate a little (it is an upper bound for
    textured images); the result is floored at ``1e-6`` times the intensity range.
    """
    f = np.ascontiguousarray(frame, dtype=np.float64)
    if f.ndim != 2 or min(f.shape) < 3:
        raise InputError(f"frame must be (H, W) with H, W >= 3, got shape {f.shape}", field="frame")
    acc, lo, hi = _noise_rows(f)
    h, w = f.shape
    sigma = math.sqrt(math.pi / 2.0) * float(np.sum(acc)) / (6.0 * (w - 2) * (h - 2))
    span = float(hi.max() - lo.min()) or 1.0
    return max(sigma, 1e-6 * span)


@dataclass(frozen=True)
class _Kernels:
    """1-D taps (correlation) of the smoothing Gaussian and of its derivative, and their noise gains."""

    smooth: FloatArray
    deriv: FloatArray
    gain_smooth: float  # sum of squared 2-D taps of the smoothing filter
    gain_deriv: float  # sum of squared 2-D taps of the derivative filter (x or y)
    radius: int


@cache
def _kernels(smoothing_sigma_px: float) -> _Kernels:
    if smoothing_sigma_px > 0:
        radius = int(math.ceil(3.0 * smoothing_sigma_px))
        x = np.arange(-radius, radius + 1, dtype=float)
        g = np.exp(-0.5 * (x / smoothing_sigma_px) ** 2)
        g /= g.sum()
        dg = x * g / np.sum(x * x * g)  # exact on linear ramps: sum_j dg_j * j = 1
    else:
        radius = 1
        g = np.array([0.0, 1.0, 0.0])
        dg = np.array([-0.5, 0.0, 0.5])
    gs = float(np.sum(g**2))
    return _Kernels(g.astype(np.float32), dg.astype(np.float32), gs * gs, float(np.sum(dg**2)) * gs, radius)


def _filter(img: FloatArray, kx: FloatArray, ky: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """Separable correlation with replicated borders (OpenCV), float32; written into ``out`` if given."""
    if out is None:
        return cv2.sepFilter2D(img, cv2.CV_32F, kx, ky, borderType=cv2.BORDER_REPLICATE)
    cv2.sepFilter2D(img, cv2.CV_32F, kx, ky, dst=out, borderType=cv2.BORDER_REPLICATE)
    return out


def _smooth_and_gradient(frame: FloatArray, k: _Kernels) -> tuple[FloatArray, FloatArray, FloatArray]:
    s = _filter(frame, k.smooth, k.smooth)
    gx = _filter(frame, k.deriv, k.smooth)
    gy = _filter(frame, k.smooth, k.deriv)
    return s, gx, gy


def _copy(x: FloatArray, out: FloatArray) -> FloatArray:
    np.copyto(out, x)
    return out


@dataclass(frozen=True)
class _Window:
    """Gaussian-weighted window sums ``W[x]`` and ``W2[x]`` (identity when ``window_sigma_px`` is 0).

    ``sum_sq`` is ``sum_j w_j^2 x_j``; ``corr`` inflates it for the residuals' noise correlation.
    """

    taps: FloatArray | None = None
    taps_sq: FloatArray | None = None
    corr: float = 1.0

    @staticmethod
    def make(window_sigma_px: float, ker: _Kernels) -> _Window:
        """The window for ``window_sigma_px`` (0: none) over frames pre-smoothed with ``ker``."""
        if window_sigma_px > 0:
            wr = int(math.ceil(3.0 * window_sigma_px))
            wk = cv2.getGaussianKernel(2 * wr + 1, window_sigma_px, cv2.CV_32F).ravel()
            wk2 = wk**2
            # Noise of neighbouring residuals is correlated through the pre-smoothing g: the variance of
            # sum_j w_j N_j r_j is about N^2 * 2 sigma^2 * sum((w * g)^2), not N^2 * var(r) * sum(w^2).
            wg = np.convolve(wk, ker.smooth)
            corr = (float(np.sum(wg**2)) / float(np.sum(wk2))) ** 2 / ker.gain_smooth
            return _Window(wk, wk2, corr)
        return _Window()

    def sum(self, x: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """``W[x]``: the window-weighted sum around every pixel (``x`` itself without a window).

        ``out``: a C-contiguous float32 (H, W) array to write into (then returned).
        """
        if self.taps is None:
            return x if out is None else _copy(x, out)
        return _filter(x, self.taps, self.taps, out)

    def sum_sq(self, x: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """``sum_j w_j^2 x_j`` around every pixel (``x`` itself without a window), not yet inflated by ``corr``.

        The kernels multiply by :attr:`corr` (1 without a window) where they use it; ``out`` as in :meth:`sum`.
        """
        if self.taps is None:
            return x if out is None else _copy(x, out)
        assert self.taps_sq is not None
        return _filter(x, self.taps_sq, self.taps_sq, out)


def _prefilter(
    frames: FloatArray, ref: int, others: Iterable[int], ker: _Kernels, gradients: bool
) -> dict[int, tuple[FloatArray, FloatArray, FloatArray]]:
    """Smoothed intensity and gradients (float32, (H, W) each) of the reference and the other frames.

    With ``gradients`` False the other frames get only their smoothed intensity (the warped
    steps need no more); their gradient slots then hold the raw frame.
    """
    pre = {ref: _smooth_and_gradient(frames[ref].astype(np.float32), ker)}
    for k in others:  # the warped steps need only the other frames' smoothed intensities
        fk = frames[k].astype(np.float32)
        pre[k] = _smooth_and_gradient(fk, ker) if gradients else (_filter(fk, ker.smooth, ker.smooth), fk, fk)
    return pre
