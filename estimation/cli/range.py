"""``calgraph range``: parse, call :func:`calgraph.estimation.jobs.range.range_image`, print."""

from __future__ import annotations

import argparse
from typing import Any

from calgraph.estimation.cli import JobContext, call_job

HELP = "range image from image flow with known camera motion (closed form of Raviv & Albus 1992)"
FORMATS_DOC = "input format: docs/formats.md#range-input-npz"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from calgraph.estimation.jobs.range import MODELS

    src = p.add_mutually_exclusive_group()
    src.add_argument("--input", metavar="FILE.npz", help="frames, T_world_cam and K (or theta, phi)")
    src.add_argument(
        "--dataset",
        default="flow_spheres",
        metavar="NAME",
        help="a registered range dataset, e.g. flow_planes, flow_spheres (default flow_spheres)",
    )
    g = p.add_argument_group("synthetic datasets")
    g.add_argument("--model", choices=MODELS, default="pinhole", help="image model (default pinhole)")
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


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    return call_job("range", args, ctx)


def _metres(value: float | None) -> str:
    return "none (no valid pixel)" if value is None else f"{value:.3f} m"


def format_human(result: dict[str, Any]) -> str:
    lines = [
        f"range from flow ({result['model']}, {result['shape'][0]} frames of "
        f"{result['shape'][2]}x{result['shape'][1]} px)",
        f"  valid pixels   {100 * result['valid_fraction']:.1f} %",
        f"  median range   {_metres(result['median_range_m'])}",
        f"  estimate time  {result['estimate_time_s'] * 1e3:.1f} ms ({result['megapixels_per_s']:.2f} MP/s)",
    ]
    if "median_rel_error" in result:
        lines.append(f"  median rel err {100 * result['median_rel_error']:.2f} % (vs ground truth)")
    return "\n".join(lines)
