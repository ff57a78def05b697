"""Range image from image flow with known camera motion (Raviv & Albus 1992): the ``calgraph range`` job.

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
    log_range(state, seq.frames, result, cam, seq.T_world_cam)  # from calgraph.estimation.state.layout
"""

from __future__ import annotations

import errno
import io
import os
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calgraph import datasets
from calgraph.estimation.errors import InputError
from calgraph.estimation.files import check_keys, write_atomic
from calgraph.estimation.geometry import PinholeCamera, SphericalCamera, camera_model
from calgraph.estimation.jobs import _check
from calgraph.estimation.jobs.context import LogFn, ProgressFn, RunContext
from calgraph.estimation.state.layout import log_range
from calgraph.estimation.state.store import SharedState

__all__ = ["range_image", "load_npz", "save_range_npy"]

#: the arrays an input npz may hold
NPZ_KEYS = ("frames", "T_world_cam", "K", "theta", "phi", "range_m")

#: image models of the synthetic range datasets
MODELS = ("pinhole", "spherical")


#: the first bytes of a ``.npy`` file (an array saved with ``numpy.save``, not an archive)
_NPY_MAGIC = b"\x93NUMPY"


def load_npz(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and validate a ``calgraph range`` input file.

    Returns ``frames`` (T, H, W), ``T_world_cam`` (T, 4, 4), ``camera`` (a
    camera model) and ``range_m`` (T, H, W) or None. Raises :class:`InputError`
    naming the file and key for a missing file, a missing or unknown key, a bad
    shape, too few frames, or non-finite values.
    """
    p = Path(path)
    try:
        f = open(p, "rb")  # noqa: SIM115 - closed below, after np.load
    except FileNotFoundError:
        raise InputError("file not found", path=p) from None
    except IsADirectoryError:
        raise InputError("is a directory; expected an .npz file", path=p) from None
    except OSError as exc:
        reason = "file name too long" if exc.errno == errno.ENAMETOOLONG else (exc.strerror or str(exc))
        raise InputError(f"cannot read the file: {reason}", path=p) from None
    with f:
        head = f.read(len(_NPY_MAGIC))
        f.seek(0)
        if not head:
            raise InputError("empty file; expected an .npz archive (numpy.savez)", path=p)
        if head == _NPY_MAGIC:
            raise InputError("a single .npy array; expected an .npz archive of named arrays (numpy.savez)", path=p)
        if not zipfile.is_zipfile(f):
            raise InputError("not an .npz file (not a zip archive); expected numpy.savez output", path=p)
        f.seek(0)
        try:
            with np.load(f, allow_pickle=False) as z:
                data = {k: np.asarray(z[k]) for k in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise InputError(f"not a readable .npz file ({exc})", path=p) from None
    check_keys(data, NPZ_KEYS, path=p)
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


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise InputError(f"expected WxH, e.g. 160x120, got {text!r}", field="--size") from None
    return w, h


def range_image(
    *,
    input: str | None = None,
    dataset: str = "flow_spheres",
    model: str = "pinhole",
    size: str = "160x120",
    frames: int = 5,
    image_noise: float = 0.005,
    pixel_motion: float = 1.0,
    ref: int = 0,
    max_gap: int = 2,
    smoothing: float = 1.0,
    window: float = 2.0,
    iterations: int = 1,
    pyramid: int = 2,
    noise_sigma: float | None = None,
    max_rel_std: float = 0.5,
    save_range: str | None = None,
    seed: int = 0,
    state: SharedState | None = None,
    log: LogFn | None = None,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Estimate the range image of frame ``ref`` and write it into ``state``; returns the result dict.

    Parameters are the options of ``calgraph range``: ``input`` (an ``.npz``, see :func:`load_npz`) or
    ``dataset`` (a registered range dataset rendered with ``model``, ``size`` "WxH", ``frames``,
    ``image_noise`` (intensity 0..1) and ``pixel_motion`` (px per frame)); the estimator's ``ref``,
    ``max_gap``, ``smoothing`` and ``window`` (px), ``iterations``, ``pyramid``, ``noise_sigma`` (None:
    estimated) and ``max_rel_std``; ``save_range`` writes the range (H x W, metres, NaN invalid) as ``.npy``.
    """
    _check.exclusive("--input", input is not None, "--dataset", dataset != "flow_spheres")
    _check.text(input, "--input", optional=True)
    _check.text(dataset, "--dataset")
    _check.choice(model, MODELS, "--model")
    _check.text(size, "--size")
    frames = _check.integer(frames, "--frames")
    image_noise = _check.number(image_noise, "--image-noise")
    pixel_motion = _check.number(pixel_motion, "--pixel-motion")
    ref = _check.integer(ref, "--ref")
    max_gap = _check.integer(max_gap, "--max-gap")
    smoothing = _check.number(smoothing, "--smoothing")
    window = _check.number(window, "--window")
    iterations = _check.integer(iterations, "--iterations", minimum=0)
    pyramid = _check.integer(pyramid, "--pyramid")
    noise_sigma = _check.number(noise_sigma, "--noise-sigma", optional=True)
    max_rel_std = _check.number(max_rel_std, "--max-rel-std")
    _check.output(save_range, "--save-range")
    seed = _check.integer(seed, "--seed")
    ctx = RunContext.make(seed, state, log, progress)
    if input:
        data = load_npz(input)
        source = str(input)
    else:
        datasets.info(dataset, kind="range", field="--dataset")
        w, h = _parse_size(size)
        seq = datasets.load(
            dataset,
            model=model,
            width=w,
            height=h,
            frames=frames,
            noise_sigma=image_noise,
            pixel_motion=pixel_motion,
            seed=ctx.seed,
            progress=lambda it: ctx.progress(it, total=frames, desc=f"rendering {frames} frames of {w}x{h} px"),
        )
        cam = camera_model(K=seq.K) if seq.K is not None else camera_model(theta=seq.theta, phi=seq.phi)
        data = {"frames": seq.frames, "T_world_cam": seq.T_world_cam, "camera": cam, "range_m": seq.range_m}
        source = f"dataset {dataset} (seed {ctx.seed})"
    # compiled kernels: imported here, not for --help
    from calgraph.perception.flow_range.estimate import count_steps, range_from_flow

    images, T, cam = data["frames"], data["T_world_cam"], data["camera"]
    ctx.log(f"range from flow: {source}, {images.shape[0]} frames of {images.shape[2]}x{images.shape[1]} px")
    n_steps = count_steps(images.shape[1:], iterations=iterations, pyramid_levels=pyramid)
    bar = iter(ctx.progress(range(n_steps), total=n_steps, desc="range from flow"))
    next(bar, None)

    def step(_: str) -> None:
        next(bar, None)

    t0 = time.perf_counter()
    result = range_from_flow(
        images,
        cam,
        T_world_cam=T,
        ref=ref,
        max_gap=max_gap,
        smoothing_sigma_px=smoothing,
        window_sigma_px=window,
        iterations=iterations,
        pyramid_levels=pyramid,
        noise_sigma=noise_sigma,
        max_rel_std=max_rel_std,
        step=step,
    )
    est_s = time.perf_counter() - t0
    ctx.log(f"range from flow: estimated in {est_s:.2f} s, {100 * result.valid_fraction:.1f} % valid; recording")
    pts = log_range(ctx.state, images, result, cam, T)
    valid_ranges = result.range_m[result.valid]
    out: dict[str, Any] = {
        "source": source,
        "model": "pinhole" if isinstance(cam, PinholeCamera) else "spherical",
        "shape": list(images.shape),
        "ref": result.ref,
        "pairs": [list(pq) for pq in result.pairs],
        "noise_sigma": result.noise_sigma,
        "valid_fraction": result.valid_fraction,
        "median_range_m": float(np.median(valid_ranges)) if valid_ranges.size else None,
        "invalid_pixels": result.reason_counts(),
        "n_points": int(len(pts)),
        "estimate_time_s": est_s,
        "megapixels_per_s": images.shape[1] * images.shape[2] / 1e6 / est_s,
    }
    truth = data["range_m"]
    if truth is not None and valid_ranges.size:
        rel = np.abs(valid_ranges - truth[result.ref][result.valid]) / truth[result.ref][result.valid]
        out["median_rel_error"] = float(np.median(rel))
        out["p90_rel_error"] = float(np.quantile(rel, 0.9))
    if save_range:
        out["range_file"] = str(save_range_npy(save_range, result.range_m))
    return out
