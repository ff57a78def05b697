"""``calgraph batch-summary RESULTS.jsonl``: parse, call :func:`calgraph.estimation.jobs.batch_summary`, print."""

from __future__ import annotations

import argparse
from typing import Any

from calgraph.estimation.cli import JobContext, call_job

HELP = "summarise a batch results file: markdown tables (median, p90 per group) and PNG plots"
FORMATS_DOC = "input format: docs/formats.md#batch-results-jsonl"
RECORDS = False
SEEDED = False


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("results", metavar="RESULTS.jsonl", help="a file written by calgraph batch")
    p.add_argument("--group-by", metavar="A,B", help="parameters to group by (default: those that vary)")
    p.add_argument("--metrics", metavar="M1,M2", help="result fields to summarise (default: all numeric)")
    p.add_argument("--plot", metavar="OUT.png", help="plot the first metric against --plot-x")
    p.add_argument(
        "--plot-x", metavar="PARAM", help="x axis of the plot (default: the first numeric group-by parameter)"
    )
    p.add_argument("--linear", action="store_true", help="linear axes on the plot (default log-log)")
    p.add_argument("--markdown", metavar="OUT.md", help="also write the table to this file (atomically)")


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    return call_job("batch-summary", args, ctx)


def format_human(result: dict[str, Any]) -> str:
    head = f"{result['records']} record(s), {result['failed']} failed, from {result['results']}"
    return "\n".join([head, "", result["markdown"]])
