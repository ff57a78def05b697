"""The JSON file format of map integration: two local maps and an optional rough prior.

JSON format (``{"maps": [A, B]}``), each map::

    {"points": [[x, y, z], ...], "point_view": [k, ...], "view_points": [4x4, ...],
     "fov_deg": [h, v], "range_m": [near, far],
     "stereo": {"baseline_m": .., "focal_px": .., "disparity_sigma_px": ..}}   # optional

and optionally ``"prior_T_a_b": 4x4`` at the top level (a rough odometry
guess of the transform taking map B's frame to map A's) and ``"gravity_aligned": true`` (both
maps are levelled, z up: ``T_a_b`` is a rotation about z and a translation, and map integration
searches those 4 degrees of freedom). Points are in their
own map's frame, metres. Any other key, at any level, is an :class:`InputError` naming the
key's path (e.g. ``maps[0].stereo.focal``), where it belongs if it is a key of another level
(``"stereo"`` at the top level belongs inside each map), and the keys accepted there.

The types (:class:`~calgraph.estimation.mapmerge.localmap.LocalMap`,
:class:`~calgraph.estimation.mapmerge.localmap.MapPair`) are in
:mod:`calgraph.estimation.mapmerge.localmap`.
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import MAX_ABS_VALUE, check_keys, load_json, number_array, write_atomic
from calgraph.estimation.geometry import StereoParams, as_transform
from calgraph.estimation.mapmerge.localmap import FloatArray, LocalMap, MapPair, is_planar
from calgraph.estimation.schemas import validate_json

__all__ = [
    "parse_map",
    "read_mapmerge_json",
    "write_mapmerge_json",
    "map_to_json",
]

#: the keys of each level of the format, in the documented order
TOP_KEYS = ("maps", "prior_T_a_b", "gravity_aligned")
MAP_KEYS = ("points", "point_view", "view_points", "fov_deg", "range_m", "stereo")
STEREO_KEYS = ("baseline_m", "focal_px", "disparity_sigma_px")


def _field(obj: Any, key: str, path: str, where: str) -> Any:
    if not isinstance(obj, dict) or key not in obj:
        raise InputError(f"missing required field {key!r}", path=path, field=f"{where}.{key}")
    return obj[key]


def _finite_array(x: Any, shape_tail: tuple[int, ...], path: str, fld: str) -> FloatArray:
    a = number_array(x, ndim=len(shape_tail) + 1, path=path, field=fld)
    if a.ndim != len(shape_tail) + 1 or a.shape[1:] != shape_tail:
        want = "(N, " + ", ".join(map(str, shape_tail)) + ")"
        raise InputError(f"expected shape {want}, got {a.shape}", path=path, field=fld)
    if not np.all(np.isfinite(a)):
        bad = int(np.argwhere(~np.isfinite(a.reshape(len(a), -1)))[0][0])
        raise InputError(f"entry {bad} is NaN or inf", path=path, field=fld)
    return a


def _positive(x: Any, path: str, fld: str) -> float:
    v = float(number_array(x, ndim=0, path=path, field=fld))
    if not v >= 1.0 / MAX_ABS_VALUE:  # also refuses subnormals, whose inverse squares overflow
        raise InputError(f"expected a positive number >= {1.0 / MAX_ABS_VALUE:g}, got {x!r}", path=path, field=fld)
    return v


def parse_map(obj: Any, *, path: str = "<input>", where: str = "maps[0]", name: str = "") -> LocalMap:
    """Validate one map object of the JSON format; :class:`InputError` names the file and field."""
    if not isinstance(obj, dict):
        raise InputError("expected an object", path=path, field=where)
    in_stereo = f"inside the map's stereo object ({where}.stereo)"
    top = "at the top level of the file"
    check_keys(
        obj,
        MAP_KEYS,
        where=where,
        path=path,
        belongs={"maps": top, "prior_T_a_b": top, "gravity_aligned": top} | dict.fromkeys(STEREO_KEYS, in_stereo),
    )
    pts = _finite_array(_field(obj, "points", path, where), (3,), path, f"{where}.points")
    pv_raw = _field(obj, "point_view", path, where)
    pv = number_array(pv_raw, ndim=1, path=path, field=f"{where}.point_view") if isinstance(pv_raw, list) else None
    if pv is None:
        raise InputError(
            f"expected a list of view indices, got {type(pv_raw).__name__}", path=path, field=f"{where}.point_view"
        )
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
    fov = number_array(_field(obj, "fov_deg", path, where), ndim=1, path=path, field=f"{where}.fov_deg")
    if fov.shape != (2,) or not np.all(np.isfinite(fov)) or np.any(fov <= 0) or np.any(fov >= 180):
        raise InputError(
            f"expected [horizontal, vertical] in (0, 180) degrees, got {fov.tolist()}",
            path=path,
            field=f"{where}.fov_deg",
        )
    rng = number_array(_field(obj, "range_m", path, where), ndim=1, path=path, field=f"{where}.range_m")
    if rng.shape != (2,) or not np.all(np.isfinite(rng)) or rng[0] < 0 or rng[1] <= rng[0]:
        raise InputError(
            f"expected [near, far] with 0 <= near < far, got {rng.tolist()}", path=path, field=f"{where}.range_m"
        )
    stereo = StereoParams()
    if "stereo" in obj:
        s = obj["stereo"]
        if not isinstance(s, dict):
            raise InputError("expected an object", path=path, field=f"{where}.stereo")
        in_map = f"in the map itself ({where}), not in its stereo object"
        check_keys(
            s,
            STEREO_KEYS,
            where=f"{where}.stereo",
            path=path,
            belongs=dict.fromkeys(MAP_KEYS, in_map) | {"maps": top, "prior_T_a_b": top, "gravity_aligned": top},
        )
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


def read_mapmerge_json(path: str | os.PathLike[str]) -> MapPair:
    """Read ``{"maps": [A, B], "prior_T_a_b"?: 4x4, "gravity_aligned"?: bool}``; :class:`InputError` naming
    file and field on bad input.

    The file is read by :func:`calgraph.estimation.files.load_json`: a missing file, a directory,
    binary bytes or invalid JSON (with its line) are input errors too.
    """
    p = str(path)
    doc = load_json(p, what="map file")
    validate_json(doc, "mapmerge", p)
    if not isinstance(doc, dict):
        raise InputError(f"expected a JSON object at the top level, got {type(doc).__name__}", path=p)
    check_keys(
        doc,
        TOP_KEYS,
        path=p,
        belongs=dict.fromkeys(MAP_KEYS, "inside each map (maps[0], maps[1])")
        | dict.fromkeys(STEREO_KEYS, "inside each map's stereo object (maps[0].stereo, maps[1].stereo)"),
    )
    maps = _field(doc, "maps", p, "$")
    if not isinstance(maps, list) or len(maps) != 2:
        raise InputError("expected a list of exactly two maps [A, B]", path=p, field="maps")
    a = parse_map(maps[0], path=p, where="maps[0]", name="A")
    b = parse_map(maps[1], path=p, where="maps[1]", name="B")
    prior = None
    if doc.get("prior_T_a_b") is not None:
        number_array(doc["prior_T_a_b"], ndim=2, path=p, field="prior_T_a_b")
        try:
            prior = as_transform(doc["prior_T_a_b"], field="prior_T_a_b")
        except InputError as exc:
            raise InputError(exc.message, path=p, field="prior_T_a_b") from None
    levelled = doc.get("gravity_aligned", False)
    if not isinstance(levelled, bool):
        raise InputError(f"expected true or false, got {levelled!r}", path=p, field="gravity_aligned")
    return MapPair(a, b, prior, source=p, gravity_aligned=levelled)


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
    if pair.gravity_aligned:
        doc["gravity_aligned"] = True
    write_atomic(path, json.dumps(doc), field="path")
