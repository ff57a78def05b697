"""``--json`` keeps its contract on every failure (issue 16.5), and internal errors say they are bugs (16.1).

Each failure class, with and without ``--json``: the exit code, one line on stderr naming what went wrong
and, with ``--json`` only, exactly one JSON object ``{"command", "error", "exit_code"}`` on stdout
(``command`` when it is known). A failed or interrupted run leaves no recording, final or partial.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from calgraph.estimation.cli import range as range_cli
from calgraph.estimation.errors import InputError

ROOT = Path(__file__).resolve().parents[3]


def _one_object(stdout: str) -> dict[str, Any]:
    """The single JSON object that must make up all of stdout."""
    lines = stdout.splitlines()
    assert len(lines) == 1, stdout
    obj = json.loads(lines[0])
    assert isinstance(obj, dict)
    return obj


def _check(r: Any, *, code: int, command: str | None, says: str, as_json: bool) -> None:
    """Exit ``code``, ``says`` in the last stderr line, and the JSON object (only) with ``--json``."""
    assert r.code == code, (r.stdout, r.stderr)
    last = r.stderr.strip().splitlines()[-1]
    assert says in last, r.stderr
    assert last.startswith(f"calgraph {command}:" if command else "calgraph:"), last
    if not as_json:
        assert r.stdout == ""
        return
    obj = _one_object(r.stdout)
    assert obj["exit_code"] == code
    assert says in obj["error"]
    if command is None:
        assert set(obj) == {"error", "exit_code"}
    else:
        assert obj == {"command": command, "error": obj["error"], "exit_code": code}


#: argparse usage errors: argv, the subcommand (None: not known), a phrase of the message
USAGE: list[tuple[tuple[str, ...], str | None, str]] = [
    (("posegraph", "--bogus"), "posegraph", "unrecognized arguments: --bogus (see calgraph posegraph --help)"),
    (("plan", "--join", "square"), "plan", "argument --join: invalid choice: 'square'"),
    (("range", "--iterations", "x"), "range", "argument --iterations: invalid int value: 'x'"),
    (("range", "--bind", "127.0.0.1"), "range", "--bind needs --serve"),
    (("nosuchjob",), None, "argument COMMAND: invalid choice: 'nosuchjob'"),
    ((), None, "no command given"),
    (("--quiet",), None, "unrecognized arguments: --quiet"),
]


@pytest.mark.parametrize("as_json", [False, True], ids=["text", "json"])
@pytest.mark.parametrize(("argv", "command", "says"), USAGE, ids=[" ".join(u[0]) or "none" for u in USAGE])
def test_usage_errors_exit_2_with_one_json_object(cli, argv, command, says, as_json):
    r = cli(*argv, *(["--json"] if as_json else []))
    if not argv and as_json:  # `calgraph --json`: the top level has no --json, but it was asked for
        says = "unrecognized arguments: --json"
    _check(r, code=2, command=command, says=says, as_json=as_json)
    assert "Traceback" not in r.stderr


def test_json_is_seen_in_its_unambiguous_abbreviation_and_not_after_double_dash(cli):
    r = cli("range", "--bogus", "--jso")
    _check(r, code=2, command="range", says="--bogus", as_json=True)
    after = cli("posegraph", "--bogus", "--", "--json")
    assert after.code == 2 and after.stdout == ""


def test_help_and_version_still_exit_0_on_stdout(cli):
    r = cli("range", "--help", "--json")
    assert r.code == 0 and r.stdout.startswith("usage: calgraph range")
    v = cli("--version")
    assert v.code == 0 and v.stdout.startswith("calgraph ")


@pytest.mark.parametrize("as_json", [False, True], ids=["text", "json"])
def test_clean_errors_keep_their_exit_code(cli, tmp_path, as_json):
    r = cli("range", "--input", "nope.npz", *(["--json"] if as_json else []))
    _check(r, code=2, command="range", says="nope.npz", as_json=as_json)
    assert not list(tmp_path.glob("*range.rrd*"))


def _raising(exc: BaseException) -> Any:
    def run(args: Any, ctx: Any) -> dict[str, Any]:
        ctx.log("started")  # the recording is open by now: its partial file exists
        assert list(Path.cwd().glob(".range.rrd.*.partial"))
        raise exc

    return run


@pytest.mark.parametrize("as_json", [False, True], ids=["text", "json"])
def test_internal_error_prints_traceback_and_says_it_is_a_bug(cli, tmp_path, monkeypatch, as_json):
    monkeypatch.setattr(range_cli, "run", _raising(ZeroDivisionError("float division by zero")))
    r = cli("range", *(["--json"] if as_json else []))
    says = "internal error (this is a bug, please report it): ZeroDivisionError: float division by zero"
    _check(r, code=1, command="range", says=says, as_json=as_json)
    assert "Traceback (most recent call last)" in r.stderr and "raise exc" in r.stderr
    assert not list(tmp_path.glob("*range.rrd*")), list(tmp_path.iterdir())


def test_internal_error_without_message_names_its_type(cli, monkeypatch):
    monkeypatch.setattr(range_cli, "run", _raising(KeyError()))
    r = cli("range", "--json")
    assert r.json["error"] == "internal error (this is a bug, please report it): KeyError"


def test_input_errors_subclassing_value_error_stay_clean_errors(cli, monkeypatch):
    # InputError is also a ValueError: it must be reported as bad input (2), never as a bug
    monkeypatch.setattr(range_cli, "run", _raising(InputError("bad", path="x.npz", line=3)))
    r = cli("range", "--json")
    _check(r, code=2, command="range", says="x.npz:3: bad", as_json=True)
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("as_json", [False, True], ids=["text", "json"])
def test_keyboard_interrupt_exits_130_and_removes_the_partial_recording(cli, tmp_path, monkeypatch, as_json):
    monkeypatch.setattr(range_cli, "run", _raising(KeyboardInterrupt()))
    r = cli("range", *(["--json"] if as_json else []))
    _check(r, code=130, command="range", says="interrupted", as_json=as_json)
    assert "Traceback" not in r.stderr
    assert not list(tmp_path.glob("*range.rrd*"))


@pytest.mark.parametrize("as_json", [False, True], ids=["text", "json"])
def test_sigterm_in_process_exits_143_and_restores_the_handler(cli, tmp_path, monkeypatch, as_json):
    def run(args: Any, ctx: Any) -> dict[str, Any]:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler interrupts this
        raise AssertionError("SIGTERM was not delivered")

    def outer(signum: int, frame: Any) -> None:  # the embedding program's handler: replaced during the run
        raise AssertionError("the CLI's SIGTERM handler was not in place")

    monkeypatch.setattr(range_cli, "run", run)
    previous = signal.signal(signal.SIGTERM, outer)
    try:
        r = cli("range", *(["--json"] if as_json else []))
        assert signal.getsignal(signal.SIGTERM) is outer
    finally:
        signal.signal(signal.SIGTERM, previous)
    _check(r, code=143, command="range", says="terminated (SIGTERM)", as_json=as_json)
    assert not list(tmp_path.glob("*range.rrd*"))


def test_an_ignored_sigterm_stays_ignored(cli, monkeypatch):
    seen: list[int] = []

    def run(args: Any, ctx: Any) -> dict[str, Any]:
        seen.append(1)
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
        return {}

    monkeypatch.setattr(range_cli, "run", run)
    previous = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        r = cli("range", "--json")
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert r.code == 0 and seen == [1], r.stderr


def test_a_failure_after_the_result_prints_no_second_object(cli, monkeypatch):
    import calgraph.estimation.cli as cli_module

    def broken(*args: Any) -> list[str]:
        raise RuntimeError("listing outputs broke")

    monkeypatch.setattr(cli_module, "output_paths", broken)
    r = cli("datasets", "list", "--json")
    assert r.code == 1
    assert "datasets" in _one_object(r.stdout)  # the result, and nothing after it
    assert r.stderr.strip().splitlines()[-1] == (
        "calgraph datasets: internal error (this is a bug, please report it): RuntimeError: listing outputs broke"
    )


def _wait_for(folder: Path, pattern: str, proc: subprocess.Popen[str], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    path = folder / pattern
    while not list(folder.glob(pattern)):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"{path} did not appear"
        time.sleep(0.05)


@pytest.mark.parametrize(
    ("sig", "code", "says", "as_json"),
    [(signal.SIGINT, 130, "interrupted", True), (signal.SIGTERM, 143, "terminated (SIGTERM)", True)],
    ids=["SIGINT", "SIGTERM"],
)
@pytest.mark.slow
def test_signals_stop_a_real_run_cleanly(tmp_path, sig, code, says, as_json):
    """In a subprocess (the text form of both is checked in-process above)."""
    # 40 frames of 320x240 render for about 30 s: the signal arrives mid-run
    argv = [sys.executable, "-m", "calgraph", "range", "--size", "320x240", "--frames", "40", "--save-range", "r.npy"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [*argv, *(["--json"] if as_json else [])],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a shell's background job may start with SIGINT ignored; the user's terminal never does
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        _wait_for(tmp_path, ".range.rrd.*.partial", proc, 60)
        time.sleep(1.0)  # into the rendering
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == code, err
    assert err.strip().splitlines()[-1] == f"calgraph range: {says}", err
    assert "Traceback" not in err
    if as_json:
        assert _one_object(out) == {"command": "range", "error": says, "exit_code": code}
    else:
        assert out == ""
    assert list(tmp_path.iterdir()) == []  # neither the recording (final or partial) nor --save-range
