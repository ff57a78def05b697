"""``calgraph plan``: parse, call :func:`calgraph.estimation.jobs.plan.plan`, print."""

from __future__ import annotations

import argparse
from typing import Any

from calgraph.estimation.cli import JobContext, call_job

HELP = "plan a shortest path among polygons (vstar, vgraph, astar) or an earliest arrival among moving ones (estar)"
FORMATS_DOC = "input format: docs/formats.md#planning-problem-json"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from calgraph.estimation.jobs.plan import ALGORITHMS, JOINS

    src = p.add_mutually_exclusive_group()
    src.add_argument("--input", metavar="FILE.json", help="problem file (docs/formats.md#planning-problem-json)")
    src.add_argument(
        "--dataset",
        default="planning_static",
        metavar="NAME",
        help="registered planning dataset (see: calgraph datasets --kind planning) (default planning_static)",
    )
    p.add_argument(
        "--algorithm",
        choices=ALGORITHMS,
        default="auto",
        help="planner (default: vstar for static problems, estar for moving ones)",
    )
    p.add_argument("--join", choices=JOINS, default="mitre", help="corner style of the radius inflation")
    p.add_argument("--speed", type=float, default=1.0, help="robot speed m/s when estar runs a static problem")
    p.add_argument("--frames", type=int, default=120, help="animation frames for moving scenes (default 120)")


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    return call_job("plan", args, ctx)


def format_human(result: dict[str, Any]) -> str:
    if not result["found"]:
        return f"no path: {result.get('reason', '')} ({result['expanded']} expanded)"
    s = f"{result['algorithm']}: length {result['length']:.4f} m, {len(result['path'])} waypoints"
    if result.get("arrival_time") is not None:
        s += f", arrival {result['arrival_time']:.4f} s"
    s += f"; {result['expanded']} expanded, {result['visibility_tests']} visibility tests"
    return s
