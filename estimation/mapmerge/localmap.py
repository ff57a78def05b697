"""The local map of map integration: object points measured by a stereo camera from a few view points.

A local map (Section II of the integration method of two adjacent small-area
maps, IEEE SMC) keeps, besides its object points, the *view field
information* recorded while it was formed: the view points (camera poses
``T_map_cam``, OpenCV axes: z forward along the optical axis, x right, y
down), the field of view (full horizontal and vertical angles) and the
near/far range. Each object point carries the index of the view point that
measured it, so its measurement covariance follows from the stereo model.

Holds the core types (:class:`LocalMap`, :class:`MapPair`) and the view-field
maths (:func:`in_view_field`, :func:`observe_points`). The stereo model and the
covariance of triangulated points are in :mod:`calgraph.estimation.geometry.stereo`;
the JSON file format is in :mod:`calgraph.datasets.mapmerge_json`.
A leaf module: numpy and calgraph's errors and geometry only (no gtsam).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.geometry import (
    StereoParams,
    as_transform,
    project_stereo,
    stereo_covariance_cam,
    triangulate_stereo,
)

__all__ = [
    "LocalMap",
    "MapPair",
    "is_planar",
    "in_view_field",
    "observe_points",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LocalMap:
    """A small-area map of object points with its view-field information.

    Attributes
    ----------
    points
        (N, 3) object points in the map frame, metres.
    point_view
        (N,) index into ``view_points`` of the view point that measured each point.
    view_points
        (K, 4, 4) camera poses ``T_map_cam`` (OpenCV axes: z forward, x right, y down).
    fov_deg
        (2,) full horizontal and vertical field of view, degrees.
    range_m
        (2,) near and far distance from the view point, metres.
    stereo
        The stereo rig every point was measured with.
    name
        A label ("A", "B", a file name).
    planar
        True for planar maps (points at z = 0, cameras looking horizontally):
        estimation then uses Pose2 and the x/y blocks of the covariances.
    """

    points: FloatArray
    point_view: NDArray[np.int64]
    view_points: FloatArray
    fov_deg: FloatArray
    range_m: FloatArray
    stereo: StereoParams = field(default_factory=StereoParams)
    name: str = ""
    planar: bool = False

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    def points_cam(self) -> FloatArray:
        """(N, 3) each point in the frame of the camera that measured it, metres."""
        T = self.view_points[self.point_view]
        d = self.points - T[:, :3, 3]
        return np.einsum("nji,nj->ni", T[:, :3, :3], d)

    def ranges(self) -> FloatArray:
        """(N,) distance from each point to the view point that measured it, metres."""
        return np.linalg.norm(self.points - self.view_points[self.point_view, :3, 3], axis=1)

    def covariances(self) -> FloatArray:
        """(N, 3, 3) measurement covariance of each point in the map frame, m^2 (``R C_cam R^T``)."""
        c = stereo_covariance_cam(self.points_cam(), self.stereo)
        R = self.view_points[self.point_view, :3, :3]
        return np.einsum("nij,njk,nlk->nil", R, c, R)


@dataclass(frozen=True)
class MapPair:
    """Two adjacent local maps, an optional rough prior ``T_a_b`` and, for synthetic data, the truth.

    ``true_T_a_b`` (4, 4) maps map B's frame to map A's; ``true_matches``
    (M, 2) lists index pairs ``(i in A, j in B)`` of the same object point. ``prior_cov`` (6, 6)
    is the prior's covariance in gtsam's Pose3 tangent (``T_prior = T_true Exp(xi)``, rotation
    rad then translation m), None when unknown; ``gravity_aligned`` states that both map frames
    are levelled (z up), so ``T_a_b`` is a rotation about z and a translation (4 DOF).
    """

    map_a: LocalMap
    map_b: LocalMap
    prior_T_a_b: FloatArray | None = None
    true_T_a_b: FloatArray | None = None
    true_matches: NDArray[np.int64] | None = None
    source: str = ""
    prior_cov: FloatArray | None = None
    gravity_aligned: bool = False


def is_planar(points: FloatArray, view_points: FloatArray, tol: float = 1e-9) -> bool:
    """True when every point has z = 0 and every camera's y axis is vertical (a planar map)."""
    return bool(np.all(np.abs(points[:, 2]) <= tol) and np.all(np.abs(np.abs(view_points[:, 2, 1]) - 1.0) <= 1e-6))


def in_view_field(
    points: ArrayLike, view_points: ArrayLike, fov_deg: ArrayLike, range_m: ArrayLike, margin_m: ArrayLike = 0.0
) -> NDArray[np.bool_]:
    """(N, K) mask: point n lies in the view field of view point k (vectorised point-in-frustum test).

    ``points`` (N, 3) and ``view_points`` (K, 4, 4) ``T_frame_cam`` are in one
    frame. A point is inside when it is in front of the camera, within half
    the horizontal and vertical field of view (``|x| <= tan(h/2) z``,
    ``|y| <= tan(v/2) z`` in the camera frame) and its distance from the view
    point is within ``[near, far]``. ``margin_m`` (scalar or (N,)) widens
    the field by that distance on every face (for noisy points).
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    V = np.asarray(view_points, dtype=float).reshape(-1, 4, 4)
    rng = np.asarray(range_m, dtype=float)
    m = np.broadcast_to(np.asarray(margin_m, dtype=float), (len(p),))[:, None]
    d = p[:, None, :] - V[None, :, :3, 3]  # (N, K, 3)
    pc = np.einsum("kji,nkj->nki", V[:, :3, :3], d)
    r = np.linalg.norm(pc, axis=2)
    z = pc[..., 2]
    half_h, half_v = np.deg2rad(np.asarray(fov_deg, dtype=float)) / 2.0
    ok = z > -m
    ok &= np.abs(pc[..., 0]) <= np.tan(half_h) * z + m / np.cos(half_h)
    ok &= np.abs(pc[..., 1]) <= np.tan(half_v) * z + m / np.cos(half_v)
    ok &= (r >= rng[0] - m) & (r <= rng[1] + m)
    return ok


def observe_points(
    points_world: ArrayLike,
    T_world_cams: ArrayLike,
    T_world_map: ArrayLike,
    fov_deg: ArrayLike,
    range_m: ArrayLike,
    stereo: StereoParams | None = None,
    *,
    rng: np.random.Generator | None = None,
    name: str = "",
) -> tuple[LocalMap, NDArray[np.int64]]:
    """Build a local map from world points observed at view points.

    Every world point that lies in the view field of at least one view point
    is measured from the nearest such view point: projected into the stereo
    pair, perturbed by pixel noise (if ``rng`` is given) and triangulated, then
    expressed in the map frame.

    Parameters
    ----------
    points_world
        (N, 3) object points in the world frame, metres.
    T_world_cams
        (K, 4, 4) view points (OpenCV camera axes).
    T_world_map
        (4, 4) the map's frame in the world (e.g. the first view point).
    fov_deg, range_m, stereo
        View field (full horizontal/vertical angles; near/far distance) and stereo rig.
    rng
        Noise generator; None for exact (noise-free) points.

    Returns
    -------
    (map, world_index): the :class:`LocalMap` (view points expressed in the map
    frame) and (M,) the index into ``points_world`` of each map point.
    """
    world = np.asarray(points_world, dtype=float).reshape(-1, 3)
    Tc = np.asarray(T_world_cams, dtype=float).reshape(-1, 4, 4)
    Tm = as_transform(T_world_map, field="T_world_map")
    stereo = stereo or StereoParams()
    fov = np.asarray(fov_deg, dtype=float)
    rr = np.asarray(range_m, dtype=float)
    vis = in_view_field(world, Tc, fov, rr)
    seen = np.flatnonzero(vis.any(axis=1))
    dist = np.linalg.norm(world[seen, None, :] - Tc[None, :, :3, 3], axis=2)
    dist[~vis[seen]] = np.inf
    view = np.argmin(dist, axis=1).astype(np.int64)
    T = Tc[view]
    p_cam = np.einsum("nji,nj->ni", T[:, :3, :3], world[seen] - T[:, :3, 3])
    meas = project_stereo(p_cam, stereo)
    if rng is not None:
        meas = meas + rng.normal(0.0, stereo.pixel_sigma_px, meas.shape)
    p_world = np.einsum("nij,nj->ni", T[:, :3, :3], triangulate_stereo(meas, stereo)) + T[:, :3, 3]
    R_m, t_m = Tm[:3, :3], Tm[:3, 3]
    pts = (p_world - t_m) @ R_m
    T_map_w = np.eye(4)
    T_map_w[:3, :3] = R_m.T
    T_map_w[:3, 3] = -R_m.T @ t_m
    views = np.einsum("ij,njk->nik", T_map_w, Tc)
    return LocalMap(pts, view, views, fov, rr, stereo, name), seen.astype(np.int64)
