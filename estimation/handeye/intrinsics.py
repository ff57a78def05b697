"""Camera intrinsics as unknowns of the reprojection graph: packing, priors from camera_info, results.

With ``calibrate(..., residual="reprojection", refine_intrinsics=True)`` the graph gains one
variable, the 9-vector ``(fx, fy, cx, cy, k1, k2, p1, p2, k3)``
(:data:`calgraph.estimation.geometry.camera.INTRINSICS`; px, distortion unitless; the skew and any
distortion coefficients beyond the fifth stay at their camera-info values), with a Gaussian prior at
the camera info's values (what the images path reads, ``HandEyeData.K`` / ``dist``). Every station's
reprojection factor then depends on it (Jacobian
:func:`calgraph.estimation.handeye.residuals.reprojection_residual_intrinsics`).

The default prior is weak, so the corners decide: 1-sigma 2 % of fx and fy, 2 % of the image width
and height for the principal point, 0.1 for k1, k2, k3 and 0.01 for p1, p2. A camera info from a
careful calibration can be trusted more: pass ``intrinsics_sigmas``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry.camera import INTRINSICS, distortion5
from calgraph.estimation.handeye.data import HandEyeData

__all__ = ["INTRINSICS", "intrinsics_vector", "intrinsics_from_vector", "default_intrinsics_sigmas", "check_sigmas"]

FloatArray = NDArray[np.float64]


def intrinsics_vector(K: ArrayLike, dist: ArrayLike | None) -> FloatArray:
    """``(fx, fy, cx, cy, k1, k2, p1, p2, k3)`` (9,) of a (3, 3) ``K`` and a distortion vector."""
    Km = np.asarray(K, dtype=float)
    return np.concatenate([[Km[0, 0], Km[1, 1], Km[0, 2], Km[1, 2]], distortion5(dist)])


def intrinsics_from_vector(
    v: ArrayLike, K_like: ArrayLike, dist_like: ArrayLike | None
) -> tuple[FloatArray, FloatArray]:
    """``(K (3, 3), dist)`` from a 9-vector; skew from ``K_like``, coefficients past the fifth from ``dist_like``."""
    v = np.asarray(v, dtype=float)
    K = np.array(K_like, dtype=float)
    K[0, 0], K[1, 1], K[0, 2], K[1, 2] = v[:4]
    d = np.zeros(5) if dist_like is None else np.array(dist_like, dtype=float).reshape(-1)
    if d.size < 5:
        d = np.concatenate([d, np.zeros(5 - d.size)])
    d[:5] = v[4:]
    return K, d


def default_intrinsics_sigmas(data: HandEyeData) -> FloatArray:
    """The default prior 1-sigmas (9,) for ``data``'s camera (see the module docstring)."""
    assert data.K is not None
    K = np.asarray(data.K, dtype=float)
    w, h = data.image_size if data.image_size is not None else (2.0 * K[0, 2], 2.0 * K[1, 2])
    return np.array([0.02 * K[0, 0], 0.02 * K[1, 1], 0.02 * w, 0.02 * h, 0.1, 0.1, 0.01, 0.01, 0.001])


def check_sigmas(sigmas: ArrayLike | None, data: HandEyeData) -> FloatArray:
    """The prior 1-sigmas to use: ``sigmas`` (9,) finite > 0, or the defaults; :class:`InputError` otherwise."""
    if sigmas is None:
        return default_intrinsics_sigmas(data)
    s = np.asarray(sigmas, dtype=float).reshape(-1)
    if s.shape != (9,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise InputError(
            f"intrinsics sigmas must be 9 finite numbers > 0 in the order {INTRINSICS}", field="intrinsics_sigmas"
        )
    return s
