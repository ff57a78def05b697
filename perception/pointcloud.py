"""Point-cloud helpers for turning range images into object measurements.

- :func:`voxel_downsample`: one point per occupied voxel (the mean of its points), so that
  surfaces near the camera (many pixels) and far from it (few) weigh alike in clustering.
- :func:`fit_sphere`: the centre of a sphere of known radius from points on its visible surface,
  by robust nonlinear least squares (the centroid of a visible cap lies about r/2 in front of
  the centre, towards the camera; the fit removes that bias).
- :func:`fit_sphere_multistart`: the same fit started from several offsets around a rough
  centre (a clustering peak), each refitted on its own inliers; the start whose sphere explains
  the most points wins. Two touching spheres under one peak give a fit on one of them, not a
  centre in between.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from calgraph.estimation.errors import DegenerateError, InputError

__all__ = ["voxel_downsample", "fit_sphere", "fit_sphere_multistart", "SphereFit", "seen_through"]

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


@dataclass(frozen=True)
class SphereFit:
    """One sphere of known radius fitted to part of a cloud.

    ``center`` (3,) metres; ``inliers`` (N,) the points within ``inlier_m`` of its surface;
    ``misfit_m`` the median distance of the inliers to the surface; ``start`` (3,) the start that won.
    """

    center: FloatArray
    inliers: NDArray[np.bool_]
    misfit_m: float
    start: FloatArray

    @property
    def n_inliers(self) -> int:
        """How many points the sphere explains."""
        return int(self.inliers.sum())


def _surface_distance(P: FloatArray, c: FloatArray, radius_m: float) -> FloatArray:
    return np.abs(np.linalg.norm(P - c, axis=1) - radius_m)


def fit_sphere_multistart(
    points: ArrayLike,
    radius_m: float,
    center0: ArrayLike,
    *,
    offsets_m: ArrayLike | None = None,
    support_m: float | None = None,
    inlier_m: float = 0.05,
    loss_scale_m: float = 0.05,
) -> SphereFit | None:
    """The sphere of known radius near ``center0`` (3,) that explains most of ``points`` (N, 3).

    Starts: ``center0`` and ``center0 + offsets_m[k]`` (default: 8 offsets of length ``radius_m``
    in the x-y plane, for objects on a floor with z up). From each start: a robust fit
    (:func:`fit_sphere`) to the points within ``support_m`` (default ``2 * radius_m``) of the
    start, then a refit on that sphere's own inliers (points within ``inlier_m`` of its surface)
    and their recount. The start whose final sphere has the most inliers wins (ties: the smaller
    median misfit). None if no start has 4 or more points to fit.
    """
    P = _points(points, "points")
    if not (np.isfinite(radius_m) and radius_m > 0):
        raise InputError(f"radius must be > 0, got {radius_m}", field="radius_m")
    c0 = np.asarray(center0, dtype=float).reshape(3)
    if offsets_m is None:
        a = np.arange(8) * (2 * np.pi / 8)
        offs = np.r_[np.zeros((1, 3)), radius_m * np.c_[np.cos(a), np.sin(a), np.zeros(8)]]
    else:
        offs = np.r_[np.zeros((1, 3)), np.asarray(offsets_m, dtype=float).reshape(-1, 3)]
    support = 2.0 * radius_m if support_m is None else float(support_m)
    starts = c0 + offs
    # only points near some start can support or be inliers of a sphere fitted from it
    reach = float(np.linalg.norm(offs, axis=1).max()) + support + radius_m + inlier_m
    idx = np.flatnonzero(np.linalg.norm(P - c0, axis=1) < reach)
    Q = P[idx]
    W = np.linalg.norm(Q[None, :, :] - starts[:, None, :], axis=2) < support  # (S, n) each start's support
    ok = W.sum(axis=1) >= 4
    if not ok.any():
        return None
    starts, W = starts[ok], W[ok]
    C = _irls_spheres(Q, radius_m, starts, W, loss_scale_m)
    inl = np.abs(np.linalg.norm(Q[None] - C[:, None], axis=2) - radius_m) < inlier_m
    refit = inl.sum(axis=1) >= 4  # refit on its own inliers
    if refit.any():
        C[refit] = _irls_spheres(Q, radius_m, C[refit], inl[refit], loss_scale_m)
        inl = np.abs(np.linalg.norm(Q[None] - C[:, None], axis=2) - radius_m) < inlier_m
    counts = inl.sum(axis=1)
    if counts.max() == 0:
        return None
    misfits = np.array(
        [np.median(_surface_distance(Q[inl[k]], C[k], radius_m)) if counts[k] else np.inf for k in range(len(C))]
    )
    k = int(np.lexsort((misfits, -counts))[0])  # most inliers, then the smallest misfit
    inliers = _surface_distance(P, C[k], radius_m) < inlier_m
    return SphereFit(C[k], inliers, float(misfits[k]), starts[k])


def _irls_spheres(
    P: FloatArray, radius_m: float, starts: FloatArray, W: NDArray[np.bool_], scale_m: float, iters: int = 20
) -> FloatArray:
    """(S, 3) robust sphere fits from S starts at once: each to the points ``P[W[s]]``.

    The objective of :func:`fit_sphere` (soft-L1 of the surface distances, scale ``scale_m``), solved by
    iteratively reweighted Gauss-Newton with a small Levenberg damping, all starts in one array
    computation (the screening fits of :func:`fit_sphere_multistart`; the caller refits the winner).
    """
    C = starts.astype(float).copy()
    mask = W.astype(float)
    for _ in range(iters):
        D = P[None, :, :] - C[:, None, :]  # (S, n, 3)
        dist = np.maximum(np.sqrt((D * D).sum(axis=2)), 1e-12)
        res = dist - radius_m
        w = mask / np.sqrt(1.0 + (res / scale_m) ** 2)  # soft-L1's IRLS weight rho'(z)
        Jc = D / dist[:, :, None]  # minus d res / d c
        wJ = Jc * w[:, :, None]
        H = np.matmul(wJ.transpose(0, 2, 1), Jc)  # (S, 3, 3)
        g = -(wJ * res[:, :, None]).sum(axis=1)  # (S, 3)
        H += 1e-9 * np.eye(3)[None] * (1.0 + np.trace(H, axis1=1, axis2=2))[:, None, None]
        step = -np.linalg.solve(H, g[:, :, None])[:, :, 0]
        C += step
        if np.abs(step).max() < 1e-5:  # 10 um: a screening fit (the winner is refitted)
            break
    return C


def seen_through(
    points: ArrayLike, origins: ArrayLike, center: ArrayLike, radius_m: float, *, margin_m: float = 0.05
) -> NDArray[np.bool_]:
    """(N,) which ``points`` (N, 3) were seen *through* the sphere (``center`` (3,), ``radius_m``).

    ``origins`` (N, 3) (or (3,)) the camera centre each point was measured from. A point is seen
    through the sphere when its ray from the camera enters the sphere more than ``margin_m`` before
    reaching the point: a solid sphere there would have hidden it (a free-space test: a sphere that
    the cameras see through is not there).
    """
    P = _points(points, "points")
    O = np.broadcast_to(np.asarray(origins, dtype=float), P.shape)
    c = np.asarray(center, dtype=float).reshape(3)
    dv = P - O
    L = np.linalg.norm(dv, axis=1)
    d = dv / np.maximum(L, 1e-12)[:, None]
    oc = O - c
    b = np.einsum("ij,ij->i", d, oc)
    disc = b**2 - (np.einsum("ij,ij->i", oc, oc) - radius_m**2)
    t_in = -b - np.sqrt(np.maximum(disc, 0.0))
    return (disc > 0) & (t_in > 0) & (t_in < L - margin_m)
