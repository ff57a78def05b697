"""Faults during a sweep: dead workers are retried, chunks, no worker outlives its sweep, Ctrl-C then --resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import psutil
import pytest
from batch_helpers import kill_worker_always, kill_worker_once

from calgraph.estimation import batch
from calgraph.estimation.batch.executors import MAX_LOSSES, ChunkSizer

REPO = Path(__file__).resolve().parents[3]


def _pool_children() -> list[psutil.Process]:
    """This process's live descendants that are workers a sweep would have left behind.

    Not multiprocessing's resource tracker: one per parent process, shared by every pool, it ends with
    the parent by design.
    """
    out = []
    for p in psutil.Process().children(recursive=True):
        try:
            if p.status() != psutil.STATUS_ZOMBIE and "resource_tracker" not in " ".join(p.cmdline()):
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def test_chunk_sizer_measures_first_then_fills_chunks_with_the_target_work_but_keeps_a_tail_for_every_worker() -> None:
    s = ChunkSizer(workers=2, target_s=0.25)
    assert [s.size(100), s.size(99)] == [1, 1]  # one task per worker to measure
    s.observe([{"time_s": 0.01}, {"time_s": 0.01}, {"time_s": 0.03}])  # median 10 ms -> 25 tasks = 0.25 s
    assert s.size(98) == 25
    assert s.size(20) == 5  # at most remaining / (2 workers): 20 / 4
    assert s.size(1) == 1
    slow = ChunkSizer(workers=2, target_s=0.25)
    slow.size(10), slow.size(9)
    slow.observe([{"time_s": 2.0}])
    assert slow.size(8) == 1  # tasks longer than the target go one by one
    assert ChunkSizer(workers=2, fixed=7).size(100) == 7 and ChunkSizer(workers=2, fixed=7).size(3) == 3


@pytest.mark.parametrize("chunk_size", [None, 1, 4])
def test_a_task_lost_with_a_killed_worker_is_run_again_not_recorded_as_its_failure(
    tmp_path: Path, chunk_size: int | None
) -> None:
    runs = [({"marker_dir": str(tmp_path), "kill_seed": 5}, s) for s in range(16)]
    recs = batch.map_tasks(kill_worker_once, runs, executor="processes", workers=2, chunk_size=chunk_size)
    assert (tmp_path / "killed-5").exists()  # the worker really was killed once
    assert [r["status"] for r in recs] == ["ok"] * 16
    assert [r["result"]["value"] for r in recs] == [2 * s for s in range(16)]
    killed_pid = int((tmp_path / "killed-5").read_text())
    assert recs[5]["result"]["pid"] != killed_pid  # it ran again, in a new worker
    assert not _pool_children()


def test_a_task_that_always_kills_its_worker_is_given_up_after_max_losses_and_takes_no_other_task_with_it() -> None:
    runs = [({"kill_seed": 3}, s) for s in range(10)]
    recs = batch.map_tasks(kill_worker_always, runs, executor="processes", workers=2)
    assert [r["status"] for r in recs] == ["ok"] * 3 + ["error"] + ["ok"] * 6
    err = recs[3]["error"]
    assert err["type"] == "WorkerDied" and f"died {MAX_LOSSES} times" in err["message"]
    assert [recs[s]["result"]["value"] for s in range(10) if s != 3] == [2 * s for s in range(10) if s != 3]
    assert not _pool_children()


def test_chunked_runs_give_the_records_of_the_in_process_run_and_leave_no_worker() -> None:
    from batch_helpers import linear_fit_spec

    spec = linear_fit_spec()
    ref = batch.comparable(batch.run_sweep(spec).records)
    for size in (None, 3, 100):
        rep = batch.run_sweep(spec, executor="processes", workers=2, chunk_size=size)
        assert batch.comparable(rep.records) == ref
        assert not _pool_children()


def test_dask_reruns_the_chunk_of_a_killed_worker(tmp_path: Path) -> None:
    pytest.importorskip("dask.distributed")
    runs = [({"marker_dir": str(tmp_path), "kill_seed": 2}, s) for s in range(8)]
    recs = batch.map_tasks(kill_worker_once, runs, executor="dask", workers=2)
    assert (tmp_path / "killed-2").exists()
    assert [r["status"] for r in recs] == ["ok"] * 8
    assert [r["result"]["value"] for r in recs] == [2 * s for s in range(8)]


def _batch_cli(spec: Path, results: Path, *extra: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(Path(__file__).parent)])}
    return subprocess.Popen(
        [sys.executable, "-m", "calgraph", "batch", str(spec), "--results", str(results), "--json", *extra],
        cwd=spec.parent,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # a signal to this process only, as `kill PID` sends it (not the terminal's group)
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    ("executor", "sig", "code"),
    [("processes", signal.SIGINT, 130), ("processes", signal.SIGTERM, 143), ("dask", signal.SIGTERM, 143)],
)
def test_a_signal_stops_a_sweep_with_no_worker_left_and_resume_completes_it(
    tmp_path: Path, executor: str, sig: signal.Signals, code: int
) -> None:
    if executor == "dask":
        pytest.importorskip("dask.distributed")
    spec = tmp_path / "sleepy.json"
    spec.write_text(
        json.dumps({"job": "batch_helpers:sleepy", "params": {"sleep_s": 0.2}, "seeds": {"start": 0, "count": 30}})
    )
    results = tmp_path / "sleepy.jsonl"
    proc = _batch_cli(spec, results, "--executor", executor, "--workers", "2")
    parent = psutil.Process(proc.pid)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait for a few records, so the workers are busy
        if results.exists() and len(results.read_text().splitlines()) >= 4:
            break
        time.sleep(0.05)
    else:
        proc.kill()
        pytest.fail("the sweep wrote no records in 60 s")
    workers = parent.children(recursive=True)
    assert workers, "the sweep should run in worker processes"
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert json.loads(out)["exit_code"] == code
    gone, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive, f"workers outlived the sweep: {[p.pid for p in alive]}"
    lines = results.read_text().splitlines()
    done = [json.loads(x) for x in lines]  # every line written is a whole record
    assert 4 <= len(done) < 30 and all(r["status"] == "ok" for r in done)
    proc = _batch_cli(spec, results, "--executor", "processes", "--workers", "2", "--resume")
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    report: dict[str, Any] = json.loads(out)
    assert report["skipped"] == len(done) and report["ran"] == 30 - len(done) and report["failed"] == 0
    recs = [json.loads(x) for x in results.read_text().splitlines()]
    assert sorted(r["seed"] for r in recs) == list(range(30))
    assert all(r["result"]["value"] == 2 * r["seed"] for r in recs)
