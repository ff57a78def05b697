"""``calgraph batch SPEC``: parse, call :func:`calgraph.estimation.jobs.batch.batch`, print the report."""

from __future__ import annotations

import argparse
from typing import Any

from calgraph.estimation.cli import JobContext, call_job

HELP = "run a sweep spec (YAML/JSON) as independent tasks, in-process, in local processes or on Dask"
FORMATS_DOC = "input and output formats: docs/formats.md#batch-spec and #batch-results-jsonl"
RECORDS = False
SEEDED = False
#: the results file is written (appended to) by the run
OUTPUTS = ("results",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from calgraph.estimation.batch import EXECUTORS
    from calgraph.estimation.batch.spec import MAX_TASKS

    p.add_argument("spec", metavar="SPEC.yaml|json", help="the sweep: job, params, axes, seeds, repetitions")
    p.add_argument(
        "--executor",
        choices=EXECUTORS,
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
    p.add_argument(
        "--chunk-size",
        type=int,
        metavar="N",
        help="tasks per chunk sent to a worker (default: adaptive, about 0.25 s of work per chunk)",
    )
    p.add_argument("--results", metavar="OUT.jsonl", help="results file (default: SPEC's name with .jsonl)")
    p.add_argument("--resume", action="store_true", help="skip the tasks already in the results file")
    p.add_argument("--summary", action="store_true", help="also print the median/p90 table of the results")
    p.add_argument(
        "--max-tasks",
        type=int,
        metavar="N",
        help=f"refuse specs of more than N tasks, checked before anything is expanded (default {MAX_TASKS})",
    )


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    _check_values(args)
    return call_job("batch", args, ctx)


def _check_values(args: argparse.Namespace) -> None:
    """A sweep of a subcommand: every fixed parameter and every axis value checked as its parser would,
    before anything runs (the job itself checks only the values of the tasks it runs)."""
    from calgraph.estimation.batch.spec import MAX_TASKS, load_spec
    from calgraph.estimation.cli import COMMANDS, check_option_values

    spec = load_spec(args.spec, max_tasks=args.max_tasks or MAX_TASKS)
    if spec.job not in COMMANDS or spec.job in ("batch", "batch-summary"):
        return
    values = [(f"params.{k}", k, v) for k, v in spec.params.items()]
    values += [(f"axes.{k}[{i}]", k, v) for k, vs in spec.axes.items() for i, v in enumerate(vs)]
    check_option_values(spec.job, values, path=spec.path)


def format_human(result: dict[str, Any]) -> str:
    lines = [
        f"batch {result['job']}: {result['tasks']} task(s), ran {result['ran']}, skipped {result['skipped']} "
        f"(already done), failed {result['failed']}; {result['sweep_time_s']:.2f} s on {result['executor']} "
        f"x{result['workers']}",
    ]
    for e in result["errors"]:
        lines.append(f"  {e['count']} x {e['error']}")
    if "summary_markdown" in result:
        lines += ["", result["summary_markdown"]]
    return "\n".join(lines)
