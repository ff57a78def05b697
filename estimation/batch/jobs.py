"""Jobs: what a task runs (registry tasks, ``module:function`` tasks, calgraph subcommands) and its record.

:func:`resolve_job` is the one place a subcommand name becomes the function a task calls; everything
else treats every job as a function ``fn(*, seed, **params) -> mapping``.
"""

from __future__ import annotations

import importlib
import inspect
import itertools
import os
import socket
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from calgraph.estimation.batch.registry import TASKS
from calgraph.estimation.batch.spec import SweepSpec, Task, task_id
from calgraph.estimation.errors import InputError

__all__ = ["TIMING_FIELDS", "MAX_LIST", "SubcommandTask", "resolve_job", "run_task", "expand"]

#: record fields that depend on when and where a task ran; everything else depends only on the task.
TIMING_FIELDS = ("time_s", "finished_at", "worker", "timings")
#: lists in a task's result longer than this are dropped when flattening (records stay small).
MAX_LIST = 16


def _resolve_function(job: str) -> Callable[..., Mapping[str, Any]] | None:
    if job in TASKS:
        entry = TASKS[job]
        if not isinstance(entry, str):
            return entry
        job = entry
    if ":" in job:
        mod_name, _, fn_name = job.partition(":")
        try:
            fn = getattr(importlib.import_module(mod_name), fn_name)
        except (ImportError, AttributeError) as exc:
            raise InputError(f"cannot import {job!r}: {exc}", field="job") from exc
        if not callable(fn):
            raise InputError(f"{job!r} is not callable", field="job")
        return fn  # type: ignore[no-any-return]
    return resolve_job(job)


#: subcommand options that name a file the job writes: refused in a sweep spec
OUTPUT_PARAMS = ("write", "save_range", "plot", "markdown", "out", "results")
#: the job functions' keywords that are the run's plumbing, not task parameters
_PLUMBING = ("state", "log", "progress", "on_iteration")
#: the envelope ``calgraph NAME --json`` adds around a job's result
_ENVELOPE = ("command", "seed", "time_s", "recording")


@dataclass(frozen=True)
class SubcommandTask:
    """Subcommand ``name`` as a task function: ``task(*, seed, **options)`` calls its library function.

    The options are the subcommand's keywords (CLI option names with underscores, see
    :mod:`calgraph.estimation.jobs`); the result is the dict ``calgraph NAME --json`` prints, without
    its envelope. The signature is the job function's, less the plumbing keywords, so a spec is
    checked against it before any task runs. Picklable (it holds only the name).
    """

    name: str

    def _function(self) -> Callable[..., Mapping[str, Any]]:
        from calgraph.estimation.jobs import job_function

        return job_function(self.name)

    @property
    def __signature__(self) -> inspect.Signature:
        sig = inspect.signature(self._function())
        return sig.replace(parameters=[p for p in sig.parameters.values() if p.name not in _PLUMBING])

    def __call__(self, **options: Any) -> dict[str, Any]:
        result = dict(self._function()(**options))
        for k in _ENVELOPE:
            result.pop(k, None)
        return result


def resolve_job(name: str) -> Callable[..., Mapping[str, Any]] | None:
    """The task function of calgraph subcommand ``name`` (a :class:`SubcommandTask`), or None if it is not one.

    Called as ``fn(*, seed, **options)``; returns the result dict that ``calgraph NAME --json``
    prints, without ``command``, ``seed``, ``time_s`` and ``recording``. ``batch`` and
    ``batch-summary`` are not jobs.
    """
    from calgraph.estimation.jobs import JOBS

    if name not in JOBS or name in ("batch", "batch-summary"):
        return None
    return SubcommandTask(name)


def _check_job(spec: SweepSpec, fn: Callable[..., Mapping[str, Any]] | None = None) -> None:
    """The job (or ``fn``) exists and accepts the spec's parameters (checked before any task runs)."""
    names = list(spec.params) + list(spec.axes)
    where = {k: f"params.{k}" for k in spec.params} | {k: f"axes.{k}" for k in spec.axes}
    if fn is None:
        try:
            fn = _resolve_function(spec.job)
        except InputError as exc:
            raise InputError(exc.message, path=spec.path, field="job") from exc
    if fn is None:
        known = ", ".join(sorted(TASKS))
        raise InputError(
            f"unknown job {spec.job!r}: not a task ({known}), not 'module:function', not a calgraph subcommand",
            path=spec.path,
            field="job",
        )
    sig = inspect.signature(fn)
    if "seed" not in sig.parameters:
        raise InputError(f"task function {spec.job!r} must take a 'seed' keyword", path=spec.path, field="job")
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
    for k in names:
        if k == "seed":
            raise InputError("the seed comes from 'seeds', not from a parameter", path=spec.path, field=where[k])
        if isinstance(fn, SubcommandTask) and k in OUTPUT_PARAMS:
            raise InputError(
                f"a sweep's tasks do not write files of their own ({k!r} would be written by every task); "
                "each task's result goes to the results file",
                path=spec.path,
                field=where[k],
            )
        if not takes_any and k not in sig.parameters:
            accepted = ", ".join(p for p in sig.parameters if p != "seed")
            raise InputError(
                f"task {spec.job!r} has no parameter {k!r} (it takes: {accepted})", path=spec.path, field=where[k]
            )
    for p in sig.parameters.values():
        if p.default is inspect.Parameter.empty and p.name != "seed" and p.kind is p.KEYWORD_ONLY:
            if p.name not in names:
                raise InputError(f"task {spec.job!r} needs parameter {p.name!r}", path=spec.path, field="params")


def _flatten(x: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    from calgraph.estimation.files import to_jsonable

    out: dict[str, Any] = {}
    for k, v in x.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
            continue
        v = to_jsonable(v)
        if isinstance(v, list):
            if len(v) > MAX_LIST or not all(isinstance(e, (int, float, bool, str)) or e is None for e in v):
                continue
        out[key] = v
    return out


def _is_timing(key: str) -> bool:
    """Result fields that measure time (``time_s``, ``solve_time_s``, ``io.time_s``) vary run to run."""
    return key.rsplit(".", 1)[-1].endswith("time_s")


def _where(exc: BaseException) -> str:
    """``file.py:line (function)`` of the innermost frame of the exception's traceback."""
    tb = exc.__traceback__
    if tb is None:
        return ""
    while tb.tb_next is not None:
        tb = tb.tb_next
    code = tb.tb_frame.f_code
    return f"{os.path.basename(code.co_filename)}:{tb.tb_lineno} ({code.co_name})"


def run_task(task: Task) -> dict[str, Any]:
    """Run one task and return its record; never raises for an error inside the task.

    The record has ``task_id, job, params, seed, repetition, status`` (``"ok"`` or ``"error"``), then
    ``result`` (flat mapping) or ``error`` (``{"type", "message", "where"}``, ``where`` the innermost
    frame), and the :data:`TIMING_FIELDS`: ``time_s`` (wall time of the task), ``finished_at`` (UNIX
    time), ``worker`` (``host:pid``) and, if the task reported any, ``timings`` (its result fields
    whose names end in ``time_s``, kept out of ``result`` because they vary from run to run).
    """
    rec: dict[str, Any] = {
        "task_id": task.task_id,
        "job": task.job,
        "params": task.params,
        "seed": task.seed,
        "repetition": task.repetition,
    }
    t0 = time.perf_counter()
    try:
        fn = task.fn if task.fn is not None else _resolve_function(task.job)
        if fn is None:
            raise KeyError(task.job)
        raw = fn(seed=task.seed, **task.params)
        if not isinstance(raw, Mapping):
            raise TypeError(f"task {task.job!r} returned {type(raw).__name__}, expected a mapping")
        flat = _flatten(raw)
        rec["status"] = "ok"
        rec["result"] = {k: v for k, v in flat.items() if not _is_timing(k)}
        timings = {k: v for k, v in flat.items() if _is_timing(k)}
        if timings:
            rec["timings"] = timings
    except (Exception, SystemExit) as exc:  # a failed task is a record, not the end of the sweep
        rec["status"] = "error"
        rec["error"] = {
            "type": getattr(exc, "type_name", type(exc).__name__),
            "message": str(exc),
            "where": _where(exc),
        }
    rec["time_s"] = time.perf_counter() - t0
    rec["finished_at"] = time.time()
    rec["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return rec


def expand(spec: SweepSpec) -> list[Task]:
    """All tasks of a spec: axis points (cartesian product, in the spec's order) x seeds x repetitions."""
    tasks = []
    names = list(spec.axes)
    for point in itertools.product(*(spec.axes[n] for n in names)):
        params = {**spec.params, **dict(zip(names, point, strict=True))}
        for seed in spec.seeds:
            for rep in range(spec.repetitions):
                tasks.append(Task(task_id(spec.job, params, seed, rep), spec.job, params, seed, rep))
    return tasks
