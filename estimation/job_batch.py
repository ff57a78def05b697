"""``calgraph batch SPEC``: run a sweep of independent tasks (Monte Carlo, parameter or dataset sweeps).

The spec (YAML or JSON) is described in :mod:`estimation.batch`. Records are appended to a JSON-lines
file as tasks finish; ``--resume`` continues an interrupted sweep. Summarise with
``calgraph batch-summary RESULTS.jsonl``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from calgraph.estimation import batch
from calgraph.estimation.cli import JobContext

HELP = "run a sweep spec (YAML/JSON) as independent tasks, in-process, in local processes or on Dask"
RECORDS = False


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SPEC.yaml|json", help="the sweep: job, params, axes, seeds, repetitions")
    p.add_argument(
        "--executor",
        choices=batch.EXECUTORS,
        help="where tasks run (default: inprocess; processes with --workers > 1; dask with --scheduler)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default 1; 2 if --executor processes or dask is given without it)",
    )
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="use this existing Dask cluster")
    p.add_argument("--threads", action="store_true", help="dask LocalCluster workers as threads, not processes")
    p.add_argument("--results", metavar="OUT.jsonl", help="results file (default: SPEC's name with .jsonl)")
    p.add_argument("--resume", action="store_true", help="skip the tasks already in the results file")
    p.add_argument("--summary", action="store_true", help="also print the median/p90 table of the results")


def _choose(args: argparse.Namespace) -> tuple[str, int]:
    executor = args.executor
    if executor is None:
        executor = "dask" if args.scheduler else ("processes" if (args.workers or 1) > 1 else "inprocess")
    workers = args.workers if args.workers is not None else (1 if executor == "inprocess" else 2)
    return executor, workers


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    spec = batch.load_spec(args.spec)
    executor, workers = _choose(args)
    results = args.results or Path(args.spec).with_suffix(".jsonl").name
    ctx.log(
        f"batch: {spec.n_tasks} task(s) of {spec.job!r} on {executor}"
        + (f" ({args.scheduler})" if args.scheduler else f" x{workers}")
        + f" -> {results}"
    )
    report = batch.run_sweep(
        spec,
        results=results,
        resume=args.resume,
        executor=executor,
        workers=workers,
        scheduler=args.scheduler,
        processes=not args.threads,
        progress=not ctx.quiet,
    )
    out: dict[str, Any] = {
        "spec": str(args.spec),
        "job": spec.job,
        "results": report.results,
        "executor": executor,
        "workers": workers,
        "tasks": report.n_tasks,
        "ran": report.n_ran,
        "skipped": report.n_skipped,
        "failed": report.n_failed,
        "sweep_time_s": report.time_s,
    }
    errors: dict[str, int] = {}
    for r in report.records:
        if r.get("status") != "ok":
            key = f"{r['error']['type']}: {r['error']['message']}"
            errors[key] = errors.get(key, 0) + 1
    out["errors"] = [{"error": k, "count": v} for k, v in sorted(errors.items(), key=lambda kv: -kv[1])][:10]
    if args.summary and report.records:
        group_by, metrics, rows = batch.summarize(report.records)
        out["summary"] = {"group_by": group_by, "metrics": metrics, "rows": rows}
        out["summary_markdown"] = batch.markdown_table(group_by, metrics, rows)
    return out


def format_human(result: dict[str, Any]) -> str:
    lines = [
        f"batch {result['job']}: {result['tasks']} task(s), ran {result['ran']}, skipped {result['skipped']} "
        f"(already done), failed {result['failed']}; {result['sweep_time_s']:.2f} s on {result['executor']} "
        f"x{result['workers']}",
        f"results: {result['results']}",
    ]
    for e in result["errors"]:
        lines.append(f"  {e['count']} x {e['error']}")
    if "summary_markdown" in result:
        lines += ["", result["summary_markdown"]]
    return "\n".join(lines)
