"""``calgraph datasets``: list the registered datasets (:func:`calgraph.estimation.jobs.datasets.datasets`)."""

from __future__ import annotations

import argparse
from typing import Any

from calgraph.estimation.cli import JobContext, call_job

HELP = "list the registered datasets (real files located at run time, and seeded generators)"
FORMATS_DOC = "output: docs/formats.md#json-outputs"
RECORDS = False
SEEDED = False


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", nargs="?", default="list", choices=["list"], help="what to do (default: list)")
    p.add_argument("--kind", help="only datasets of this kind (posegraph, handeye, mapmerge, planning, cluster, range)")


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    return call_job("datasets", args, ctx)


def format_human(result: dict[str, Any]) -> str:
    """One row per dataset: name, kind, size, units and frames, description [source]."""
    rows = [["name", "kind", "size", "units, frames", "description [source]"]]
    for r in result["datasets"]:
        size = r["size"] if r["available"] else "(not available here)"
        rows.append([r["name"], r["kind"], size, r["units_frames"], f"{r['description']} [{r['source']}]"])
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    return "\n".join("  ".join([*(c.ljust(w) for c, w in zip(row, widths, strict=False)), row[4]]) for row in rows)
