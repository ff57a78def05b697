"""``calgraph batch-summary RESULTS.jsonl``: median/p90 tables per group and error-vs-parameter plots."""

from __future__ import annotations

import argparse
from typing import Any

from calgraph.estimation import batch
from calgraph.estimation.cli import JobContext
from calgraph.estimation.errors import InputError

HELP = "summarise a batch results file: markdown tables (median, p90 per group) and PNG plots"
RECORDS = False


def _names(text: str | None) -> list[str] | None:
    return None if text is None else [s.strip() for s in text.split(",") if s.strip()]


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
    records = batch.read_results(args.results)
    if not records:
        raise InputError("no records in the file", path=args.results)
    group_by, metrics, rows = batch.summarize(records, _names(args.group_by), _names(args.metrics))
    table = batch.markdown_table(group_by, metrics, rows)
    out: dict[str, Any] = {
        "results": str(args.results),
        "records": len(records),
        "failed": sum(1 for r in records if r.get("status") != "ok"),
        "group_by": group_by,
        "metrics": metrics,
        "rows": rows,
        "markdown": table,
    }
    if args.markdown:
        from calgraph.estimation.files import write_atomic

        write_atomic(args.markdown, table + "\n", field="--markdown")
        out["markdown_file"] = str(args.markdown)
    if args.plot:
        if not metrics:
            raise InputError("no numeric metric to plot", field="--metrics")
        numeric = [
            g
            for g in group_by
            if all(isinstance(row[g], (int, float)) and not isinstance(row[g], bool) for row in rows)
        ]
        x = args.plot_x or (numeric[0] if numeric else None)
        if x is None:
            raise InputError("no numeric parameter varies in the records: give --plot-x", field="--plot-x")
        by = [g for g in group_by if g != x]
        out["plot"] = str(batch.plot_metric(records, x, metrics[0], args.plot, by=by, log=not args.linear))
    return out


def format_human(result: dict[str, Any]) -> str:
    head = f"{result['records']} record(s), {result['failed']} failed, from {result['results']}"
    tail = [f"plot: {result['plot']}"] if "plot" in result else []
    return "\n".join([head, "", result["markdown"], *tail])
