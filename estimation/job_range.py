"""``calgraph range``: range image from image flow with known camera motion (Raviv & Albus 1992).

Input: an ``.npz`` with ``frames`` (T, H, W), ``T_world_cam`` (T, 4, 4,
OpenCV camera axes) and either ``K`` (3, 3) or ``theta`` and ``phi`` (H, W,
radians, spherical model); optionally ``range_m`` (T, H, W) ground truth. Or
a registered synthetic sequence (``--dataset flow_planes``). Output: the
range of the reference frame (metres along each pixel's ray, NaN where
invalid), its confidence and the world point cloud, recorded; ``--save-range``
writes the range as ``.npy``.

Library use (the end-to-end demo calls the same code)::

    from calgraph.datasets.flow_synth import make_sequence
    from calgraph.estimation.geometry import camera_model
    from calgraph.perception.flow_range import range_from_flow, range_to_points
    seq = make_sequence("spheres", seed=0)
    cam = camera_model(K=seq.K)
    result = range_from_flow(seq.frames, cam, T_world_cam=seq.T_world_cam, ref=0)
    points_world = range_to_points(result.range_m, cam, seq.T_world_cam[0])
    log_range(state, seq.frames, result, cam, seq.T_world_cam)
"""

from __future__ import annotations

import argparse
import io
import os
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calgraph import datasets
from calgraph.estimation.cli import JobContext
from calgraph.estimation.errors import InputError
from calgraph.estimation.files import write_atomic
from calgraph.estimation.geometry import CameraModel, PinholeCamera, SphericalCamera, camera_model
from calgraph.estimation.recording import View
from calgraph.estimation.state import Image, RangeImage, SharedState
from calgraph.perception.flow_range import RangeResult, range_from_flow, range_to_points

__all__ = ["HELP", "add_arguments", "run", "log_range", "load_npz", "save_range_npy"]

HELP = "range image from image flow with known camera motion (closed form of Raviv & Albus 1992)"

VIEWS = [
    View("3d", "perception/range", name="range: world points and camera"),
    View("2d", "perception/range/camera", name="range image"),
    View("2d", "perception/range/frames", name="frames"),
]


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--input", metavar="FILE.npz", help="frames, T_world_cam and K (or theta, phi)")
    src.add_argument(
        "--dataset",
        default="flow_spheres",
        metavar="NAME",
        help="a registered range dataset, e.g. flow_planes, flow_spheres (default flow_spheres)",
    )
    g = p.add_argument_group("synthetic datasets")
    g.add_argument("--model", choices=["pinhole", "spherical"], default="pinhole", help="image model (default pinhole)")
    g.add_argument("--size", default="160x120", metavar="WxH", help="image size (default 160x120)")
    g.add_argument("--frames", type=int, default=5, help="frames to render (default 5)")
    g.add_argument("--image-noise", type=float, default=0.005, help="noise std, intensity 0..1 (default 0.005)")
    g.add_argument("--pixel-motion", type=float, default=1.0, help="median image motion per frame, px (default 1)")
    e = p.add_argument_group("estimator")
    e.add_argument("--ref", type=int, default=0, help="frame whose range is estimated (default 0, the first)")
    e.add_argument("--max-gap", type=int, default=2, help="fuse frames up to this many away from --ref (default 2)")
    e.add_argument("--smoothing", type=float, default=1.0, help="Gaussian pre-smoothing sigma, px (default 1)")
    e.add_argument("--window", type=float, default=2.0, help="least-squares window sigma, px; 0: per pixel")
    e.add_argument("--iterations", type=int, default=1, help="warped Gauss-Newton steps; 0: closed form only")
    e.add_argument("--pyramid", type=int, default=2, help="coarse-to-fine levels; 1: full resolution only")
    e.add_argument("--noise-sigma", type=float, default=None, help="image noise std (default: estimated)")
    e.add_argument("--max-rel-std", type=float, default=0.5, help="mask pixels whose relative range std exceeds this")
    p.add_argument("--save-range", metavar="OUT.npy", help="write the range of --ref (H x W, metres, NaN invalid)")


def load_npz(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and validate a ``calgraph range`` input file.

    Returns ``frames`` (T, H, W), ``T_world_cam`` (T, 4, 4), ``camera`` (a
    camera model) and ``range_m`` (T, H, W) or None. Raises :class:`InputError`
    naming the file and key for a missing file or key, a bad shape, too few
    frames, or non-finite values.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("file not found", path=p)
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(f"not a readable .npz file ({exc})", path=p) from None
    for key in ("frames", "T_world_cam"):
        if key not in data:
            raise InputError(f"missing key {key!r} (have: {', '.join(sorted(data)) or 'none'})", path=p, field=key)
    frames = _float_array(data["frames"], p, "frames")
    if frames.ndim != 3:
        raise InputError(f"expected (T, H, W), got shape {frames.shape}", path=p, field="frames")
    if frames.shape[0] < 2:
        raise InputError(f"need at least 2 frames, got {frames.shape[0]}", path=p, field="frames")
    if not np.all(np.isfinite(frames)):
        t, r, c = np.argwhere(~np.isfinite(frames))[0]
        raise InputError(f"non-finite pixel at frame {t}, row {r}, col {c}", path=p, field="frames")
    T = _float_array(data["T_world_cam"], p, "T_world_cam")
    if T.shape != (frames.shape[0], 4, 4):
        raise InputError(
            f"expected ({frames.shape[0]}, 4, 4) to match {frames.shape[0]} frames, got {T.shape}",
            path=p,
            field="T_world_cam",
        )
    if not np.all(np.isfinite(T)):
        raise InputError("non-finite values", path=p, field="T_world_cam")
    has_k = "K" in data
    has_sphere = "theta" in data or "phi" in data
    if has_k == has_sphere:
        raise InputError(
            "need either 'K' (pinhole) or 'theta' and 'phi' (spherical), not both or neither", path=p, field="K"
        )
    try:
        if has_k:
            cam = camera_model(K=_float_array(data["K"], p, "K"))
        else:
            for key in ("theta", "phi"):
                if key not in data:
                    raise InputError(f"spherical model needs both 'theta' and 'phi'; {key!r} missing", field=key)
            theta = _float_array(data["theta"], p, "theta")
            phi = _float_array(data["phi"], p, "phi")
            cam = camera_model(theta=theta, phi=phi)
            assert isinstance(cam, SphericalCamera)
            if cam.theta.shape != frames.shape[1:]:
                raise InputError(f"theta/phi are {cam.theta.shape}, frames are {frames.shape[1:]}", field="theta")
    except InputError as exc:
        raise InputError(exc.message, path=p, field=exc.field) from None
    truth = None
    if "range_m" in data:
        truth = _float_array(data["range_m"], p, "range_m")
        if truth.shape != frames.shape:
            raise InputError(f"expected {frames.shape} like frames, got {truth.shape}", path=p, field="range_m")
    return {"frames": frames, "T_world_cam": T, "camera": cam, "range_m": truth}


def _float_array(a: np.ndarray, path: Path, key: str) -> np.ndarray:
    if not np.issubdtype(a.dtype, np.number) or np.iscomplexobj(a):
        raise InputError(f"expected a real numeric array, got dtype {a.dtype}", path=path, field=key)
    return np.asarray(a, dtype=float)


def save_range_npy(path: str | os.PathLike[str], range_m: ArrayLike) -> Path:
    """Write ``range_m`` (H, W) float64 to ``path`` atomically (temporary file, then ``os.replace``)."""
    p = Path(path)
    if p.suffix != ".npy":
        raise InputError(f"range file must end in .npy, got {p.name!r}", field="--save-range")
    buf = io.BytesIO()
    np.save(buf, np.asarray(range_m, dtype=float))
    return write_atomic(p, buf.getvalue(), field="--save-range")


def _gray_u8(img: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(img, [0.5, 99.5])
    return np.clip((img - lo) / max(hi - lo, 1e-12) * 255.0, 0, 255).astype(np.uint8)


def log_range(
    state: SharedState,
    frames: ArrayLike,
    result: RangeResult,
    K: CameraModel | ArrayLike,
    T_world_cam: ArrayLike,
    prefix: str = "perception/range",
) -> np.ndarray:
    """Write a range estimate into the shared state; returns the world points (N, 3).

    Records: every frame as an image (``{prefix}/frames``, step = frame
    index), the camera trajectory (``{prefix}/trajectory``), the reference
    camera with its range image and confidence (``{prefix}/camera``, a
    :class:`RangeImage`), and the valid pixels as a world point cloud
    (``{prefix}/points_world``, grey from the reference image).

    ``K`` is a (3, 3) pinhole matrix or a camera model (spherical: no pinhole
    is logged); ``T_world_cam`` (T, 4, 4) the pose of every frame.
    """
    f = np.asarray(frames, dtype=float)
    T = np.asarray(T_world_cam, dtype=float)
    cam = K if isinstance(K, CameraModel) else camera_model(K=K)
    lo, hi = np.percentile(f, [0.5, 99.5])
    for t in range(f.shape[0]):
        state.set_time(step=t)
        state.write(Image(f"{prefix}/frames", _gray_u8(f[t]) if hi > lo else f[t]))
    state.set_time(step=result.ref)
    state.strips(f"{prefix}/trajectory", [T[:, :3, 3]])
    T_ref = T[result.ref]
    state.write(
        RangeImage(
            f"{prefix}/camera",
            result.range_m,
            cam.K if isinstance(cam, PinholeCamera) else None,
            T_ref,
            confidence=result.confidence,
        )
    )
    state.write(Image(f"{prefix}/camera/image", _gray_u8(f[result.ref])))
    pts = range_to_points(result.range_m, cam, T_ref)
    gray = _gray_u8(f[result.ref])[np.isfinite(result.range_m)]
    state.points(f"{prefix}/points_world", pts, colors=np.repeat(gray[:, None], 3, axis=1), radii_m=0.01)
    return pts


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise InputError(f"expected WxH, e.g. 160x120, got {text!r}", field="--size") from None
    return w, h


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    if args.input:
        data = load_npz(args.input)
        source = str(args.input)
    else:
        info = datasets.info(args.dataset)
        if info.kind != "range":
            raise InputError(f"dataset {args.dataset!r} is a {info.kind} dataset, not a range one", field="--dataset")
        w, h = _parse_size(args.size)
        seq = datasets.load(
            args.dataset,
            model=args.model,
            width=w,
            height=h,
            frames=args.frames,
            noise_sigma=args.image_noise,
            pixel_motion=args.pixel_motion,
            seed=args.seed,
        )
        cam = camera_model(K=seq.K) if seq.K is not None else camera_model(theta=seq.theta, phi=seq.phi)
        data = {"frames": seq.frames, "T_world_cam": seq.T_world_cam, "camera": cam, "range_m": seq.range_m}
        source = f"dataset {args.dataset} (seed {args.seed})"
    frames, T, cam = data["frames"], data["T_world_cam"], data["camera"]
    ctx.log(f"range from flow: {source}, {frames.shape[0]} frames of {frames.shape[2]}x{frames.shape[1]} px")
    t0 = time.perf_counter()
    result = range_from_flow(
        frames,
        cam,
        T_world_cam=T,
        ref=args.ref,
        max_gap=args.max_gap,
        smoothing_sigma_px=args.smoothing,
        window_sigma_px=args.window,
        iterations=args.iterations,
        pyramid_levels=args.pyramid,
        noise_sigma=args.noise_sigma,
        max_rel_std=args.max_rel_std,
    )
    est_s = time.perf_counter() - t0
    pts = log_range(ctx.state, frames, result, cam, T)
    valid_ranges = result.range_m[result.valid]
    out: dict[str, Any] = {
        "source": source,
        "model": "pinhole" if isinstance(cam, PinholeCamera) else "spherical",
        "shape": list(frames.shape),
        "ref": result.ref,
        "pairs": [list(pq) for pq in result.pairs],
        "noise_sigma": result.noise_sigma,
        "valid_fraction": result.valid_fraction,
        "median_range_m": float(np.median(valid_ranges)) if valid_ranges.size else None,
        "invalid_pixels": result.reason_counts(),
        "n_points": int(len(pts)),
        "estimate_time_s": est_s,
        "megapixels_per_s": frames.shape[1] * frames.shape[2] / 1e6 / est_s,
    }
    truth = data["range_m"]
    if truth is not None and valid_ranges.size:
        rel = np.abs(valid_ranges - truth[result.ref][result.valid]) / truth[result.ref][result.valid]
        out["median_rel_error"] = float(np.median(rel))
        out["p90_rel_error"] = float(np.quantile(rel, 0.9))
    if args.save_range:
        out["range_file"] = str(save_range_npy(args.save_range, result.range_m))
    return out


def format_human(result: dict[str, Any]) -> str:
    lines = [
        f"range from flow ({result['model']}, {result['shape'][0]} frames of "
        f"{result['shape'][2]}x{result['shape'][1]} px)",
        f"  valid pixels   {100 * result['valid_fraction']:.1f} %",
        f"  median range   {result['median_range_m']} m",
        f"  estimate time  {result['estimate_time_s'] * 1e3:.1f} ms ({result['megapixels_per_s']:.2f} MP/s)",
    ]
    if "median_rel_error" in result:
        lines.append(f"  median rel err {100 * result['median_rel_error']:.2f} % (vs ground truth)")
    if "range_file" in result:
        lines.append(f"  range written  {result['range_file']}")
    if "recording" in result:
        lines.append(f"  recording      {result['recording']}")
    return "\n".join(lines)
