"""Faults while writing (issue 16.3): a failed write is exit 2 naming the file and leaves no file behind.

A full disk (a small tmpfs: root can mount one; skipped with the reason otherwise), a read-only
folder (a read-only tmpfs, or a folder without write permission for other users), a parent that
is a file, a folder as the output, names over the 255-byte limit; two runs writing the same
``--out`` at once; a closed stdout pipe (exit 141, no traceback). The signal tests are in
``test_cli_json_contract.py``.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import temp_name, write_atomic
from calgraph.estimation.state import SharedState
from calgraph.estimation.state.rerun_sink import open_recording, read_entity_rows

ROOT = Path(__file__).resolve().parents[3]
SPEC = """job: linear_fit
axes:
  noise_sigma: [0.1, 0.2]
seeds: [0, 1]
"""


@contextlib.contextmanager
def _mounted(folder: Path, options: str) -> Iterator[Path]:
    folder.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {r.stderr.strip() or r.returncode}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


@pytest.fixture
def full_disk(tmp_path: Path) -> Iterator[Path]:
    """A 32 KiB tmpfs: a recording or a plot does not fit."""
    with _mounted(tmp_path / "full", "size=32k") as d:
        yield d


@pytest.fixture
def read_only(tmp_path: Path) -> Iterator[Path]:
    """A read-only folder: a read-only tmpfs as root, else a folder without write permission."""
    if os.geteuid() == 0:
        with _mounted(tmp_path / "ro", "ro,size=64k") as d:
            yield d
        return
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    try:
        yield d
    finally:
        d.chmod(0o755)


def _fill(path: Path) -> None:
    """Fill the file system of ``path`` to the last byte."""
    with open(path, "wb", buffering=0) as f:
        for size in (4096, 512, 1):
            with contextlib.suppress(OSError):
                while True:
                    f.write(b"\0" * size)


def _results(cli, tmp_path: Path) -> Path:
    (tmp_path / "spec.yaml").write_text(SPEC)
    r = cli("batch", "spec.yaml", "--results", "r.jsonl", "--quiet")
    assert r.code == 0, r.stderr
    return tmp_path / "r.jsonl"


def _error(r, code: int = 2) -> str:
    assert r.code == code, r.stderr
    assert "Traceback" not in r.stderr
    obj = json.loads(r.stdout)
    assert obj["exit_code"] == code
    return str(obj["error"])


def test_full_disk_recording_is_an_error_and_leaves_no_file(cli, full_disk):
    r = cli("cluster", "--out", str(full_disk / "c.rrd"), "--json")
    assert "no space left on the device" in _error(r)
    assert os.listdir(full_disk) == []  # neither c.rrd nor its temporary file


def test_full_disk_plot_and_markdown_keep_the_old_file(cli, tmp_path, full_disk):
    results = _results(cli, tmp_path)
    (full_disk / "old.md").write_text("old")
    _fill(full_disk / "fill")
    r = cli("batch-summary", str(results), "--markdown", str(full_disk / "old.md"), "--json")
    err = _error(r)
    assert "old.md" in err and "[--markdown]" in err and "no space left on the device" in err
    r = cli("batch-summary", str(results), "--plot", str(full_disk / "p.png"), "--linear", "--json")
    assert "no space left on the device" in _error(r)
    assert sorted(os.listdir(full_disk)) == ["fill", "old.md"]
    assert (full_disk / "old.md").read_text() == "old"


@pytest.mark.parametrize("option", ["--out", "--markdown", "--plot", "--save-range", "--write"])
def test_read_only_folder_fails_before_the_run(cli, tmp_path, read_only, option):
    argv = {
        "--out": ["cluster", "--out", str(read_only / "c.rrd")],
        "--markdown": ["batch-summary", "RESULTS", "--markdown", str(read_only / "s.md")],
        "--plot": ["batch-summary", "RESULTS", "--plot", str(read_only / "p.png")],
        "--save-range": ["range", "--save-range", str(read_only / "r.npy"), "--out", "x.rrd"],
        "--write": ["posegraph", "--write", str(read_only / "g.g2o"), "--out", "x.rrd"],
    }[option]
    if "RESULTS" in argv:
        argv[argv.index("RESULTS")] = str(_results(cli, tmp_path))
    r = cli(*argv, "--json")
    err = _error(r)
    assert f"[{option}]" in err and ("read-only file system" in err or "permission denied" in err), err
    assert os.listdir(read_only) == []
    assert not list(tmp_path.glob("*.partial")) and not list(tmp_path.glob(".*.partial"))
    assert not (tmp_path / "x.rrd").exists()  # the run stopped before it wrote anything


@pytest.mark.parametrize(
    ("make", "says"),
    [
        (lambda d: d / "afile" / "c.rrd", "is not a directory"),
        (lambda d: d / "adir.rrd", "is a directory"),
        (lambda d: d / ("n" * 300 + ".rrd"), "file name too long"),
        (lambda d: d / "nope" / "c.rrd", "does not exist"),
    ],
    ids=["parent_is_a_file", "out_is_a_directory", "name_300_chars", "no_parent"],
)
def test_bad_out_fails_before_the_run(cli, tmp_path, make, says):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir.rrd").mkdir()
    r = cli("cluster", "--out", str(make(tmp_path)), "--json")
    assert says in _error(r)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir.rrd", "afile"]


@pytest.mark.parametrize("option", ["--markdown", "--plot"])
def test_over_long_output_names_in_batch_summary(cli, tmp_path, option):
    results = _results(cli, tmp_path)
    name = "n" * 300 + (".md" if option == "--markdown" else ".png")
    r = cli("batch-summary", str(results), option, name, "--json")
    err = _error(r)
    assert f"[{option}]" in err and "file name too long" in err, err
    assert "nnnn...(" in err and len(err) < 300  # the name is shortened in the message


def test_write_atomic_names_a_write_into_a_file_parent(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(InputError, match="is not a directory|does not exist"):
        write_atomic(tmp_path / "f" / "out.txt", "data", field="--write")


def test_temporary_names_are_unique_per_run(tmp_path):
    names = {temp_name(tmp_path / "x.rrd") for _ in range(200)}
    assert len(names) == 200
    assert all(n.name.startswith(f".x.rrd.{os.getpid()}.") and n.name.endswith(".partial") for n in names)
    long = temp_name(tmp_path / ("n" * 250 + ".rrd"))
    assert len(long.name) <= 255


def test_two_recordings_of_the_same_out_in_one_process_never_share_a_file(tmp_path):
    out = tmp_path / "same.rrd"
    a, b = SharedState(), SharedState()
    sa, sb = open_recording("t", out=out), open_recording("t", out=out)
    assert sa._partial != sb._partial
    a.add_sink(sa)
    b.add_sink(sb)
    for k in range(5):
        a.set_time(step=k)
        a.scalar("posegraph/cost", float(k))
    for k in range(9):
        b.set_time(step=k)
        b.scalar("posegraph/cost", float(k))
    b.close()  # the slower run finishes first, the other renames its own file over it
    assert read_entity_rows(out)["/posegraph/cost"] == 9
    a.close()
    assert read_entity_rows(out)["/posegraph/cost"] == 5
    assert [p.name for p in tmp_path.iterdir()] == ["same.rrd"]


def test_an_incomplete_recording_is_refused_and_removed(tmp_path):
    """The completeness check: a recording whose file went away under the writer never gets the final name."""
    out = tmp_path / "cut.rrd"
    state = SharedState()
    sink = open_recording("t", out=out)
    state.add_sink(sink)
    state.scalar("posegraph/cost", 1.0)
    sink.rec.flush()
    sink._partial.unlink()
    with pytest.raises(InputError, match="incomplete"):
        state.close()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_two_concurrent_runs_writing_the_same_out(tmp_path):
    """Two ``calgraph cluster --out same.rrd`` at once: both succeed, the file decodes, no temporary file is left."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    argv = [sys.executable, "-m", "calgraph", "cluster", "--out", "same.rrd", "--quiet", "--json"]
    procs = [
        subprocess.Popen(
            [*argv, "--seed", str(s)], cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
        )
        for s in (0, 1)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1] for o in outs]
    assert [p.name for p in tmp_path.iterdir()] == ["same.rrd"]
    rows = read_entity_rows(tmp_path / "same.rrd")
    assert rows and all(v > 0 for v in rows.values())


@pytest.mark.parametrize("argv", [["datasets", "list"], ["datasets", "list", "--json"]], ids=["text", "json"])
def test_a_closed_stdout_pipe_is_a_quiet_exit_141(tmp_path, argv):
    """``calgraph datasets list | head -0``: the reader is gone before the result is printed."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r_fd, w_fd = os.pipe()
    os.close(r_fd)  # nobody reads: the first write raises BrokenPipeError (SIGPIPE is ignored by Python)
    try:
        p = subprocess.run(
            [sys.executable, "-m", "calgraph", *argv], stdout=w_fd, stderr=subprocess.PIPE, env=env, timeout=60
        )
    finally:
        os.close(w_fd)
    assert p.returncode == 141, p.stderr
    assert b"Traceback" not in p.stderr and b"Exception ignored" not in p.stderr, p.stderr


def test_a_truncated_recording_has_no_footer(tmp_path):
    """Rerun's footer check (what ``rerun rrd verify`` reports as 'Missing RRD footer') on a file cut in half."""
    from calgraph.estimation.state.rerun_sink import _check_complete

    out = tmp_path / "whole.rrd"
    state = SharedState()
    state.add_sink(open_recording("t", out=out))
    state.points("world/points", np.random.default_rng(0).normal(size=(200, 3)))
    state.close()
    _check_complete(out, out, None)  # complete: no error
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(out.read_bytes()[: out.stat().st_size // 2])
    with pytest.raises(InputError, match="incomplete"):
        _check_complete(cut, cut, None)


@pytest.mark.parametrize(("interrupt", "code"), [(KeyboardInterrupt, 130), (None, 143)], ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_that_became_another_error_is_still_an_interrupt(cli, tmp_path, monkeypatch, interrupt, code):
    """Ctrl-C while gtsam's C extension imports surfaces as ``ImportError: initialization failed``."""
    from calgraph.estimation import cli as cli_pkg
    from calgraph.estimation.cli import range as range_cli

    sig = interrupt() if interrupt is not None else cli_pkg._Terminated()

    def run(args, ctx):
        try:
            raise sig
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr(range_cli, "run", run)
    r = cli("range", "--json")
    assert r.code == code and "Traceback" not in r.stderr
    assert json.loads(r.stdout)["exit_code"] == code
    assert list(tmp_path.iterdir()) == []
