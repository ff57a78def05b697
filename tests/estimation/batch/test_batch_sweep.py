"""Sweeps: resume after an interruption or a kill repeats nothing, map_tasks keeps order, repetitions."""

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
from batch_helpers import linear_fit_spec as _spec

from calgraph.estimation import batch
from calgraph.estimation.batch.trials import linear_fit_trial
from calgraph.estimation.errors import InputError

ROOT = Path(__file__).resolve().parents[3]


class _Stop(Exception):
    pass


def test_resume_after_interruption_runs_only_the_missing_tasks(tmp_path: Path) -> None:
    spec = _spec()
    out = tmp_path / "r.jsonl"
    seen: list[str] = []

    def stop_after_7(rec: dict[str, Any]) -> None:
        seen.append(rec["task_id"])
        if len(seen) == 7:
            raise _Stop

    with pytest.raises(_Stop):
        batch.run_sweep(spec, results=out, on_record=stop_after_7)
    first = out.read_bytes()
    assert len(first.splitlines()) == 7
    with pytest.raises(InputError, match="--resume"):
        batch.run_sweep(spec, results=out)

    ran: list[str] = []

    def counting(task: batch.Task) -> dict[str, Any]:
        ran.append(task.task_id)
        return batch.run_task(task)

    rep = batch.run_sweep(spec, results=out, resume=True, task_fn=counting)
    assert rep.n_skipped == 7 and rep.n_ran == 33 == len(ran)
    assert not set(ran) & set(seen)  # finished tasks were not re-run
    lines = out.read_bytes()
    assert lines.startswith(first)  # and their records were kept as written
    ids = [json.loads(line)["task_id"] for line in lines.splitlines()]
    assert len(ids) == len(set(ids)) == 40
    assert set(ids) == {t.task_id for t in batch.expand(spec)}
    assert batch.comparable(rep.records) == batch.comparable(batch.run_sweep(spec).records)
    again = batch.run_sweep(spec, results=out, resume=True, task_fn=counting)
    assert again.n_ran == 0 and len(ran) == 33


def test_cli_killed_part_way_then_resume_completes(tmp_path: Path, cli: Any) -> None:
    spec = {"job": "linear_fit", "params": {"n_points": 100_000}, "seeds": {"start": 0, "count": 150}}
    (tmp_path / "mc.json").write_text(json.dumps(spec))
    out = tmp_path / "mc.jsonl"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "calgraph", "batch", "mc.json", "--quiet"],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and out.read_bytes().count(b"\n") >= 5:
                break
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read() if proc.stderr else ""
    before = out.read_bytes()
    n_before = before.count(b"\n")
    assert 5 <= n_before < 150
    # a kill can also tear the last line: simulate one on top of the real kill
    complete = before[: before.rfind(b"\n") + 1]
    out.write_bytes(complete + b'{"task_id": "0123456789abcdef", "stat')
    assert len(batch.read_results(out)) == complete.count(b"\n")

    r = cli("batch", "mc.json", "--resume", "--json", "--quiet")
    assert r.code == 0, r.stderr
    n_done = complete.count(b"\n")
    assert r.json["skipped"] == n_done and r.json["ran"] == 150 - n_done and r.json["failed"] == 0
    after = out.read_bytes()
    assert after.startswith(complete) and after.endswith(b"\n")
    recs = [json.loads(line) for line in after.splitlines()]
    ids = [rec["task_id"] for rec in recs]
    assert len(ids) == len(set(ids)) == 150
    assert {rec["seed"] for rec in recs} == set(range(150))
    # the resumed records come from a different process than the killed one's
    assert {rec["worker"] for rec in recs[:n_done]}.isdisjoint({rec["worker"] for rec in recs[n_done:]})


def test_map_tasks_keeps_the_order_of_runs() -> None:
    runs = [({"noise_sigma": s, "n_points": 6}, seed) for seed in (5, 1, 3) for s in (0.5, 0.05)]
    recs = batch.map_tasks("linear_fit", runs)
    assert [(r["params"]["noise_sigma"], r["seed"]) for r in recs] == [(p["noise_sigma"], s) for p, s in runs]
    direct = [linear_fit_trial(seed=s, **p) for p, s in runs]
    assert [r["result"] for r in recs] == direct


def test_repetitions_rerun_the_same_pure_task(tmp_path: Path) -> None:
    rep = batch.run_sweep(_spec(seeds=[3], repetitions=3), results=tmp_path / "r.jsonl")
    assert rep.n_tasks == 12 and len({r["task_id"] for r in rep.records}) == 12
    for sigma in (0.01, 0.1, 1.0, 3.0):
        runs = [r for r in rep.records if r["params"]["noise_sigma"] == sigma]
        assert sorted(r["repetition"] for r in runs) == [0, 1, 2]
        assert all(r["result"] == runs[0]["result"] for r in runs)
