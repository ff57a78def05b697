"""Sweeps: run the tasks of a spec (or a list of tasks) on an executor, appending records, resumable."""

from __future__ import annotations

import os
import re
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from calgraph.estimation.batch.executors import EXECUTORS, _iter_dask, _iter_inprocess, _iter_processes
from calgraph.estimation.batch.jobs import TIMING_FIELDS, _check_job, expand, run_task
from calgraph.estimation.batch.results import _ResultsWriter, _scan
from calgraph.estimation.batch.spec import SweepSpec, Task, canonical_json, task_id
from calgraph.estimation.errors import InputError

__all__ = ["SweepReport", "run_sweep", "map_tasks", "comparable"]


@dataclass
class SweepReport:
    """What a sweep did: task counts, the records of every task of the spec (sorted by id), the file."""

    n_tasks: int
    n_ran: int
    n_skipped: int
    n_failed: int
    records: list[dict[str, Any]] = field(default_factory=list)
    results: str | None = None
    time_s: float = 0.0
    executor: str = "inprocess"
    workers: int = 1


def run_sweep(
    spec: SweepSpec | Sequence[Task],
    *,
    results: str | os.PathLike[str] | None = None,
    resume: bool = False,
    executor: str = "inprocess",
    workers: int = 1,
    scheduler: str | None = None,
    processes: bool = True,
    chunk_size: int | None = None,
    progress: bool = False,
    on_record: Callable[[dict[str, Any]], None] | None = None,
    task_fn: Callable[[Task], dict[str, Any]] = run_task,
) -> SweepReport:
    """Run every task of ``spec`` (a :class:`SweepSpec` or a list of tasks) and collect the records.

    Parameters
    ----------
    results
        JSON-lines file the records are appended to as they complete (None: keep them in memory only).
        Without ``resume`` it must not already hold records.
    resume
        Skip the tasks whose ids are already in ``results``; a torn last line is cut off.
    executor, workers, scheduler, processes
        ``"inprocess"``, ``"processes"`` (``workers`` processes) or ``"dask"`` (a LocalCluster of
        ``workers`` single-threaded workers on 127.0.0.1, as processes unless ``processes=False``,
        or the cluster at ``scheduler``).
    chunk_size
        Tasks per chunk sent to a worker of ``processes`` or ``dask`` (``None``: adaptive, about 0.25 s
        of work per chunk from the median task time so far; short tasks would otherwise spend more
        time being scheduled than running). A task lost with a dying worker is run again, alone on a
        worker; one lost :data:`~calgraph.estimation.batch.executors.MAX_LOSSES` times is recorded as a
        ``WorkerDied`` error. No worker outlives the call, also when it is interrupted.
    progress
        Show a tqdm bar on stderr (counts, failures, ETA).
    on_record
        Called with each new record after it is written (e.g. to stop a sweep in a test).
    task_fn
        What runs a task (default :func:`run_task`); must be picklable for the multi-process executors.

    Returns
    -------
    SweepReport
        With the records of all tasks of the spec, new and resumed, sorted by task id.
    """
    if executor not in EXECUTORS:
        raise InputError(f"unknown executor {executor!r}; expected one of {', '.join(EXECUTORS)}", field="--executor")
    if workers < 1:
        raise InputError(f"expected at least 1 worker, got {workers}", field="--workers")
    if scheduler and executor != "dask":
        raise InputError("--scheduler needs --executor dask", field="--scheduler")
    if scheduler and not re.fullmatch(r"(tcp|tls|ws|wss|ucx)://[^\s/]+", scheduler):
        raise InputError(f"expected a scheduler address like tcp://HOST:PORT, got {scheduler!r}", field="--scheduler")
    tasks = expand(spec) if isinstance(spec, SweepSpec) else list(spec)
    ids = [t.task_id for t in tasks]
    if len(set(ids)) != len(ids):
        raise InputError("the sweep has repeated tasks (same job, parameters and seed)")
    t0 = time.perf_counter()
    done: dict[str, dict[str, Any]] = {}
    writer = None
    if results is not None:
        path = Path(results)
        old, good_end, torn = _scan(path)
        if old and not resume:
            raise InputError(
                f"already holds {len(old)} record(s): pass --resume to continue it, or choose another file",
                path=path,
                field="--results",
            )
        wanted = set(ids)
        done = {r["task_id"]: r for r in old if r["task_id"] in wanted}
        writer = _ResultsWriter(path, good_end if resume else 0)
    todo = [t for t in tasks if t.task_id not in done]
    n_failed_before = sum(1 for r in done.values() if r.get("status") != "ok")
    new: list[dict[str, Any]] = []
    n_failed = 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=len(tasks),
            initial=len(done),
            desc=f"batch {tasks[0].job}" if tasks else "batch",
            file=sys.stderr,
            mininterval=0.5,
            smoothing=0.1,
        )
        bar.set_postfix(failed=n_failed_before, refresh=False)
    stream: Iterable[dict[str, Any]] = ()
    try:
        if not todo:
            pass
        elif executor == "inprocess":
            stream = _iter_inprocess(todo, task_fn)
        elif executor == "processes":
            stream = _iter_processes(todo, task_fn, workers, chunk_size)
        else:
            stream = _iter_dask(todo, task_fn, workers, scheduler, processes, chunk_size)
        for rec in stream:
            if writer is not None:
                writer.write(rec)
            new.append(rec)
            if rec.get("status") != "ok":
                n_failed += 1
            if bar is not None:
                if rec.get("status") != "ok":
                    bar.set_postfix(failed=n_failed_before + n_failed, refresh=False)
                bar.update(1)
            if on_record is not None:
                on_record(rec)
    finally:
        close = getattr(stream, "close", None)
        if close is not None:  # stop the workers now, also when the loop body was interrupted
            close()
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
    records = sorted([*done.values(), *new], key=lambda r: r["task_id"])
    return SweepReport(
        n_tasks=len(tasks),
        n_ran=len(new),
        n_skipped=len(done),
        n_failed=n_failed_before + n_failed,
        records=records,
        results=None if results is None else str(results),
        time_s=time.perf_counter() - t0,
        executor=executor,
        workers=workers,
    )


def map_tasks(
    job: str | Callable[..., Mapping[str, Any]],
    runs: Iterable[tuple[Mapping[str, Any], int]],
    *,
    executor: str = "inprocess",
    workers: int = 1,
    scheduler: str | None = None,
    chunk_size: int | None = None,
    progress: bool = False,
    results: str | os.PathLike[str] | None = None,
    resume: bool = False,
    on_record: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run ``job`` once per ``(params, seed)`` and return the records in the order of ``runs``.

    The library entry point for Monte Carlo loops (benchmarks): replace
    ``[trial(seed=s, **p) for p, s in runs]`` by
    ``[r["result"] for r in map_tasks(trial, runs, executor=...)]`` (check ``r["status"]``).

    Parameters
    ----------
    job
        A name (as in a spec) or the task function itself (``fn(*, seed, **params) -> dict``; it is
        named ``module:qualname`` in the records). A function defined in a script's ``__main__`` works
        with every executor (processes re-import the script, Dask pickles it by value).
    runs
        ``(params, seed)`` pairs, all distinct.
    on_record
        Called with each record as it completes (e.g. to advance the caller's own progress bar).
    """
    runs = list(runs)
    fn = None if isinstance(job, str) else job
    name = job if isinstance(job, str) else f"{job.__module__}:{job.__qualname__}"
    spec_tasks = []
    for params, seed in runs:
        params = dict(params)
        spec_tasks.append(Task(task_id(name, params, seed), name, params, int(seed), fn=fn))
    # validate parameters once per distinct parameter set against the job
    for params in {canonical_json(t.params): t.params for t in spec_tasks}.values():
        _check_job(SweepSpec(job=name, params=params, axes={}, seeds=[0]), fn)
    report = run_sweep(
        spec_tasks,
        results=results,
        resume=resume,
        executor=executor,
        workers=workers,
        scheduler=scheduler,
        chunk_size=chunk_size,
        progress=progress,
        on_record=on_record,
    )
    by_id = {r["task_id"]: r for r in report.records}
    return [by_id[t.task_id] for t in spec_tasks]


def comparable(records: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Records without the :data:`TIMING_FIELDS`, sorted by task id (equal for every executor)."""
    return sorted(({k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in records), key=lambda r: r["task_id"])
