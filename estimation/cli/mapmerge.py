"""``calgraph mapmerge``: parse, call :func:`calgraph.estimation.jobs.mapmerge.mapmerge`, print."""

from __future__ import annotations

import argparse
from typing import Any

from calgraph.estimation.cli import JobContext, call_job

HELP = "merge two adjacent stereo maps: common points in the overlapping view field, T_a_b as a factor graph"
FORMATS_DOC = "input format: docs/formats.md#map-integration-json"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from calgraph.estimation.mapmerge.config import EVALUATIONS, FINALS, ROBUST_KERNELS, SEARCHES, THRESHOLDS

    src = p.add_mutually_exclusive_group()
    src.add_argument("--input", metavar="FILE.json", help='two maps: {"maps": [A, B], "prior_T_a_b"?: 4x4}')
    src.add_argument(
        "--dataset",
        default="mapmerge_rooms",
        metavar="NAME",
        help="a registered mapmerge dataset (see: calgraph datasets list) (default mapmerge_rooms)",
    )
    p.add_argument("--evaluation", choices=EVALUATIONS, default="gradual", help="matching evaluation (default gradual)")
    p.add_argument(
        "--threshold",
        choices=THRESHOLDS,
        default="variable",
        help="fixed eps0, or variable with the range following the stereo error model (default)",
    )
    p.add_argument("--eps0", type=float, default=0.3, metavar="M", help="threshold in metres (at r0 for variable)")
    p.add_argument("--r0", type=float, default=4.0, metavar="M", help="reference range of the variable threshold")
    p.add_argument("--search", choices=SEARCHES, default="overlap", help="overlapping view field or whole area")
    p.add_argument(
        "--final",
        choices=FINALS,
        default="gate",
        help="final matching: chi-square gate on the covariances (default) or the threshold itself",
    )
    p.add_argument("--no-prior", action="store_true", help="ignore the rough prior T_a_b even if the input has one")
    p.add_argument("--robust", choices=ROBUST_KERNELS, default="huber", help="robust kernel")
    p.add_argument("--sweep", action="store_true", help="sweep eps0 and report the freedom of threshold")
    p.add_argument("--cross-check", action="store_true", help="re-solve the factor graph's objective with CasADi")
    p.add_argument("--scene-seed", type=int, default=None, help="seed of a synthetic dataset (default: --seed)")


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    return call_job("mapmerge", args, ctx)


def format_human(result: dict[str, Any]) -> str:
    from calgraph.estimation.jobs.mapmerge import format_human as human

    return human(result)
