"""Point-cloud helpers for turning range images into object measurements.

- :func:`voxel_downsample`: one point per occupied voxel (the mean of its points), so that
  surfaces near the camera (many pixels) and far from it (few) weigh alike in clustering.
- :func:`fit_sphere`: the centre of a sphere of known radius from points on its visible surface,
  by robust nonlinear least squares (the centroid of a visible cap lies about r/2 in front of
  the centre, towards the camera; the fit removes that bias).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from calgraph.estimation.errors import DegenerateError, InputError

__all__ = ["voxel_downsample", "fit_sphere"]

FloatArray = NDArray[np.float64]


def _points(points: ArrayLike, field: str) -> FloatArray:
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"expected points of shape (N, 3), got {P.shape}", field=field)
    if not np.all(np.isfinite(P)):
        raise InputError("points contain NaN or inf", field=field)
    return P


def voxel_downsample(points: ArrayLike, voxel_m: float) -> tuple[FloatArray, NDArray[np.int64]]:
    """Mean point of every occupied cubic voxel of side ``voxel_m`` (metres).

    Returns ``(centroids (M, 3), voxel_of_point (N,))``: ``voxel_of_point[i]`` is the row of
    ``centroids`` that point i went into. Voxels are ordered by first occurrence, so the
    result does not depend on anything but the input order of the points.
    """
    P = _points(points, "points")
    if not (np.isfinite(voxel_m) and voxel_m > 0):
        raise InputError(f"voxel size must be > 0, got {voxel_m}", field="voxel_m")
    if len(P) == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    cells = np.floor(P / voxel_m).astype(np.int64)
    _, first, inverse = np.unique(cells, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(first)  # voxel ids in order of first occurrence
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    vox = rank[inverse]
    counts = np.bincount(vox)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, vox, P)
    return sums / counts[:, None], vox.astype(np.int64)


def fit_sphere(
    points: ArrayLike, radius_m: float, *, center0: ArrayLike | None = None, loss_scale_m: float = 0.02
) -> FloatArray:
    """Centre (3,) of a sphere of known radius that best fits ``points`` (N, 3) on its surface.

    Minimises ``sum rho((||p_i - c|| - r) / s)`` with the soft-L1 loss ``rho`` of scale
    ``s = loss_scale_m`` (robust to stray points), from ``center0`` (default: the centroid).

    Raises :class:`DegenerateError` with fewer than 4 points.
    """
    P = _points(points, "points")
    if len(P) < 4:
        raise DegenerateError("the sphere centre", f"needs at least 4 surface points, got {len(P)}")
    if not (np.isfinite(radius_m) and radius_m > 0):
        raise InputError(f"radius must be > 0, got {radius_m}", field="radius_m")
    c0 = P.mean(axis=0) if center0 is None else np.asarray(center0, dtype=float).reshape(3)

    def residual(c: FloatArray) -> FloatArray:
        return np.linalg.norm(P - c, axis=1) - radius_m

    def jac(c: FloatArray) -> FloatArray:
        d = c - P
        return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)

    sol = least_squares(residual, c0, jac=jac, loss="soft_l1", f_scale=loss_scale_m, xtol=1e-12, ftol=1e-12)
    return np.asarray(sol.x, dtype=float)
