"""Rectified stereo: projection, triangulation and first-order covariance of triangulated points.

Stereo model (rectified pair, left camera at the view point, right camera at
``+baseline`` along x): a point ``(X, Y, Z)`` in the camera frame is seen at
``u = f X / Z``, ``v = f Y / Z`` (pixels from the principal point) with
disparity ``d = f b / Z``; triangulation is ``X = u b / d``, ``Y = v b / d``,
``Z = f b / d``. The left and right image x-coordinates and the row each carry
independent pixel noise ``s = disparity_sigma / sqrt(2)``, so that the
disparity ``d = u_l - u_r`` has standard deviation ``disparity_sigma`` and is
correlated with ``u = u_l``. First-order propagation through triangulation
gives the 3x3 covariance; its depth part is ``sigma_Z = Z^2 sigma_d / (f b)``
and it is long along the viewing ray.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["StereoParams", "project_stereo", "stereo_covariance_cam", "triangulate_stereo"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class StereoParams:
    """Rectified stereo rig: ``baseline_m`` (m), ``focal_px`` (px), 1-sigma ``disparity_sigma_px`` (px)."""

    baseline_m: float = 0.12
    focal_px: float = 700.0
    disparity_sigma_px: float = 0.2

    @property
    def pixel_sigma_px(self) -> float:
        """1-sigma noise of each image coordinate (left x, right x, row), px."""
        return self.disparity_sigma_px / np.sqrt(2.0)

    def depth_sigma_m(self, depth_m: ArrayLike) -> FloatArray:
        """Depth standard deviation ``Z^2 sigma_d / (f b)`` (m) at depth ``depth_m`` (m)."""
        z = np.asarray(depth_m, dtype=float)
        return z * z * self.disparity_sigma_px / (self.focal_px * self.baseline_m)


def project_stereo(p_cam: ArrayLike, stereo: StereoParams) -> FloatArray:
    """Camera-frame points (N, 3) -> stereo measurements (N, 3) ``(u_left, u_right, v)``, px from the centre."""
    p = np.asarray(p_cam, dtype=float).reshape(-1, 3)
    f, b = stereo.focal_px, stereo.baseline_m
    u = f * p[:, 0] / p[:, 2]
    v = f * p[:, 1] / p[:, 2]
    d = f * b / p[:, 2]
    return np.column_stack([u, u - d, v])


def triangulate_stereo(meas: ArrayLike, stereo: StereoParams) -> FloatArray:
    """Stereo measurements (N, 3) ``(u_left, u_right, v)`` px -> camera-frame points (N, 3), metres."""
    m = np.asarray(meas, dtype=float).reshape(-1, 3)
    f, b = stereo.focal_px, stereo.baseline_m
    d = m[:, 0] - m[:, 1]
    return np.column_stack([m[:, 0] * b / d, m[:, 2] * b / d, np.full_like(d, f * b) / d])


def stereo_covariance_cam(p_cam: ArrayLike, stereo: StereoParams) -> FloatArray:
    """First-order covariance (N, 3, 3) m^2 of triangulated points, in the camera frame.

    With ``(u_l, u_r, v)`` independent, each of standard deviation
    ``disparity_sigma / sqrt(2)``, and ``J`` the Jacobian of
    :func:`triangulate_stereo`, the covariance is ``s^2 J J^T``.
    ``J`` w.r.t. ``(u_l, u_r, v)``, with ``d = u_l - u_r``:
    ``dX = [b/d - u b/d^2, u b/d^2, 0]``, ``dY = [-v b/d^2, v b/d^2, b/d]``,
    ``dZ = [-f b/d^2, f b/d^2, 0]``.
    """
    p = np.asarray(p_cam, dtype=float).reshape(-1, 3)
    f, b = stereo.focal_px, stereo.baseline_m
    u = f * p[:, 0] / p[:, 2]
    v = f * p[:, 1] / p[:, 2]
    d = f * b / p[:, 2]
    J = np.zeros((len(p), 3, 3))
    J[:, 0, 0] = b / d - u * b / d**2
    J[:, 0, 1] = u * b / d**2
    J[:, 1, 0] = -v * b / d**2
    J[:, 1, 1] = v * b / d**2
    J[:, 1, 2] = b / d
    J[:, 2, 0] = -f * b / d**2
    J[:, 2, 1] = f * b / d**2
    s2 = stereo.pixel_sigma_px**2
    return s2 * np.einsum("nij,nkj->nik", J, J)
