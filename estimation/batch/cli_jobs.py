"""calgraph subcommands as batch jobs, run through their command line (until they are typed calls).

A task of a subcommand runs ``calgraph NAME ... --seed SEED --json --quiet`` in-process (under a lock:
``sys.stdout`` is process-global) and parses the JSON it prints. :func:`cli_job` is what
:func:`calgraph.estimation.batch.jobs.resolve_job` returns for a subcommand; the spec's parameters are
checked by the subcommand's own parser (:meth:`CliJob.check_spec`) before any task runs.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import json
import os
import tempfile
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from calgraph.estimation.batch.spec import SweepSpec, canonical_json
from calgraph.estimation.errors import CalgraphError, InputError

__all__ = ["TaskError", "CliJob", "cli_job"]


def _is_cli_job(job: str) -> bool:
    from calgraph.estimation.cli import COMMANDS

    return job in COMMANDS and job not in ("batch", "batch-summary")


@dataclass(frozen=True)
class CliJob:
    """Subcommand ``name`` as a task function: ``CliJob(name)(seed=S, **params)`` -> its result dict."""

    name: str

    def __call__(self, *, seed: int, **params: Any) -> Mapping[str, Any]:
        return _run_cli_task(self.name, params, seed)

    def check_spec(self, spec: SweepSpec) -> None:
        """The subcommand's parser accepts the spec's parameters (checked before any task runs)."""
        _check_cli_job(spec)


def _check_cli_job(spec: SweepSpec) -> None:
    """The subcommand's parser accepts the first task's command line (so a bad option fails early)."""
    where = {k: f"params.{k}" for k in spec.params} | {k: f"axes.{k}" for k in spec.axes}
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


def cli_job(name: str) -> CliJob | None:
    """The task function of subcommand ``name``; None if it is not a subcommand (or is batch/batch-summary)."""
    return CliJob(name) if _is_cli_job(name) else None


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


def _run_cli_task(job: str, params: Mapping[str, Any], seed: int) -> Mapping[str, Any]:
    from calgraph.estimation import cli

    mod = importlib.import_module(cli.COMMANDS[job])
    records = getattr(mod, "RECORDS", True)
    with _CLI_LOCK, tempfile.TemporaryDirectory(prefix="calgraph-batch-") as tmp:
        out, err = io.StringIO(), io.StringIO()
        rrd = os.path.join(tmp, f"{job}.rrd")
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(_cli_argv(job, params, seed, records, rrd))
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
