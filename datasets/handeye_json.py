"""The hand/eye JSON input format: one file anyone can write, read with strict validation.

Format (one JSON object; metres, row-major nested lists)::

    {
      "setup": "eye_in_hand",                   # or "eye_to_hand"
      "hand_poses":   [ [[r00, r01, r02, tx], [..], [..], [0, 0, 0, 1]], ... ],   # N x T_base_hand
      "camera_poses": [ [[...4x4...]], ... ],                                     # N x T_cam_target
      "sigmas": {"rot_deg": 0.1, "trans_m": 0.001}                                # optional
    }

Position-only instead of (or as well as) ``camera_poses``::

      "target_points":   [[x, y, z], ...],              # M points in the target frame
      "observed_points": [[[x, y, z] | null, ...], ...] # N stations x M points in the camera frame, null = unseen

Setups: eye-in-hand (camera on the hand) solves ``X = T_hand_cam``,
``Y = T_base_target``; eye-to-hand (camera fixed, target on the hand) solves
``X = T_base_cam``, ``Y = T_hand_target`` (see :mod:`calgraph.estimation.handeye.data`).

``sigmas`` (all optional, 1-sigma per axis): ``rot_deg`` and ``trans_m`` set
both the hand and the camera pose noise; ``hand_rot_deg``, ``hand_trans_m``,
``cam_rot_deg``, ``cam_trans_m``, ``point_m``, ``pixel_px`` set one each (and
win over the shared keys). Missing values take the defaults of
:class:`calgraph.estimation.handeye.data.HandEyeSigmas`.

Optional extensions (written by :func:`save_handeye_json` so that every
:class:`HandEyeData` round-trips): ``"pixels"`` (N x M ``[u, v]`` or null),
``"K"`` (3x3), ``"dist"`` (``[k1, k2, p1, p2, k3]``), ``"image_size"``
(``[width, height]``), ``"joints"`` (N x n, radians), ``"source"`` (string),
``"truth"`` (``{"X": 4x4, "Y": 4x4, "hand_poses": [4x4, ...], "outliers":
[bool, ...]}``, synthetic data only).

Validation is strict: unknown or misplaced keys (named by their path, e.g. ``sigmas.rot``,
with where they belong and the keys accepted there), wrong shapes, non-numbers, NaN/inf,
rotation blocks that are not orthonormal (|R^T R - I| > 1e-6), mismatched
station counts and fewer than 3 stations raise :class:`InputError` naming
the file and the field (e.g. ``hand_poses[3]``); malformed JSON names the
line.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import check_keys, load_json, number_array, write_atomic
from calgraph.estimation.geometry import as_transform
from calgraph.estimation.handeye.data import SETUPS, HandEyeData, HandEyeSigmas, HandEyeTruth
from calgraph.estimation.schemas import validate_json

__all__ = ["MIN_STATIONS", "load_handeye_json", "save_handeye_json", "handeye_from_dict", "handeye_to_dict"]

MIN_STATIONS = 3

FloatArray = NDArray[np.float64]

#: the keys of each level of the format, in the documented order
_KEYS = (
    "setup",
    "hand_poses",
    "camera_poses",
    "target_points",
    "observed_points",
    "sigmas",
    "pixels",
    "K",
    "dist",
    "image_size",
    "joints",
    "source",
    "truth",
)
_SIGMA_KEYS = (
    "rot_deg",
    "trans_m",
    "hand_rot_deg",
    "hand_trans_m",
    "cam_rot_deg",
    "cam_trans_m",
    "point_m",
    "pixel_px",
)
_TRUTH_KEYS = ("X", "Y", "hand_poses", "outliers")
_TOP = "at the top level of the file"


class _Ctx:
    def __init__(self, path: str | None) -> None:
        self.path = path

    def error(self, message: str, field: str | None = None) -> InputError:
        return InputError(message, path=self.path, field=field)


def _numbers(ctx: _Ctx, value: Any, shape: tuple[int, ...], field: str, allow_null: bool = False) -> FloatArray:
    """A nested list of numbers of exactly ``shape`` (a null leaf row -> NaN row if ``allow_null``)."""
    if allow_null and value is None:
        return np.full(shape, np.nan)
    if len(shape) == 0:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ctx.error(f"expected a number, got {json.dumps(value)[:40]}", field)
        if isinstance(value, float) and not math.isfinite(value):
            raise ctx.error(f"expected a finite number, got {value}", field)
        return number_array(value, ndim=0, path=ctx.path, field=field)  # also: no magnitude over MAX_ABS_VALUE
    if not isinstance(value, list) or len(value) != shape[0]:
        got = f"a list of {len(value)}" if isinstance(value, list) else type(value).__name__
        raise ctx.error(f"expected a list of {shape[0]}, got {got}", field)
    return np.stack([_numbers(ctx, v, shape[1:], f"{field}[{i}]") for i, v in enumerate(value)])


def _list(ctx: _Ctx, obj: dict[str, Any], key: str) -> list[Any]:
    v = obj[key]
    if not isinstance(v, list):
        raise ctx.error(f"expected a list, got {type(v).__name__}", key)
    return v


def _poses(ctx: _Ctx, obj: dict[str, Any], key: str) -> FloatArray:
    out = []
    for i, T in enumerate(_list(ctx, obj, key)):
        field = f"{key}[{i}]"
        M = _numbers(ctx, T, (4, 4), field)
        try:
            out.append(as_transform(M, field=field))
        except InputError as exc:
            raise ctx.error(exc.message, field) from None
    return np.stack(out) if out else np.zeros((0, 4, 4))


def _per_station_points(ctx: _Ctx, obj: dict[str, Any], key: str, m: int, dim: int) -> FloatArray:
    rows = []
    for i, station in enumerate(_list(ctx, obj, key)):
        if not isinstance(station, list) or len(station) != m:
            got = f"{len(station)} entries" if isinstance(station, list) else type(station).__name__
            raise ctx.error(f"expected {m} entries (one per target point, null where unseen), got {got}", f"{key}[{i}]")
        rows.append(
            np.stack([_numbers(ctx, p, (dim,), f"{key}[{i}][{j}]", allow_null=True) for j, p in enumerate(station)])
        )
    return np.stack(rows) if rows else np.zeros((0, m, dim))


def _sigmas(ctx: _Ctx, value: Any) -> HandEyeSigmas:
    if not isinstance(value, dict):
        raise ctx.error('expected an object like {"rot_deg": 0.1, "trans_m": 0.001}', "sigmas")
    check_keys(value, _SIGMA_KEYS, where="sigmas", path=ctx.path, belongs=dict.fromkeys(_KEYS, _TOP))
    v: dict[str, float] = {}
    for k, x in value.items():
        f = float(_numbers(ctx, x, (), f"sigmas.{k}"))
        if f <= 0:
            raise ctx.error(f"must be > 0, got {f}", f"sigmas.{k}")
        v[k] = f
    d = HandEyeSigmas()

    def pick(specific: str, shared: str, default: float, scale: float = 1.0) -> float:
        if specific in v:
            return v[specific] * scale
        if shared in v:
            return v[shared] * scale
        return default

    r = float(np.deg2rad(1.0))
    return HandEyeSigmas(
        hand_rot_rad=pick("hand_rot_deg", "rot_deg", d.hand_rot_rad, r),
        hand_trans_m=pick("hand_trans_m", "trans_m", d.hand_trans_m),
        cam_rot_rad=pick("cam_rot_deg", "rot_deg", d.cam_rot_rad, r),
        cam_trans_m=pick("cam_trans_m", "trans_m", d.cam_trans_m),
        point_m=pick("point_m", "point_m", d.point_m),
        pixel_px=pick("pixel_px", "pixel_px", d.pixel_px),
    )


def handeye_from_dict(obj: Any, path: str | os.PathLike[str] | None = None) -> HandEyeData:
    """Validate a parsed JSON object (see the module docstring) into :class:`HandEyeData`.

    ``path`` is only used in error messages.
    """
    validate_json(obj, "handeye", path)
    ctx = _Ctx(None if path is None else str(path))
    if not isinstance(obj, dict):
        raise ctx.error(f"expected a JSON object at the top level, got {type(obj).__name__}")
    check_keys(
        obj,
        _KEYS,
        path=ctx.path,
        belongs=dict.fromkeys(_SIGMA_KEYS, "inside sigmas")
        | dict.fromkeys(("X", "Y", "outliers"), "inside truth (synthetic data only)"),
    )
    setup = obj.get("setup")
    if setup not in SETUPS:
        raise ctx.error(f"expected one of {list(SETUPS)}, got {json.dumps(setup)}", "setup")
    if "hand_poses" not in obj:
        raise ctx.error("missing (a list of 4x4 T_base_hand)", "hand_poses")
    H = _poses(ctx, obj, "hand_poses")
    n = len(H)
    if n < MIN_STATIONS:
        raise ctx.error(f"at least {MIN_STATIONS} stations are needed, got {n}", "hand_poses")

    def count(key: str, got: int) -> None:
        if got != n:
            raise ctx.error(f"mismatched station counts: hand_poses has {n}, {key} has {got}", key)

    has_points = "target_points" in obj or "observed_points" in obj
    if "camera_poses" not in obj and not has_points and "pixels" not in obj:
        raise ctx.error("missing camera measurements: give camera_poses, or target_points + observed_points")
    kw: dict[str, Any] = {}
    if "camera_poses" in obj:
        count("camera_poses", len(_list(ctx, obj, "camera_poses")))
        kw["T_cam_target"] = _poses(ctx, obj, "camera_poses")
    if has_points or "pixels" in obj:
        if "target_points" not in obj:
            raise ctx.error("missing (needed with observed_points/pixels)", "target_points")
        tp = _list(ctx, obj, "target_points")
        if not tp:
            raise ctx.error("expected at least one point", "target_points")
        kw["target_points"] = _numbers(ctx, tp, (len(tp), 3), "target_points")
        m = len(tp)
        for key, dim, name in (("observed_points", 3, "observed_points"), ("pixels", 2, "pixels")):
            if key in obj:
                count(key, len(_list(ctx, obj, key)))
                kw[name] = _per_station_points(ctx, obj, key, m, dim)
        if "observed_points" not in kw and "pixels" not in kw:
            raise ctx.error("target_points given without observed_points or pixels", "observed_points")
        if "T_cam_target" not in kw and "observed_points" in kw:
            seen = np.isfinite(kw["observed_points"][:, :, 0]).sum(axis=1)
            bad = np.flatnonzero(seen < 3)
            if bad.size:
                raise ctx.error(
                    f"station {int(bad[0])} sees {int(seen[bad[0]])} points; position-only stations need >= 3",
                    f"observed_points[{int(bad[0])}]",
                )
    if "K" in obj:
        kw["K"] = _numbers(ctx, obj["K"], (3, 3), "K")
    if "dist" in obj:
        d = _list(ctx, obj, "dist")
        if len(d) not in (4, 5, 8, 12, 14):
            raise ctx.error(f"expected 4, 5, 8, 12 or 14 OpenCV distortion coefficients, got {len(d)}", "dist")
        kw["dist"] = _numbers(ctx, d, (len(d),), "dist")
    if "image_size" in obj:
        w, h = _numbers(ctx, obj["image_size"], (2,), "image_size")
        if w <= 0 or h <= 0 or w != int(w) or h != int(h):
            raise ctx.error(f"expected [width, height] positive integers, got {obj['image_size']}", "image_size")
        kw["image_size"] = (int(w), int(h))
    if "pixels" in kw and "K" not in kw:
        raise ctx.error("pixels need the intrinsics", "K")
    if "joints" in obj:
        j = _list(ctx, obj, "joints")
        count("joints", len(j))
        if not isinstance(j[0], list) or not j[0]:
            raise ctx.error("expected one list of joint angles (rad) per station", "joints[0]")
        kw["joints"] = _numbers(ctx, j, (n, len(j[0])), "joints")
    if "sigmas" in obj:
        kw["sigmas"] = _sigmas(ctx, obj["sigmas"])
    if "truth" in obj:
        kw["truth"] = _truth(ctx, obj["truth"], H)
    source = obj.get("source", "")
    if not isinstance(source, str):
        raise ctx.error("expected a string", "source")
    kw["source"] = source or (str(path) if path is not None else "")
    return HandEyeData(setup=setup, T_base_hand=H, **kw)


def _truth(ctx: _Ctx, value: Any, H: FloatArray) -> HandEyeTruth:
    if not isinstance(value, dict):
        raise ctx.error('expected {"X": 4x4, "Y": 4x4, ...}', "truth")
    check_keys(
        value,
        _TRUTH_KEYS,
        where="truth",
        path=ctx.path,
        belongs=dict.fromkeys(set(_KEYS) - set(_TRUTH_KEYS), _TOP) | dict.fromkeys(_SIGMA_KEYS, "inside sigmas"),
    )
    if not {"X", "Y"} <= set(value):
        raise ctx.error('expected {"X": 4x4, "Y": 4x4, ...}', "truth")
    XY = []
    for k in ("X", "Y"):
        try:
            XY.append(as_transform(_numbers(ctx, value[k], (4, 4), f"truth.{k}"), field=f"truth.{k}"))
        except InputError as exc:
            raise ctx.error(exc.message, f"truth.{k}") from None
    Ht = _poses(ctx, value, "hand_poses") if "hand_poses" in value else H.copy()
    if len(Ht) != len(H):
        raise ctx.error(f"mismatched station counts: hand_poses has {len(H)}, truth.hand_poses {len(Ht)}", "truth")
    outliers = None
    if "outliers" in value:
        o = value["outliers"]
        if not isinstance(o, list) or len(o) != len(H) or not all(isinstance(b, bool) for b in o):
            raise ctx.error(f"expected {len(H)} booleans", "truth.outliers")
        outliers = np.asarray(o, dtype=bool)
    return HandEyeTruth(X=XY[0], Y=XY[1], T_base_hand=Ht, outliers=outliers)


def load_handeye_json(path: str | os.PathLike[str]) -> HandEyeData:
    """Read a hand/eye session from a JSON file (format in the module docstring).

    Raises
    ------
    InputError
        Missing/unreadable file (a directory, binary bytes, a name too
        long), malformed JSON (with its line), or any invalid field (named,
        e.g. ``hand_poses[3]``).
    """
    p = Path(path)
    obj = load_json(p, what="hand/eye file")
    return handeye_from_dict(obj, path=p)


def _plain(a: Any) -> Any:
    """numpy -> nested lists with NaN rows as null (exact float repr)."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        return None if np.isnan(a).all() else [float(x) for x in a]
    return [_plain(x) for x in a]


def handeye_to_dict(data: HandEyeData) -> dict[str, Any]:
    """The JSON object of ``data`` (inverse of :func:`handeye_from_dict`)."""
    out: dict[str, Any] = {"setup": data.setup, "hand_poses": _plain(data.T_base_hand)}
    if data.T_cam_target is not None:
        out["camera_poses"] = _plain(data.T_cam_target)
    if data.target_points is not None:
        out["target_points"] = _plain(data.target_points)
    if data.observed_points is not None:
        out["observed_points"] = _plain(data.observed_points)
    if data.pixels is not None:
        out["pixels"] = _plain(data.pixels)
    if data.K is not None:
        out["K"] = _plain(data.K)
    if data.dist is not None:
        out["dist"] = _plain(data.dist)
    if data.image_size is not None:
        out["image_size"] = [int(data.image_size[0]), int(data.image_size[1])]
    if data.joints is not None:
        out["joints"] = _plain(data.joints)
    s = data.sigmas
    out["sigmas"] = {
        "hand_rot_deg": float(np.rad2deg(s.hand_rot_rad)),
        "hand_trans_m": float(s.hand_trans_m),
        "cam_rot_deg": float(np.rad2deg(s.cam_rot_rad)),
        "cam_trans_m": float(s.cam_trans_m),
        "point_m": float(s.point_m),
        "pixel_px": float(s.pixel_px),
    }
    out["sigmas"] = {k: v for k, v in out["sigmas"].items() if v > 0}
    if data.truth is not None:
        t: dict[str, Any] = {"X": _plain(data.truth.X), "Y": _plain(data.truth.Y)}
        t["hand_poses"] = _plain(data.truth.T_base_hand)
        if data.truth.outliers is not None:
            t["outliers"] = [bool(b) for b in data.truth.outliers]
        out["truth"] = t
    if data.source:
        out["source"] = data.source
    return out


def _dump(obj: Any, indent: int = 0) -> str:
    """JSON text with one line per station / matrix row group (readable, exact floats)."""
    pad = "  " * (indent + 1)
    if isinstance(obj, dict):
        items = [f"{pad}{json.dumps(k)}: {_dump(v, indent + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + "  " * indent + "}"
    if isinstance(obj, list) and obj and all(isinstance(x, list) and _depth(x) >= 2 for x in obj):
        return "[\n" + ",\n".join(pad + json.dumps(x, allow_nan=False) for x in obj) + "\n" + "  " * indent + "]"
    return json.dumps(obj, allow_nan=False)


def _depth(x: Any) -> int:
    d = 0
    while isinstance(x, list) and x:
        x = next((e for e in x if e is not None), None)
        d += 1
    return d


def save_handeye_json(data: HandEyeData, path: str | os.PathLike[str]) -> None:
    """Write ``data`` as JSON (format in the module docstring), atomically (temp file, then ``os.replace``)."""
    p = Path(path)
    text = _dump(handeye_to_dict(data)) + "\n"
    write_atomic(p, text)
