"""Batch runs: Monte Carlo and dataset sweeps as independent tasks, in-process, in local processes or on Dask.

A *sweep spec* (YAML or JSON) declares the work::

    job: linear_fit                 # a task of TASKS, "package.module:function", or a CLI subcommand
    params: {n_points: 50}          # fixed parameters
    axes:                           # swept parameters: the cartesian product of the lists
      noise_sigma: [0.01, 0.1, 1.0]
    seeds: {start: 0, count: 100}   # or a list [0, 1, 5]
    repetitions: 1                  # runs of each (params, seed); >1 only to take timing medians

:func:`expand` turns it into :class:`Task` objects, one per (axis point, seed, repetition), each a pure
function of its parameters and seed, with a stable id: a hash of the canonical JSON of job, parameters
and seed (and repetition, when > 0), so the same task has the same id in every run, on every machine.

A task runs either a registered Python function (``fn(*, seed, **params) -> {name: number}``, see
:data:`TASKS`) or a CLI subcommand in-process with ``--seed SEED --json --quiet`` and the parameters as
options (``noise_deg: 0.5`` becomes ``--noise-deg 0.5``; ``true`` a bare flag; a list several values;
the key ``args`` positional arguments), so any job can be swept. A task's result is flattened to one
level (``{"a": {"b": 1}}`` -> ``{"a.b": 1}``; lists longer than :data:`MAX_LIST` are dropped).

:func:`run_sweep` executes the tasks and appends one JSON record per task to a JSON-lines results file
as each completes (flushed and fsynced, so a killed sweep loses nothing already finished). With
``resume=True`` the tasks already in the file are skipped; a torn last line (the process was killed
while writing it) is detected, ignored and cut off. A task that raises is recorded with its error
type and message and the sweep goes on. Records do not depend on the executor except in the
:data:`TIMING_FIELDS`.

Executors: ``"inprocess"`` (default), ``"processes"`` (:class:`concurrent.futures.ProcessPoolExecutor`)
and ``"dask"`` (``dask.distributed``: a ``LocalCluster`` on 127.0.0.1, or an existing cluster given by
its scheduler address). Dask is imported only when that executor is used. With an existing cluster the
workers must be able to import calgraph (same version) and, for ``module:function`` jobs, that module.

The summary half (:func:`summarize`, :func:`markdown_table`, :func:`plot_metric`) turns a results file
into median/p90 tables per group and error-vs-noise plots.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib
import inspect
import io
import itertools
import json
import math
import os
import re
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from calgraph.estimation.errors import CalgraphError, InputError

__all__ = [
    "TASKS",
    "EXECUTORS",
    "TIMING_FIELDS",
    "MAX_LIST",
    "SweepSpec",
    "Task",
    "SweepReport",
    "load_spec",
    "parse_spec",
    "expand",
    "task_id",
    "canonical_json",
    "run_task",
    "run_sweep",
    "map_tasks",
    "read_results",
    "comparable",
    "summarize",
    "markdown_table",
    "plot_metric",
]

#: record fields that depend on when and where a task ran; everything else depends only on the task.
TIMING_FIELDS = ("time_s", "finished_at", "worker", "timings")
#: lists in a task's result longer than this are dropped when flattening (records stay small).
MAX_LIST = 16
EXECUTORS = ("inprocess", "processes", "dask")
_SPEC_KEYS = ("job", "params", "axes", "seeds", "repetitions")


# ---------------------------------------------------------------------------------------------
# Task registry

#: name -> pure task function ``fn(*, seed, **params) -> flat dict of numbers``, given as the function
#: or as ``"module:function"`` (imported on first use, so importing this module stays cheap). The
#: trial functions live in :mod:`estimation.trials`.
TASKS: dict[str, Callable[..., Mapping[str, Any]] | str] = {
    "linear_fit": "calgraph.estimation.trials:linear_fit_trial",
    "handeye_trial": "calgraph.estimation.handeye.trials:handeye_trial",
}


# ---------------------------------------------------------------------------------------------
# Spec


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: the job, fixed parameters, axes (name -> values), seeds, repetitions."""

    job: str
    params: dict[str, Any]
    axes: dict[str, list[Any]]
    seeds: list[int]
    repetitions: int = 1
    path: str | None = None

    @property
    def n_tasks(self) -> int:
        return math.prod(len(v) for v in self.axes.values()) * len(self.seeds) * self.repetitions


@dataclass(frozen=True)
class Task:
    """One independent unit of work: ``job`` run with ``params`` and ``seed`` (repetition ``repetition``)."""

    task_id: str
    job: str
    params: dict[str, Any]
    seed: int
    repetition: int = 0
    #: the function to call, when given as an object rather than by name (see :func:`map_tasks`)
    fn: Callable[..., Mapping[str, Any]] | None = field(default=None, compare=False, repr=False)


def canonical_json(obj: Any) -> str:
    """Compact JSON with sorted keys: equal values give equal strings (the basis of task ids)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def task_id(job: str, params: Mapping[str, Any], seed: int, repetition: int = 0) -> str:
    """Stable id of a task: the first 16 hex digits of the SHA-256 of its canonical JSON.

    Repetition 0 hashes without the repetition, so raising ``repetitions`` later keeps the ids of
    the runs already done.
    """
    key: dict[str, Any] = {"job": job, "params": dict(params), "seed": int(seed)}
    if repetition:
        key["repetition"] = int(repetition)
    return hashlib.sha256(canonical_json(key).encode()).hexdigest()[:16]


def load_spec(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and validate a sweep spec from a ``.yaml``/``.yml`` or ``.json`` file.

    Raises
    ------
    InputError
        Unreadable file, bad syntax (with its line), or an invalid field (named in the message).
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise InputError(f"cannot read sweep spec: {exc.strerror}", path=p) from exc
    if p.suffix.lower() in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError as exc:  # pragma: no cover - pyyaml is in the dist extra
            raise InputError("YAML specs need pyyaml: pip install 'calgraph[dist]' (or use JSON)", path=p) from exc
        try:
            raw = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            line = None if mark is None else mark.line + 1
            raise InputError(f"invalid YAML: {getattr(exc, 'problem', exc)}", path=p, line=line) from exc
    elif p.suffix.lower() == ".json":
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"invalid JSON: {exc.msg}", path=p, line=exc.lineno) from exc
    else:
        raise InputError(f"unknown spec format {p.suffix!r}: expected .yaml, .yml or .json", path=p)
    return parse_spec(raw, path=str(p))


def _is_json_value(v: Any) -> bool:
    if v is None or isinstance(v, (bool, str)):
        return True
    if isinstance(v, (int, float)):
        return not isinstance(v, float) or math.isfinite(v)
    if isinstance(v, list):
        return all(_is_json_value(x) for x in v)
    if isinstance(v, dict):
        return all(isinstance(k, str) and _is_json_value(x) for k, x in v.items())
    return False


def parse_spec(raw: Any, *, path: str | None = None) -> SweepSpec:
    """Validate a spec given as a mapping (see the module docstring); errors name the field."""

    def bad(message: str, fld: str | None = None) -> InputError:
        return InputError(message, path=path, field=fld)

    if not isinstance(raw, Mapping):
        raise bad(f"a sweep spec is a mapping with keys {', '.join(_SPEC_KEYS)}; got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(_SPEC_KEYS))
    if unknown:
        raise bad(f"unknown key {unknown[0]!r}; expected one of {', '.join(_SPEC_KEYS)}", unknown[0])
    job = raw.get("job")
    if not isinstance(job, str) or not job:
        raise bad("expected the name of a task, a 'module:function' or a calgraph subcommand", "job")
    params = raw.get("params", {}) or {}
    if not isinstance(params, Mapping):
        raise bad(f"expected a mapping of fixed parameters, got {type(params).__name__}", "params")
    for k, v in params.items():
        if not isinstance(k, str) or not _is_json_value(v):
            raise bad("expected a JSON value (number, string, bool, null, list, mapping)", f"params.{k}")
    axes_raw = raw.get("axes", {}) or {}
    if not isinstance(axes_raw, Mapping):
        raise bad(f"expected a mapping of parameter name -> list of values, got {type(axes_raw).__name__}", "axes")
    axes: dict[str, list[Any]] = {}
    for k, v in axes_raw.items():
        if not isinstance(v, list) or not v:
            raise bad("expected a non-empty list of values", f"axes.{k}")
        if not all(_is_json_value(x) for x in v):
            raise bad("expected JSON values", f"axes.{k}")
        if len({canonical_json(x) for x in v}) != len(v):
            raise bad("the list has repeated values (the tasks would repeat)", f"axes.{k}")
        if k in params:
            raise bad(f"{k!r} is both a fixed parameter and an axis", f"axes.{k}")
        axes[str(k)] = list(v)
    seeds = _parse_seeds(raw.get("seeds", [0]), bad)
    reps = raw.get("repetitions", 1)
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
        raise bad(f"expected an integer >= 1, got {reps!r}", "repetitions")
    spec = SweepSpec(job=job, params=dict(params), axes=axes, seeds=seeds, repetitions=reps, path=path)
    _check_job(spec)
    return spec


def _parse_seeds(raw: Any, bad: Callable[[str, str | None], InputError]) -> list[int]:
    if isinstance(raw, Mapping):
        extra = sorted(set(raw) - {"start", "count"})
        if extra:
            raise bad(f"unknown key {extra[0]!r}; expected start and count", f"seeds.{extra[0]}")
        start, count = raw.get("start", 0), raw.get("count")
        for name, v in (("start", start), ("count", count)):
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "count" else 0):
                raise bad(f"expected an integer >= {1 if name == 'count' else 0}, got {v!r}", f"seeds.{name}")
        return list(range(start, start + count))
    if isinstance(raw, list) and raw:
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in raw):
            raise bad("expected non-negative integers", "seeds")
        if len(set(raw)) != len(raw):
            raise bad("repeated seeds (use repetitions to rerun a task)", "seeds")
        return list(raw)
    raise bad("expected a non-empty list of integers or {start: S, count: N}", "seeds")


# ---------------------------------------------------------------------------------------------
# Jobs: registry tasks, module:function tasks, CLI subcommands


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
    return None


def _is_cli_job(job: str) -> bool:
    from calgraph.estimation.cli import COMMANDS

    return job in COMMANDS and job not in ("batch", "batch-summary")


def _check_job(spec: SweepSpec, fn: Callable[..., Mapping[str, Any]] | None = None) -> None:
    """The job (or ``fn``) exists and accepts the spec's parameters (checked before any task runs)."""
    names = list(spec.params) + list(spec.axes)
    where = {k: f"params.{k}" for k in spec.params} | {k: f"axes.{k}" for k in spec.axes}
    if fn is None:
        try:
            fn = _resolve_function(spec.job)
        except InputError as exc:
            raise InputError(exc.message, path=spec.path, field="job") from exc
    if fn is not None:
        sig = inspect.signature(fn)
        if "seed" not in sig.parameters:
            raise InputError(f"task function {spec.job!r} must take a 'seed' keyword", path=spec.path, field="job")
        takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
        for k in names:
            if k == "seed":
                raise InputError("the seed comes from 'seeds', not from a parameter", path=spec.path, field=where[k])
            if not takes_any and k not in sig.parameters:
                accepted = ", ".join(p for p in sig.parameters if p != "seed")
                raise InputError(
                    f"task {spec.job!r} has no parameter {k!r} (it takes: {accepted})", path=spec.path, field=where[k]
                )
        for p in sig.parameters.values():
            if p.default is inspect.Parameter.empty and p.name != "seed" and p.kind is p.KEYWORD_ONLY:
                if p.name not in names:
                    raise InputError(f"task {spec.job!r} needs parameter {p.name!r}", path=spec.path, field="params")
        return
    if not _is_cli_job(spec.job):
        known = ", ".join(sorted(TASKS))
        raise InputError(
            f"unknown job {spec.job!r}: not a task ({known}), not 'module:function', not a calgraph subcommand",
            path=spec.path,
            field="job",
        )
    # Parse the first task's command line now, so a bad option fails before the sweep starts.
    first = {**spec.params, **{k: v[0] for k, v in spec.axes.items()}}
    for k in first:
        if k in ("seed", "json", "quiet", "out", "spawn", "serve"):
            raise InputError(f"{k!r} is set by the batch runner", path=spec.path, field=where[k])
    from calgraph.estimation import cli

    mod = importlib.import_module(cli.COMMANDS[spec.job])
    own = argparse.ArgumentParser(add_help=False)
    mod.add_arguments(own)
    for k in first:
        flag = "--" + k.replace("_", "-")
        if k != "args" and flag not in own._option_string_actions:
            options = sorted(o for o in own._option_string_actions if o.startswith("--"))
            raise InputError(
                f"subcommand {spec.job!r} has no option {flag} (it has: {', '.join(options) or 'none'}; "
                "positional arguments go in 'args')",
                path=spec.path,
                field=where[k],
            )
    parser = cli.build_parser({spec.job: mod})
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            parser.parse_args(_cli_argv(spec.job, first, spec.seeds[0], getattr(mod, "RECORDS", True), "x.rrd"))
    except SystemExit as exc:
        msg = err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else "invalid options"
        raise InputError(
            f"subcommand {spec.job!r} rejects the parameters: {msg}", path=spec.path, field="params"
        ) from exc


def _cli_argv(job: str, params: Mapping[str, Any], seed: int, records: bool, rrd: str) -> list[str]:
    argv = [job]
    positional = params.get("args", [])
    argv += [str(a) for a in (positional if isinstance(positional, list) else [positional])]
    for k, v in params.items():
        if k == "args":
            continue
        flag = "--" + k.replace("_", "-")
        if v is True:
            argv.append(flag)
        elif v is False or v is None:
            continue
        elif isinstance(v, list):
            argv += [flag, *(str(x) for x in v)]
        elif isinstance(v, dict):
            argv += [flag, canonical_json(v)]
        else:
            argv += [flag, str(v)]
    argv += ["--seed", str(seed), "--json", "--quiet"]
    if records:
        argv += ["--out", rrd]
    return argv


_EXIT_NAMES = {2: "InputError", 3: "DegenerateError", 4: "SolverError", 130: "KeyboardInterrupt"}
# sys.stdout is process-global: CLI tasks in threads of one process (Dask processes=False) take turns.
_CLI_LOCK = threading.Lock()


class TaskError(CalgraphError):
    """A CLI task exited with a non-zero code (``type_name`` is the calgraph exception it reported)."""

    def __init__(self, type_name: str, message: str) -> None:
        self.type_name = type_name
        super().__init__(message)


def _run_cli_task(task: Task) -> Mapping[str, Any]:
    from calgraph.estimation import cli

    mod = importlib.import_module(cli.COMMANDS[task.job])
    records = getattr(mod, "RECORDS", True)
    with _CLI_LOCK, tempfile.TemporaryDirectory(prefix="calgraph-batch-") as tmp:
        out, err = io.StringIO(), io.StringIO()
        rrd = os.path.join(tmp, f"{task.task_id}.rrd")
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(_cli_argv(task.job, task.params, task.seed, records, rrd))
            except SystemExit as exc:  # argparse
                code = int(exc.code or 0) if not isinstance(exc.code, str) else 2
    text = out.getvalue().strip()
    try:
        payload = json.loads(text.splitlines()[-1]) if text else {}
    except json.JSONDecodeError:
        payload = {}
    if code != 0:
        message = payload.get("error") or (err.getvalue().strip().splitlines() or [f"exit code {code}"])[-1]
        raise TaskError(_EXIT_NAMES.get(code, f"exit{code}"), str(message))
    for k in ("command", "seed", "time_s", "recording"):
        payload.pop(k, None)
    return payload  # type: ignore[no-any-return]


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
        raw = fn(seed=task.seed, **task.params) if fn is not None else _run_cli_task(task)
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


# ---------------------------------------------------------------------------------------------
# Results file


def _scan(path: Path) -> tuple[list[dict[str, Any]], int, bool]:
    """Complete records of a results file, the byte length they span, and whether a torn tail follows.

    Every record is written as one line ending in a newline, in one write; bytes after the last
    newline are a line torn by a kill and are ignored. A bad line before that is an error.
    """
    if not path.exists():
        return [], 0, False
    lines = path.read_bytes().split(b"\n")
    records: list[dict[str, Any]] = []
    good_end = 0
    for i, line in enumerate(lines[:-1]):
        good_end += len(line) + 1
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            raise InputError(f"corrupt record: {exc.msg}", path=path, line=i + 1) from exc
        if not isinstance(rec, dict) or "task_id" not in rec:
            raise InputError("not a batch record (no task_id)", path=path, line=i + 1)
        records.append(rec)
    return records, good_end, bool(lines[-1])


def read_results(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The records of a results file (a torn last line is ignored); the last record of an id wins."""
    records, _, _ = _scan(Path(path))
    by_id = {r["task_id"]: r for r in records}
    return list(by_id.values())


class _ResultsWriter:
    """Appends records to a JSON-lines file, each line flushed and fsynced; holds an exclusive lock."""

    def __init__(self, path: Path, truncate_at: int) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(path, "ab")  # closed in close()
        try:
            import fcntl

            fcntl.flock(self.f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # pragma: no cover - not POSIX
            pass
        except OSError as exc:
            self.f.close()
            raise InputError("results file is in use by another sweep", path=path) from exc
        if self.f.tell() != truncate_at:
            self.f.truncate(truncate_at)  # cut a torn last line off before appending
            self.f.flush()
            os.fsync(self.f.fileno())
            self.f.seek(truncate_at)

    def write(self, rec: dict[str, Any]) -> None:
        from calgraph.estimation.files import to_jsonable

        self.f.write((json.dumps(to_jsonable(rec), sort_keys=True, allow_nan=False) + "\n").encode())
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self) -> None:
        self.f.close()


# ---------------------------------------------------------------------------------------------
# Executors


def _iter_inprocess(tasks: Sequence[Task], fn: Callable[[Task], dict[str, Any]]) -> Iterator[dict[str, Any]]:
    for t in tasks:
        yield fn(t)


def _lost(task: Task, exc: BaseException) -> dict[str, Any]:
    """Record of a task whose worker died (the executor, not the task, raised)."""
    return {
        "task_id": task.task_id,
        "job": task.job,
        "params": task.params,
        "seed": task.seed,
        "repetition": task.repetition,
        "status": "error",
        "error": {"type": type(exc).__name__, "message": str(exc) or repr(exc)},
        "time_s": None,
        "finished_at": time.time(),
        "worker": None,
    }


#: environment of local worker processes: one BLAS/OpenMP thread each, so N workers use N cores
#: (what Dask's nanny does for its workers too).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


@contextlib.contextmanager
def _environ(values: Mapping[str, str]) -> Iterator[None]:
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _iter_processes(
    tasks: Sequence[Task], fn: Callable[[Task], dict[str, Any]], workers: int
) -> Iterator[dict[str, Any]]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn: fresh interpreters (no inherited threads or locks) that read WORKER_ENV at start-up;
    # the pool starts its processes during the submits, inside the environment block.
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        with _environ(WORKER_ENV):
            futures = {pool.submit(fn, t): t for t in tasks}
        try:
            for fut in as_completed(futures):
                exc = fut.exception()
                yield _lost(futures[fut], exc) if exc is not None else fut.result()
        finally:
            for fut in futures:
                fut.cancel()


@contextlib.contextmanager
def _dask_client(workers: int, scheduler: str | None, processes: bool) -> Iterator[Any]:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:
        raise InputError("the dask executor needs dask.distributed: pip install 'calgraph[dist]'") from exc
    if scheduler:
        try:
            client = Client(scheduler, timeout=10)
        except OSError as exc:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {exc}", field="--scheduler") from exc
        with client:
            yield client
        return
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=processes,
            protocol="tcp://",  # also for threads (processes=False), so the scheduler is on loopback TCP
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=40,  # logging.ERROR
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def _iter_dask(
    tasks: Sequence[Task],
    fn: Callable[[Task], dict[str, Any]],
    workers: int,
    scheduler: str | None,
    processes: bool,
) -> Iterator[dict[str, Any]]:
    from dask.distributed import as_completed

    with _dask_client(workers, scheduler, processes) as client:
        futures = {client.submit(fn, t, key=f"calgraph-task-{t.task_id}", pure=False): t for t in tasks}
        try:
            for fut in as_completed(list(futures)):
                if fut.status == "error":
                    yield _lost(futures[fut], fut.exception())
                else:
                    yield fut.result()
        finally:
            client.cancel(list(futures))


# ---------------------------------------------------------------------------------------------
# Sweep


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
    try:
        if not todo:
            stream: Iterable[dict[str, Any]] = ()
        elif executor == "inprocess":
            stream = _iter_inprocess(todo, task_fn)
        elif executor == "processes":
            stream = _iter_processes(todo, task_fn, workers)
        else:
            stream = _iter_dask(todo, task_fn, workers, scheduler, processes)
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
        progress=progress,
        on_record=on_record,
    )
    by_id = {r["task_id"]: r for r in report.records}
    return [by_id[t.task_id] for t in spec_tasks]


def comparable(records: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Records without the :data:`TIMING_FIELDS`, sorted by task id (equal for every executor)."""
    return sorted(({k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in records), key=lambda r: r["task_id"])


# ---------------------------------------------------------------------------------------------
# Summary


def _group_key_value(v: Any) -> Any:
    return canonical_json(v) if isinstance(v, (list, dict)) else v


def _sort_key(v: Any) -> tuple[int, Any]:
    if isinstance(v, bool) or v is None:
        return (0, str(v))
    if isinstance(v, (int, float)):
        return (1, v)
    return (2, str(v))


def default_group_by(records: Sequence[Mapping[str, Any]]) -> list[str]:
    """The parameters whose values differ between records (the swept axes), plus ``job`` if several."""
    keys: list[str] = []
    for r in records:
        for k in r.get("params", {}):
            if k not in keys:
                keys.append(k)
    varying = [k for k in keys if len({canonical_json(r.get("params", {}).get(k)) for r in records}) > 1]
    if len({r.get("job") for r in records}) > 1:
        varying.insert(0, "job")
    return varying


def _values(r: Mapping[str, Any]) -> dict[str, Any]:
    """A record's result fields and its timings, in one mapping."""
    return {**(r.get("result") or {}), **(r.get("timings") or {})}


def default_metrics(records: Sequence[Mapping[str, Any]]) -> list[str]:
    """Numeric result fields (then timings), in first-seen order."""
    names: list[str] = []
    for r in records:
        for k, v in _values(r).items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in names:
                names.append(k)
    return names


def summarize(
    records: Sequence[Mapping[str, Any]],
    group_by: Sequence[str] | None = None,
    metrics: Sequence[str] | None = None,
) -> tuple[list[str], list[str], list[dict[str, Any]]]:
    """Median and 90th percentile of each metric per group of parameter values.

    Parameters
    ----------
    records
        Batch records (see :func:`run_task`).
    group_by
        Parameter names (or ``job``, ``seed``) to group by; default: the parameters that vary.
    metrics
        Result fields; default: every numeric one.

    Returns
    -------
    (group_by, metrics, rows)
        Each row: the group values, ``n`` (records), ``failed``, and ``<metric>_median``,
        ``<metric>_p90`` (None where the group has no finite value). Percentiles are numpy's
        linear interpolation. Rows are sorted by group values.
    """
    group_by = list(default_group_by(records) if group_by is None else group_by)
    metrics = list(default_metrics(records) if metrics is None else metrics)
    known_params = {k for r in records for k in r.get("params", {})} | {"job", "seed", "repetition"}
    for g in group_by:
        if g not in known_params:
            raise InputError(
                f"no parameter {g!r} in the records (they have: {', '.join(sorted(known_params))})", field="--group-by"
            )
    known_metrics = {k for r in records for k in _values(r)}
    for m in metrics:
        if m not in known_metrics:
            raise InputError(
                f"no result field {m!r} in the records (they have: {', '.join(sorted(known_metrics))})",
                field="--metrics",
            )

    def value(r: Mapping[str, Any], g: str) -> Any:
        return r.get(g) if g in ("job", "seed", "repetition") else r.get("params", {}).get(g)

    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault(tuple(_group_key_value(value(r, g)) for g in group_by), []).append(r)
    rows = []
    for key in sorted(groups, key=lambda k: tuple(_sort_key(v) for v in k)):
        rs = groups[key]
        row: dict[str, Any] = dict(zip(group_by, key, strict=True))
        row["n"] = len(rs)
        row["failed"] = sum(1 for r in rs if r.get("status") != "ok")
        for m in metrics:
            vals = np.array(
                [
                    float(v)
                    for r in rs
                    if r.get("status") == "ok"
                    for v in [_values(r).get(m)]
                    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                ]
            )
            row[f"{m}_median"] = float(np.median(vals)) if vals.size else None
            row[f"{m}_p90"] = float(np.percentile(vals, 90)) if vals.size else None
        rows.append(row)
    return group_by, metrics, rows


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def markdown_table(group_by: Sequence[str], metrics: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> str:
    """A markdown table of :func:`summarize` rows: group columns, n, failed, median and p90 per metric."""
    cols = [*group_by, "n", "failed"] + [f"{m}_{s}" for m in metrics for s in ("median", "p90")]
    heads = [*group_by, "n", "failed"] + [f"{m} {s}" for m in metrics for s in ("median", "p90")]
    lines = ["| " + " | ".join(heads) + " |", "|" + "|".join(" --- " for _ in heads) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(row.get(c)) for c in cols) + " |")
    return "\n".join(lines)


def plot_metric(
    records: Sequence[Mapping[str, Any]],
    x: str,
    metric: str,
    out: str | os.PathLike[str],
    *,
    by: Sequence[str] = (),
    log: bool = True,
    title: str | None = None,
) -> Path:
    """Plot the median (line) and 10-90 % band of ``metric`` against parameter ``x`` (e.g. error vs noise).

    One line per combination of the ``by`` parameters. Written atomically as a PNG.

    Raises
    ------
    InputError
        ``x`` is not a numeric parameter of the records.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    group_by = [x, *by]
    _, _, rows = summarize(records, group_by, [metric])
    if not rows or not all(isinstance(r[x], (int, float)) and not isinstance(r[x], bool) for r in rows):
        raise InputError(f"the x axis {x!r} must be a numeric parameter", field="--plot-x")
    lines: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for row in rows:
        lines.setdefault(tuple(row[b] for b in by), []).append(row)
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
    for key, rs in lines.items():
        xs, med, lo, hi = [], [], [], []
        for r in rs:
            vals = [
                float(v)
                for rec in records
                if rec.get("status") == "ok"
                and rec.get("params", {}).get(x) == r[x]
                and all(_group_key_value(rec.get("params", {}).get(b)) == r[b] for b in by)
                for v in [_values(rec).get(metric)]
                if isinstance(v, (int, float)) and math.isfinite(v)
            ]
            if not vals:
                continue
            xs.append(float(r[x]))
            med.append(float(np.median(vals)))
            lo.append(float(np.percentile(vals, 10)))
            hi.append(float(np.percentile(vals, 90)))
        label = ", ".join(f"{b}={v}" for b, v in zip(by, key, strict=True)) or metric
        (ln,) = ax.plot(xs, med, "o-", label=label)
        ax.fill_between(xs, lo, hi, color=ln.get_color(), alpha=0.2)
    ax.set_xlabel(x)
    ax.set_ylabel(f"{metric} (median, 10-90 % band)")
    if log:
        from matplotlib.ticker import NullFormatter

        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())  # minor labels overlap on short decades
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title(title or f"{metric} vs {x}")
    fig.tight_layout()
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png")
    finally:
        plt.close(fig)
    from calgraph.estimation.files import write_atomic

    out = write_atomic(out, buf.getvalue(), field="--plot")
    return out
