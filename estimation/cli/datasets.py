"""``calgraph datasets``: list the registered datasets (:func:`calgraph.estimation.jobs.datasets.datasets`)."""

from __future__ import annotations

import argparse
from typing import Any

from calgraph.estimation.cli import JobContext, call_job

HELP = "list the registered datasets (real files located at run time, and seeded generators)"
RECORDS = False


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", nargs="?", default="list", choices=["list"], help="what to do (default: list)")
    p.add_argument("--kind", help="only datasets of this kind (posegraph, handeye, mapmerge, planning, cluster, range)")


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    return call_job("datasets", args, ctx)


def format_human(result: dict[str, Any]) -> str:
    rows = result["datasets"]
    w = max([len(r["name"]) for r in rows] + [4])
    lines = [f"{'name':<{w}}  {'kind':<9}  {'size':<28}  description"]
    for r in rows:
        size = r["size"] if r["available"] else "(not available here)"
        lines.append(f"{r['name']:<{w}}  {r['kind']:<9}  {size:<28}  {r['description']} [{r['source']}]")
    return "\n".join(lines)
