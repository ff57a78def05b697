"""Run a sweep of independent tasks (Monte Carlo, parameter or dataset sweeps): the ``calgraph batch`` job.

The spec (YAML or JSON) is described in :mod:`calgraph.estimation.batch`. Records are appended to a
JSON-lines file as tasks finish; ``resume`` continues an interrupted sweep. Summarise with
:func:`calgraph.estimation.jobs.batch_summary.batch_summary` (``calgraph batch-summary RESULTS.jsonl``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from calgraph.estimation import batch as sweeps
from calgraph.estimation.batch.spec import MAX_TASKS
from calgraph.estimation.errors import InputError
from calgraph.estimation.jobs import _check
from calgraph.estimation.jobs.context import LogFn, ProgressFn, RunContext
from calgraph.estimation.state.store import SharedState

__all__ = ["batch"]


def _choose(executor: str | None, workers: int | None, scheduler: str | None) -> tuple[str, int]:
    if executor is None:
        executor = "dask" if scheduler else ("processes" if (workers or 1) > 1 else "inprocess")
    n_workers = workers if workers is not None else (1 if executor == "inprocess" else 2)
    return executor, n_workers


def batch(
    *,
    spec: str,
    executor: str | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    threads: bool = False,
    chunk_size: int | None = None,
    results: str | None = None,
    resume: bool = False,
    summary: bool = False,
    max_tasks: int | None = None,
    seed: int = 0,
    state: SharedState | None = None,
    log: LogFn | None = None,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Run the sweep ``spec`` (a YAML/JSON file) and return its report.

    ``executor`` (default: inprocess; processes with ``workers`` > 1; dask with ``scheduler``),
    ``workers`` (local processes, default 1, or 2 for processes/dask), ``scheduler`` (an existing Dask
    cluster, tcp://HOST:PORT), ``threads`` (LocalCluster workers as threads), ``chunk_size`` (tasks per
    chunk sent to a worker; default adaptive, about 0.25 s of work per chunk), ``results`` (the JSON-lines
    file, default SPEC's name with .jsonl), ``resume`` (skip tasks already done), ``summary`` (add the
    median/p90 table), ``max_tasks`` (the cap on the spec's task count, checked before anything is
    expanded; default :data:`calgraph.estimation.batch.spec.MAX_TASKS`). A progress bar is shown
    when ``log`` is given. ``seed`` and ``state`` are unused.
    """
    _check.text(spec, "spec")
    _check.choice(executor, sweeps.EXECUTORS, "--executor", optional=True)
    workers = _check.integer(workers, "--workers", optional=True)
    max_tasks = _check.integer(max_tasks, "--max-tasks", optional=True)
    chunk_size = _check.integer(chunk_size, "--chunk-size", optional=True)
    if chunk_size is not None and chunk_size < 1:
        raise InputError(f"expected an integer >= 1, got {chunk_size}", field="--chunk-size")
    if max_tasks is not None and max_tasks < 1:
        raise InputError(f"expected an integer >= 1, got {max_tasks}", field="--max-tasks")
    _check.text(scheduler, "--scheduler", optional=True)
    _check.text(results, "--results", optional=True)
    for value, option in ((threads, "--threads"), (resume, "--resume"), (summary, "--summary")):
        _check.flag(value, option)
    seed = _check.integer(seed, "--seed")
    ctx = RunContext.make(seed, state, log, progress)
    sweep = sweeps.load_spec(spec, max_tasks=MAX_TASKS if max_tasks is None else max_tasks)
    executor, n_workers = _choose(executor, workers, scheduler)
    results_file = results or Path(spec).with_suffix(".jsonl").name
    ctx.log(
        f"batch: {sweep.n_tasks} task(s) of {sweep.job!r} on {executor}"
        + (f" ({scheduler})" if scheduler else f" x{n_workers}")
        + f" -> {results_file}"
    )
    report = sweeps.run_sweep(
        sweep,
        results=results_file,
        resume=resume,
        executor=executor,
        workers=n_workers,
        scheduler=scheduler,
        processes=not threads,
        chunk_size=chunk_size,
        progress=not ctx.quiet,
    )
    out: dict[str, Any] = {
        "spec": str(spec),
        "job": sweep.job,
        "results": report.results,
        "executor": executor,
        "workers": n_workers,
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
    if summary and report.records:
        group_by, metrics, rows = sweeps.summarize(report.records)
        out["summary"] = {"group_by": group_by, "metrics": metrics, "rows": rows}
        out["summary_markdown"] = sweeps.markdown_table(group_by, metrics, rows)
    return out
