"""Coarse-to-fine: the Gaussian pyramid level below a sequence, its camera, and the upsampled start value."""

from __future__ import annotations

import functools
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.geometry import CameraModel, PinholeCamera, SphericalCamera

__all__ = ["PYR_DOWN_NOISE_GAIN", "pyr_down", "coarse_camera", "upsample_inverse_range"]

#: float64, or float32 for the images the estimator works on
FloatArray = NDArray[np.floating[Any]]

#: Standard deviation of white noise after ``cv2.pyrDown``, per unit input standard deviation.
PYR_DOWN_NOISE_GAIN = 0.2734375


def pyr_down(frames: FloatArray) -> FloatArray:
    """(T, H, W) frames -> (T, ceil(H/2), ceil(W/2)) by ``cv2.pyrDown`` (Gaussian blur, even pixels kept)."""
    return np.stack([cv2.pyrDown(fr) for fr in frames])


def coarse_camera(camera: CameraModel, coarse_shape: tuple[int, int]) -> CameraModel:
    """The camera of the pyramid level below: fine (col, row) = 2 * coarse (col, row)."""
    ch, cw = coarse_shape
    coarse_cam: CameraModel
    if isinstance(camera, PinholeCamera):
        # cv2.pyrDown keeps the even pixels: fine (col, row) = 2 * coarse (col, row).
        coarse_cam = PinholeCamera.from_K(np.diag([0.5, 0.5, 1.0]) @ camera.K)
    else:
        coarse_cam = SphericalCamera(camera.theta[::2, ::2][:ch, :cw], camera.phi[::2, ::2][:ch, :cw])
    return coarse_cam


def upsample_inverse_range(q_c: FloatArray, shape: tuple[int, int]) -> NDArray[np.float32]:
    """The coarse inverse range (ch, cw) bilinearly resampled to the fine ``shape`` (H, W), float32.

    Non-positive or non-finite values are first replaced by the median of the good ones (1 if none).
    """
    h, w = shape
    good = np.isfinite(q_c) & (q_c > 0)
    if not good.all():  # the median only when a pixel needs it
        q_c = np.where(good, q_c, np.median(q_c[good]) if good.any() else 1.0)
    q_c = q_c.astype(np.float32)
    cols, rows = _half_grid(h, w)
    return cv2.remap(q_c, cols, rows, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


@functools.lru_cache(maxsize=8)
def _half_grid(h: int, w: int) -> tuple[FloatArray, FloatArray]:
    """(H, W) float32 column and row positions (col / 2, row / 2) of the fine pixels in the coarse level, read-only."""
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float32) / 2, np.arange(h, dtype=np.float32) / 2)
    cols.flags.writeable = False
    rows.flags.writeable = False
    return cols, rows
