"""``calgraph cluster``: parse, call :func:`calgraph.estimation.jobs.cluster.cluster`, print."""

from __future__ import annotations

import argparse
from typing import Any

from calgraph.estimation.cli import JobContext, call_job

HELP = "cluster a point set: the mountain method (Yager & Filev), subtractive clustering, or FCM"
FORMATS_DOC = "input format: docs/formats.md#cluster-points-csv"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from calgraph.estimation.jobs.cluster import KERNELS, METHODS, MODES, NORMS

    src = p.add_mutually_exclusive_group()
    src.add_argument("--input", metavar="POINTS.csv", help="CSV of points, one per row (optional header)")
    src.add_argument(
        "--dataset",
        default="blobs2d",
        metavar="NAME",
        help="a registered dataset of kind 'cluster' (see datasets list) (default blobs2d)",
    )
    p.add_argument("--method", choices=METHODS, default="mountain", help="(default mountain)")
    p.add_argument(
        "--grid", default=None, help="nodes per axis R, or R1,R2,... (default 20 in 1-2-D, 12 in 3-D, 6 above)"
    )
    p.add_argument("--bounds", default=None, help="grid box lo,hi (all axes) or lo1,hi1,lo2,hi2,... (default: data)")
    p.add_argument("--alpha", type=float, default=None, help="mountain rate alpha > 0 (default: scale rule)")
    p.add_argument("--beta", type=float, default=None, help="destruction rate beta > 0 (default: scale rule)")
    p.add_argument("--delta", type=float, default=None, help="stop when M*_1/M*_k > delta (default: background rule)")
    p.add_argument("--max-centers", type=int, default=10, help="at most K centres (default 10)")
    p.add_argument("--norm", type=int, choices=NORMS, default=2, help="p-norm of the distance (default 2)")
    p.add_argument(
        "--kernel",
        choices=KERNELS,
        default="distance",
        help="exponent uses the distance (paper, default) or its square",
    )
    p.add_argument("--mode", choices=MODES, default="exact", help="mountain evaluation (default exact)")
    p.add_argument("--ra", type=float, default=0.3, help="subtractive: neighbourhood radius, fraction of range")
    p.add_argument("--fcm-m", type=float, default=2.0, help="FCM fuzzifier m > 1 (default 2)")
    p.add_argument("--dump-mountain", action="store_true", help="add grid_axes and mountains to the JSON")


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    return call_job("cluster", args, ctx)


def format_human(result: dict[str, Any]) -> str:
    from calgraph.estimation.jobs.cluster import format_human as human

    return human(result)
