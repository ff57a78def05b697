"""The local map of map integration: object points measured by a stereo camera from a few view points.

A local map (Section II of the integration method of two adjacent small-area
maps, IEEE SMC) keeps, besides its object points, the *view field
information* recorded while it was formed: the view points (camera poses
``T_map_cam``, OpenCV axes: z forward along the optical axis, x right, y
down), the field of view (full horizontal and vertical angles) and the
near/far range. Each object point carries the index of the view point that
measured it, so its measurement covariance follows from the stereo model.

The stereo model and the covariance of triangulated points are in
:mod:`calgraph.estimation.geometry.stereo`.

JSON format (``{"maps": [A, B]}``), each map::

    {"points": [[x, y, z], ...], "point_view": [k, ...], "view_points": [4x4, ...],
     "fov_deg": [h, v], "range_m": [near, far],
     "stereo": {"baseline_m": .., "focal_px": .., "disparity_sigma_px": ..}}   # optional

and optionally ``"prior_T_a_b": 4x4`` at the top level (a rough odometry
guess of the transform taking map B's frame to map A's). Points are in their
own map's frame, metres.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import write_atomic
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
    "read_mapmerge_json",
    "write_mapmerge_json",
    "map_to_json",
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
    (M, 2) lists index pairs ``(i in A, j in B)`` of the same object point.
    """

    map_a: LocalMap
    map_b: LocalMap
    prior_T_a_b: FloatArray | None = None
    true_T_a_b: FloatArray | None = None
    true_matches: NDArray[np.int64] | None = None
    source: str = ""


def _field(obj: Any, key: str, path: str, where: str) -> Any:
    if not isinstance(obj, dict) or key not in obj:
        raise InputError(f"missing required field {key!r}", path=path, field=f"{where}.{key}")
    return obj[key]


def _finite_array(x: Any, shape_tail: tuple[int, ...], path: str, fld: str) -> FloatArray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InputError("expected an array of numbers", path=path, field=fld) from None
    if a.ndim != len(shape_tail) + 1 or a.shape[1:] != shape_tail:
        want = "(N, " + ", ".join(map(str, shape_tail)) + ")"
        raise InputError(f"expected shape {want}, got {a.shape}", path=path, field=fld)
    if not np.all(np.isfinite(a)):
        bad = int(np.argwhere(~np.isfinite(a.reshape(len(a), -1)))[0][0])
        raise InputError(f"entry {bad} is NaN or inf", path=path, field=fld)
    return a


def _positive(x: Any, path: str, fld: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise InputError(f"expected a number, got {x!r}", path=path, field=fld) from None
    if not np.isfinite(v) or v <= 0:
        raise InputError(f"expected a positive finite number, got {x!r}", path=path, field=fld)
    return v


def is_planar(points: FloatArray, view_points: FloatArray, tol: float = 1e-9) -> bool:
    """True when every point has z = 0 and every camera's y axis is vertical (a planar map)."""
    return bool(np.all(np.abs(points[:, 2]) <= tol) and np.all(np.abs(np.abs(view_points[:, 2, 1]) - 1.0) <= 1e-6))


def parse_map(obj: Any, *, path: str = "<input>", where: str = "maps[0]", name: str = "") -> LocalMap:
    """Validate one map object of the JSON format; :class:`InputError` names the file and field."""
    if not isinstance(obj, dict):
        raise InputError("expected an object", path=path, field=where)
    pts = _finite_array(_field(obj, "points", path, where), (3,), path, f"{where}.points")
    pv_raw = _field(obj, "point_view", path, where)
    pv = np.asarray(pv_raw)
    if pv.ndim != 1 or len(pv) != len(pts):
        raise InputError(
            f"expected {len(pts)} view indices (one per point), got shape {pv.shape}",
            path=path,
            field=f"{where}.point_view",
        )
    if len(pv) and (pv.dtype.kind not in "iu" and not np.all(np.equal(np.mod(pv.astype(float), 1), 0))):
        raise InputError("view indices must be integers", path=path, field=f"{where}.point_view")
    pv = pv.astype(np.int64)
    vps_raw = _field(obj, "view_points", path, where)
    vps_arr = _finite_array(vps_raw, (4, 4), path, f"{where}.view_points")
    if len(vps_arr) == 0:
        raise InputError("a map needs at least one view point", path=path, field=f"{where}.view_points")
    vps = np.stack([as_transform(T, field=f"{where}.view_points[{k}]") for k, T in enumerate(vps_arr)])
    if len(pv) and (pv.min() < 0 or pv.max() >= len(vps)):
        raise InputError(f"view index out of range 0..{len(vps) - 1}", path=path, field=f"{where}.point_view")
    fov = np.asarray(_field(obj, "fov_deg", path, where), dtype=float)
    if fov.shape != (2,) or not np.all(np.isfinite(fov)) or np.any(fov <= 0) or np.any(fov >= 180):
        raise InputError(
            f"expected [horizontal, vertical] in (0, 180) degrees, got {fov.tolist()}",
            path=path,
            field=f"{where}.fov_deg",
        )
    rng = np.asarray(_field(obj, "range_m", path, where), dtype=float)
    if rng.shape != (2,) or not np.all(np.isfinite(rng)) or rng[0] < 0 or rng[1] <= rng[0]:
        raise InputError(
            f"expected [near, far] with 0 <= near < far, got {rng.tolist()}", path=path, field=f"{where}.range_m"
        )
    stereo = StereoParams()
    if "stereo" in obj:
        s = obj["stereo"]
        if not isinstance(s, dict):
            raise InputError("expected an object", path=path, field=f"{where}.stereo")
        stereo = StereoParams(
            baseline_m=_positive(s.get("baseline_m", stereo.baseline_m), path, f"{where}.stereo.baseline_m"),
            focal_px=_positive(s.get("focal_px", stereo.focal_px), path, f"{where}.stereo.focal_px"),
            disparity_sigma_px=_positive(
                s.get("disparity_sigma_px", stereo.disparity_sigma_px), path, f"{where}.stereo.disparity_sigma_px"
            ),
        )
    m = LocalMap(pts, pv, vps, fov, rng, stereo, name or where, is_planar(pts, vps) if len(pts) else False)
    if len(pts):
        z = m.points_cam()[:, 2]
        if np.any(z <= 0):
            k = int(np.argmax(z <= 0))
            raise InputError(
                f"point {k} lies behind its view point {int(pv[k])} (camera z = {z[k]:.3g} m)",
                path=path,
                field=f"{where}.points",
            )
    return m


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


def read_mapmerge_json(path: str | os.PathLike[str]) -> MapPair:
    """Read ``{"maps": [A, B], "prior_T_a_b"?: 4x4}``; :class:`InputError` naming file and field on bad input."""
    p = str(path)
    try:
        with open(p, encoding="utf-8") as f:
            doc = json.load(f)
    except FileNotFoundError:
        raise InputError("file not found", path=p) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", path=p, line=exc.lineno) from None
    maps = _field(doc, "maps", p, "$")
    if not isinstance(maps, list) or len(maps) != 2:
        raise InputError("expected a list of exactly two maps [A, B]", path=p, field="maps")
    a = parse_map(maps[0], path=p, where="maps[0]", name="A")
    b = parse_map(maps[1], path=p, where="maps[1]", name="B")
    prior = None
    if doc.get("prior_T_a_b") is not None:
        try:
            prior = as_transform(doc["prior_T_a_b"], field="prior_T_a_b")
        except InputError as exc:
            raise InputError(exc.message, path=p, field="prior_T_a_b") from None
    return MapPair(a, b, prior, source=p)


def map_to_json(m: LocalMap) -> dict[str, Any]:
    """One map as a JSON-able object of the documented format."""
    return {
        "points": m.points.tolist(),
        "point_view": [int(k) for k in m.point_view],
        "view_points": m.view_points.tolist(),
        "fov_deg": [float(v) for v in m.fov_deg],
        "range_m": [float(v) for v in m.range_m],
        "stereo": {
            "baseline_m": m.stereo.baseline_m,
            "focal_px": m.stereo.focal_px,
            "disparity_sigma_px": m.stereo.disparity_sigma_px,
        },
    }


def write_mapmerge_json(path: str | os.PathLike[str], pair: MapPair) -> None:
    """Write ``pair`` in the documented format, atomically (temp file, then ``os.replace``)."""
    doc: dict[str, Any] = {"maps": [map_to_json(pair.map_a), map_to_json(pair.map_b)]}
    if pair.prior_T_a_b is not None:
        doc["prior_T_a_b"] = np.asarray(pair.prior_T_a_b).tolist()
    write_atomic(path, json.dumps(doc), field="path")
