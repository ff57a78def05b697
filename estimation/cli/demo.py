"""``calgraph demo``: parse, call :func:`calgraph.estimation.jobs.demo.demo`, print the stage table."""

from __future__ import annotations

import argparse
from typing import Any

from calgraph.estimation.cli import JobContext, call_job

HELP = "end-to-end demo: hand/eye, range from flow, clustering, map merge, pose graph, planning (seeded, synthetic)"
FORMATS_DOC = "output: docs/formats.md#json-outputs (the stages of --json)"
#: every output (recording, --plot) is written and checked before the job returns: end without the teardown
QUICK_EXIT = True


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--small", action="store_true", help="a reduced world (fewer arm stations, shorter detour)")
    p.add_argument("--plot", metavar="FILE.png", help="also save a top-down picture of the run (matplotlib)")


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    return call_job("demo", args, ctx)


def format_human(result: dict[str, Any]) -> str:
    rows = [["stage", "key result", "error vs simulated truth", "time"]]
    rows += [[s, k, e, f"{t:.1f} s"] for s, k, e, t in result["table"]]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
