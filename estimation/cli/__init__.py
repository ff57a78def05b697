"""The ``calgraph`` command line: one thin module per subcommand over :mod:`calgraph.estimation.jobs`.

Each subcommand's module (``estimation/cli/<name>.py``) defines

- ``HELP``: one line for ``calgraph --help``;
- ``add_arguments(parser)``: the job's own options (it imports what its choices need, so that
  ``calgraph --help`` imports no estimator);
- ``run(args, ctx) -> dict``: calls the job's library function (:data:`calgraph.estimation.jobs.JOBS`)
  with ``vars(args)`` and returns its result;
- optionally ``RECORDS = False`` for jobs that write no recording, ``SEEDED = False`` for jobs without
  randomness (no ``--seed``), ``QUICK_EXIT = True`` for jobs whose process may end without the
  interpreter's teardown once everything is written (see :func:`run_cli`), ``format_human(result) -> str``
  (the result on stdout, without output paths), and ``OUTPUTS`` (result keys naming files the job wrote
  besides :data:`OUTPUT_KEYS`);
  every output path is printed once at the end, on stderr.

The recording's blueprint comes from :data:`calgraph.estimation.state.layout.VIEWS`.
Common options: ``--seed`` (not on jobs with ``SEEDED = False``), ``--out``, ``--spawn``, ``--serve``
(with ``--bind``, ``--web-port``, ``--grpc-port``), ``--json``, ``--quiet``. Streams: the result
(text, or one JSON object with ``--json``) on stdout; progress, messages and errors on stderr
(``--quiet`` keeps only errors there).
Exit codes: 0 success, 2 bad input or usage, 3 degenerate or unobservable problem, 4 solver failure,
130 Ctrl-C, 143 SIGTERM, 141 the reader of stdout went away (``| head``; quietly), 1 internal error
(a bug; with its traceback). On every failure: one line on
stderr and, with ``--json``, one object ``{"command", "error", "exit_code"}`` on stdout (see :func:`main`).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import inspect
import json
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Iterable, Iterator, Sequence
from types import ModuleType
from typing import Any, NoReturn, TypeVar

import numpy as np

from calgraph.estimation.errors import CalgraphError
from calgraph.estimation.files import to_jsonable
from calgraph.estimation.jobs.context import RunContext
from calgraph.estimation.state.store import SharedState

__all__ = ["main", "build_parser", "run_cli", "call_job", "check_option_values", "JobContext", "COMMANDS"]

#: subcommand -> module defining it. Order is the order in ``--help``.
COMMANDS: dict[str, str] = {
    "demo": "calgraph.estimation.cli.demo",
    "datasets": "calgraph.estimation.cli.datasets",
    "range": "calgraph.estimation.cli.range",
    "cluster": "calgraph.estimation.cli.cluster",
    "handeye": "calgraph.estimation.cli.handeye",
    "handeye-plan": "calgraph.estimation.cli.handeye_plan",
    "posegraph": "calgraph.estimation.cli.posegraph",
    "plan": "calgraph.estimation.cli.plan",
    "batch": "calgraph.estimation.cli.batch",
    "batch-summary": "calgraph.estimation.cli.batch_summary",
    "mapmerge": "calgraph.estimation.cli.mapmerge",
}

T = TypeVar("T")


class _UsageError(Exception):
    """A command-line usage error (raised by :class:`_Parser` instead of exiting, so that ``main`` reports it)."""

    exit_code = 2

    def __init__(self, prog: str, message: str) -> None:
        self.prog = prog
        self.message = message
        super().__init__(f"{message} (see {prog} --help)")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 2 (reported by :func:`main`, also under ``--json``)."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(self.prog, message)


class _Terminated(KeyboardInterrupt):
    """SIGTERM, stopped like Ctrl-C (a :class:`KeyboardInterrupt`, so every clean-up for Ctrl-C runs)."""


#: what a subcommand's ``run`` gets besides its arguments (the jobs' run context)
JobContext = RunContext


def _log_stderr(message: str) -> None:
    """Progress and diagnostics, to stderr (stdout holds only the result)."""
    print(message, file=sys.stderr, flush=True)


def _progress_stderr(iterable: Iterable[T], *, total: int | None = None, desc: str = "") -> Iterator[T]:
    """A tqdm progress bar on stderr."""
    from tqdm import tqdm

    yield from tqdm(iterable, total=total, desc=desc, disable=False, file=sys.stderr, leave=False)


def call_job(name: str, args: argparse.Namespace, ctx: RunContext, **extra: Any) -> dict[str, Any]:
    """Call subcommand ``name``'s library function with the parsed options it takes (``vars(args)``)."""
    from calgraph.estimation.jobs import job_function

    fn = job_function(name)
    params = inspect.signature(fn).parameters
    own = {k: v for k, v in vars(args).items() if k in params and k not in ("state", "log", "progress")}
    return fn(**own, state=ctx.state, log=ctx.log_fn, progress=ctx.progress_fn, **extra)


def check_option_values(command: str, values: Iterable[tuple[str, str, Any]], *, path: str | None = None) -> None:
    """Check values given to subcommand ``command``'s options outside its command line (a sweep spec's
    ``params`` and every value of its ``axes``) as its parser would: choices, integers, numbers, switches.

    ``values``: ``(field, option dest, value)``, e.g. ``("axes.optimizer[1]", "optimizer", "bogus")``.
    Raises :class:`~calgraph.estimation.errors.InputError` naming ``path`` and the field; options
    the parser does not know are left to the job's own checks.
    """
    from calgraph.estimation.errors import InputError

    parser = build_parser({command: _load(command)}, command=command)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    actions = {a.dest: a for a in sub.choices[command]._actions}
    for fld, dest, value in values:
        action = actions.get(dest)
        if action is None or value is None:
            continue
        option = action.option_strings[0] if action.option_strings else dest
        if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
            if not isinstance(value, bool):
                raise InputError(f"{option} is a switch: expected true or false, got {value!r}", path=path, field=fld)
            continue
        if action.type is int and (isinstance(value, bool) or not isinstance(value, int)):
            raise InputError(f"{option} expects an integer, got {value!r}", path=path, field=fld)
        if action.type is float and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise InputError(f"{option} expects a number, got {value!r}", path=path, field=fld)
        if action.choices is not None and value not in action.choices:
            listed = ", ".join(map(repr, action.choices))
            raise InputError(f"{option}: invalid choice {value!r} (choose from {listed})", path=path, field=fld)


def _load(name: str) -> ModuleType:
    return importlib.import_module(COMMANDS[name])


def _command_in(argv: Sequence[str]) -> str | None:
    """The subcommand of a command line: its first token that is not an option (no top-level option takes a value)."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(
    modules: dict[str, ModuleType] | None = None, *, command: str | None = None
) -> argparse.ArgumentParser:
    """The full parser; ``modules`` maps subcommand to CLI module (all of :data:`COMMANDS` if None).

    With ``command`` (a name, or "" for none), only that subcommand gets its own options (the others
    are listed by name and help), so that ``calgraph --help`` and every subcommand import only what
    they use.
    """
    modules = modules or {name: _load(name) for name in COMMANDS}
    parser = _Parser(
        prog="calgraph",
        description="Optimisation-centric calibration and estimation for robotics.",
        epilog="The result goes to stdout (text, or one JSON object with --json); progress, messages and the "
        "files written go to stderr. Jobs write a Rerun recording (open it with: rerun FILE.rrd).",
    )
    from calgraph import __version__

    parser.add_argument("--version", action="version", version=f"calgraph {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, mod in modules.items():
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP, epilog=getattr(mod, "FORMATS_DOC", None))
        if command is None or name == command:
            mod.add_arguments(p)
        common = p.add_argument_group("common options")
        if getattr(mod, "SEEDED", True):
            common.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
        if getattr(mod, "RECORDS", True):
            out = common.add_mutually_exclusive_group()
            out.add_argument("--out", metavar="FILE.rrd", help=f"recording to write (default {name}.rrd)")
            out.add_argument("--spawn", action="store_true", help="open a Rerun viewer instead of writing a file")
            out.add_argument(
                "--serve",
                action="store_true",
                help="serve the web viewer instead (on 127.0.0.1 only, unless --bind)",
            )
            common.add_argument(
                "--bind",
                metavar="ADDR",
                help="with --serve: the IP address to listen on (default 127.0.0.1; 0.0.0.0 for every interface)",
            )
            common.add_argument(
                "--web-port", type=int, default=9090, metavar="N", help="with --serve: web viewer port (default 9090)"
            )
            common.add_argument(
                "--grpc-port", type=int, default=9876, metavar="N", help="with --serve: recording port (default 9876)"
            )
        common.add_argument(
            "--json", action="store_true", help="print the result as one JSON object on stdout (instead of text)"
        )
        common.add_argument(
            "--quiet",
            action="store_true",
            help="no progress or messages on stderr (errors still); the result is on stdout",
        )
    return parser


def _json_in(argv: Sequence[str]) -> bool:
    """Whether a command line asks for ``--json`` (read from the tokens, so also when parsing it fails).

    Counts ``--json`` and the prefixes argparse accepts for it alone (``--js``, ``--jso``; ``--j`` is
    ambiguous with ``plan --join``), before a ``--`` that ends the options.
    """
    for a in argv:
        if a == "--":
            return False
        if len(a) >= 4 and "--json".startswith(a):
            return True
    return False


class _Report:
    """How ``main`` reports a failure: one line on stderr and, with ``--json``, one JSON object on stdout."""

    def __init__(self, argv: Sequence[str]) -> None:
        name = _command_in(argv)
        #: the subcommand, once known (from the command line, before parsing it)
        self.command: str | None = name if name in COMMANDS else None
        #: whether the user asked for ``--json``
        self.json = _json_in(argv)
        #: whether the result is already on stdout (a later failure then prints no second object)
        self.result_printed = False

    def fail(self, error: str, exit_code: int, *, line: str | None = None, prefix: str | None = None) -> int:
        """Report a failure; returns ``exit_code``.

        stderr gets ``PREFIX: LINE`` (``LINE`` defaults to ``error``, ``PREFIX`` to ``calgraph COMMAND``);
        with ``--json``, stdout gets ``{"command", "error": error, "exit_code"}`` unless it holds the result.
        """
        prefix = prefix or (f"calgraph {self.command}" if self.command else "calgraph")
        print(f"{prefix}: {error if line is None else line}", file=sys.stderr, flush=True)
        if self.json and not self.result_printed:
            obj: dict[str, Any] = {"command": self.command} if self.command else {}
            obj.update(error=error, exit_code=exit_code)
            print(json.dumps(obj), file=sys.stdout, flush=True)
        return exit_code


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`_Terminated` (a ``KeyboardInterrupt``): a clean stop like Ctrl-C.

    Only in the main thread; an ignored SIGTERM stays ignored, and a handler installed outside Python is
    left alone. A second SIGTERM during the clean-up is ignored; the previous handler is restored after.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGTERM)
    if previous is None or previous is signal.SIG_IGN:
        yield
        return

    def _terminate(signum: int, frame: Any) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise _Terminated

    signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code.

    Every failure ends the same way: a one-line message on stderr and, with ``--json``, exactly one
    JSON object ``{"command", "error", "exit_code"}`` on stdout (``command`` when known): usage errors
    (exit 2), :class:`CalgraphError` (its ``exit_code``), Ctrl-C (130), SIGTERM (143) and internal
    errors (1, after the traceback on stderr). An interrupted or failed run leaves no partial recording.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    report = _Report(argv)
    try:
        with _sigterm_as_interrupt():
            return _main(argv, report)
    except _UsageError as exc:
        return report.fail(str(exc), exc.exit_code, line=f"error: {exc}", prefix=exc.prog)
    except CalgraphError as exc:
        return report.fail(str(exc), exc.exit_code, line=f"error: {exc}")
    except KeyboardInterrupt as exc:
        return _interrupted(report, exc)
    except BrokenPipeError:
        return _stdout_closed()
    except Exception as exc:
        interrupt = _interrupt_behind(exc)
        if interrupt is not None:  # e.g. Ctrl-C during a C extension's import: "ImportError: initialization failed"
            return _interrupted(report, interrupt)
        traceback.print_exc(file=sys.stderr)
        detail = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        return report.fail(f"internal error (this is a bug, please report it): {detail}", 1)


def _interrupted(report: _Report, exc: KeyboardInterrupt) -> int:
    if isinstance(exc, _Terminated):
        return report.fail("terminated (SIGTERM)", 143)
    return report.fail("interrupted", 130)


def _interrupt_behind(exc: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C or SIGTERM that caused ``exc`` (an error raised while handling it), if any."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


#: exit code when the reader of stdout (or stderr) went away, e.g. ``calgraph datasets list | head -1``:
#: 128 + SIGPIPE, what a shell reports for a program killed by the broken pipe
EXIT_BROKEN_PIPE = 128 + 13


def _stdout_closed() -> int:
    """The reader of our output closed the pipe: stop quietly (no traceback, nothing more to write).

    stdout and stderr are pointed at ``/dev/null``, so that the flush at interpreter exit does not
    raise again (Python's documented recipe for SIGPIPE); returns :data:`EXIT_BROKEN_PIPE`.
    """
    devnull = os.open(os.devnull, os.O_WRONLY)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, OSError, ValueError):  # not a real file (captured)
            os.dup2(devnull, stream.fileno())
    os.close(devnull)
    return EXIT_BROKEN_PIPE


def _main(argv: list[str], report: _Report) -> int:
    """:func:`main` without its failure reporting: parse, run the job, print the result."""
    parser = build_parser(command=_command_in(argv) or "")
    try:
        args, extra = parser.parse_known_args(argv)
    except SystemExit as exc:  # --help and --version (errors raise _UsageError)
        return int(exc.code or 0)
    prog = f"calgraph {args.command}" if args.command else parser.prog
    if extra:  # reported by the subcommand, whose --help lists its options
        raise _UsageError(prog, f"unrecognized arguments: {' '.join(extra)}")
    report.json = bool(getattr(args, "json", report.json))
    if args.command is None:
        parser.print_help(sys.stderr)
        raise _UsageError(parser.prog, "no command given")
    report.command = args.command
    mod = _load(args.command)
    if getattr(mod, "RECORDS", True) and not args.serve:
        given = [
            o
            for o, v in (
                ("--bind", args.bind),
                ("--web-port", args.web_port != 9090),
                ("--grpc-port", args.grpc_port != 9876),
            )
            if v
        ]
        if given:
            raise _UsageError(prog, f"{given[0]} needs --serve")
    quiet = bool(args.quiet)
    ctx = RunContext(
        state=SharedState(),
        seed=int(getattr(args, "seed", 0)),
        log_fn=None if quiet else _log_stderr,
        progress_fn=None if quiet else _progress_stderr,
    )
    sink = None
    t0 = time.perf_counter()
    try:
        if getattr(mod, "RECORDS", True):
            from calgraph.estimation.state.layout import GRID, VIEWS
            from calgraph.estimation.state.rerun_sink import make_blueprint, open_recording

            views = VIEWS.get(args.command)
            sink = open_recording(
                args.command,
                out=args.out,
                spawn=args.spawn,
                serve=args.serve,
                bind=args.bind or "127.0.0.1",
                web_port=args.web_port,
                grpc_port=args.grpc_port,
                blueprint=make_blueprint(views, grid=args.command in GRID) if views else None,
                recording_id=f"calgraph-{args.command}-seed{args.seed}",
            )
            ctx.state.add_sink(sink)
        result = mod.run(args, ctx)
        result = dict(result)
        result.setdefault("command", args.command)
        if hasattr(args, "seed"):
            result.setdefault("seed", int(args.seed))
        result.setdefault("time_s", time.perf_counter() - t0)
        serving = sink is not None and bool(args.serve)
        if sink is not None and not serving:
            ctx.state.close()
            if not args.spawn:
                result.setdefault("recording", args.out or f"{args.command}.rrd")
    except BaseException:
        if sink is not None and not sink.closed:
            _abandon_reporting(sink, args.command)
        raise
    if args.json:
        text = json.dumps(to_jsonable(result), allow_nan=False)
    else:
        fmt = getattr(mod, "format_human", None)
        text = fmt(result) if fmt else _format_default(result)
    print(text, file=sys.stdout, flush=True)
    report.result_printed = True
    for path in output_paths(mod, result):
        ctx.log(f"wrote {path}" + (f" (open it with: rerun {path})" if path == result.get("recording") else ""))
    if serving:
        _serve_until_interrupted(ctx, sink)
    global _quick_exit
    _quick_exit = bool(getattr(mod, "QUICK_EXIT", False)) and (sink is None or sink.closed)
    return 0


#: set by a successful run of a subcommand with ``QUICK_EXIT = True`` (read by :func:`run_cli`)
_quick_exit = False


def _serve_until_interrupted(ctx: RunContext, sink: Any) -> None:
    """Keep the web viewer and its data server up until Ctrl-C (or SIGTERM), then stop them."""

    def _interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    server = sink.server
    where = f"{server.bind} ports {server.web_port} (web) and {server.grpc_port} (gRPC)"
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _interrupt) if main_thread else None
    try:
        ctx.log(f"serving the web viewer at {server.viewer_url} (listening on {where}; Ctrl-C to stop)")
        while True:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
        ctx.state.close()


def _abandon_reporting(sink: Any, command: str) -> None:
    """:func:`_abandon`, saying on stderr if that fails (the run's own error is what gets reported)."""
    try:
        _abandon(sink)
    except Exception as exc:
        print(f"calgraph {command}: could not remove the unfinished recording: {exc}", file=sys.stderr)


def _abandon(sink: Any) -> None:
    """Close a failed run's recording without giving it the final name."""
    try:
        sink.rec.disconnect()
    finally:
        if getattr(sink, "server", None) is not None:
            sink.server.stop()
        sink.discard()
        sink.closed = True
        sink.release(cleanup=False)  # a failed run: no SDK clean-up, which could wait on a failed writer


#: result keys that name a file the run wrote (a CLI module's ``OUTPUTS`` adds its own)
OUTPUT_KEYS = ("recording", "plot", "written", "range_file", "markdown_file")


def output_paths(mod: ModuleType, result: dict[str, Any]) -> list[str]:
    """The files a run wrote, in the order of :data:`OUTPUT_KEYS` then the module's ``OUTPUTS``, each once."""
    keys = (*OUTPUT_KEYS, *getattr(mod, "OUTPUTS", ()))
    paths = [str(result[k]) for k in keys if result.get(k)]
    return list(dict.fromkeys(paths))


def _format_default(result: dict[str, Any]) -> str:
    lines = []
    for k, v in result.items():
        if isinstance(v, (list, tuple, np.ndarray)) and np.size(v) > 8:
            v = f"<{np.shape(v)} array>"
        lines.append(f"{k:>20}: {v}")
    return "\n".join(lines)


def run_cli() -> NoReturn:
    """Console-script entry point.

    After a successful run of a subcommand with ``QUICK_EXIT = True`` (its recording closed and
    checked, the result printed), stdout and stderr are flushed and the process ends with
    ``os._exit``: the interpreter's teardown (freeing every module of numpy, scipy and rerun) took
    longer than a small job itself (0.3-1 s here), and there is nothing left for it to do. Every
    other outcome (failures, other subcommands) exits normally.
    """
    code = main()
    if _quick_exit and code == 0:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except (OSError, ValueError):  # the reader went away: the normal exit reports it
            sys.exit(code)
        os._exit(code)
    sys.exit(code)
