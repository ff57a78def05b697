"""Executors agree: in-process, local processes and Dask (local and existing clusters) give identical records."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest
from batch_helpers import linear_fit_spec as _spec
from test_batch_trials import closed_form_line

from calgraph.estimation import batch


@pytest.mark.slow
def test_40_handeye_trials_inprocess_and_on_a_dask_local_cluster_give_identical_records() -> None:
    pytest.importorskip("dask.distributed")
    spec = batch.parse_spec(
        {
            "job": "handeye_trial",
            "params": {"n_stations": 10, "trans_mm": 1.0},
            "axes": {"rot_deg": [0.05, 0.2]},
            "seeds": {"start": 0, "count": 20},
        }
    )
    ref = batch.run_sweep(spec)
    assert ref.n_tasks == ref.n_ran == 40 and ref.n_failed == 0
    dask = batch.run_sweep(spec, executor="dask", workers=2)
    assert batch.comparable(dask.records) == batch.comparable(ref.records)
    assert all(set(r["timings"]) == {"solve_time_s"} for r in ref.records)
    me = f":{os.getpid()}"
    assert len({r["worker"] for r in dask.records}) == 2  # two workers, neither is this process
    assert not any(r["worker"].endswith(me) for r in dask.records)
    # the sweep means something: 4x the rotation noise, about 4x the median rotation error of X
    _, _, rows = batch.summarize(ref.records, ["rot_deg"], ["X_rot_err_deg"])
    assert 2.5 < rows[1]["X_rot_err_deg_median"] / rows[0]["X_rot_err_deg_median"] < 6


def test_inprocess_processes_and_dask_give_identical_records() -> None:
    pytest.importorskip("dask.distributed")
    spec = _spec()  # 40 trials
    ref = batch.run_sweep(spec)
    assert ref.n_tasks == ref.n_ran == 40 and ref.n_failed == 0
    for rec in ref.records:  # and they are right: the closed form
        p = rec["params"]
        b1, b0 = closed_form_line(rec["seed"], p["n_points"], p["noise_sigma"], 2.0, -1.0)
        assert rec["result"]["slope"] == pytest.approx(b1, rel=1e-9)
        assert rec["result"]["intercept"] == pytest.approx(b0, rel=1e-9, abs=1e-12)
    dask = batch.run_sweep(spec, executor="dask", workers=2)
    procs = batch.run_sweep(spec, executor="processes", workers=2)
    assert batch.comparable(dask.records) == batch.comparable(ref.records)
    assert batch.comparable(procs.records) == batch.comparable(ref.records)
    # they really ran elsewhere: in worker processes, not in this one
    me = f":{os.getpid()}"
    assert {r["worker"] for r in ref.records} == {ref.records[0]["worker"]} and ref.records[0]["worker"].endswith(me)
    assert not any(r["worker"].endswith(me) for r in dask.records + procs.records)


def test_cli_on_an_existing_dask_cluster_matches_inprocess(tmp_path: Path, cli: Any) -> None:
    distributed = pytest.importorskip("dask.distributed")
    spec = {"job": "linear_fit", "axes": {"noise_sigma": [0.1, 1.0]}, "seeds": {"start": 0, "count": 6}}
    (tmp_path / "s.json").write_text(json.dumps(spec))
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        addr = cluster.scheduler_address
        assert addr.startswith("tcp://127.0.0.1:")
        r = cli("batch", "s.json", "--scheduler", addr, "--results", "dask.jsonl", "--json", "--quiet")
    assert r.code == 0, r.stderr
    assert r.json["executor"] == "dask" and r.json["ran"] == 12
    ref = cli("batch", "s.json", "--results", "ref.jsonl", "--json", "--quiet")
    assert ref.json["executor"] == "inprocess"
    got = batch.comparable(batch.read_results(tmp_path / "dask.jsonl"))
    assert got == batch.comparable(batch.read_results(tmp_path / "ref.jsonl"))
    bad = cli("batch", "s.json", "--scheduler", "127.0.0.1:8786", "--results", "x.jsonl")
    assert bad.code == 2 and "--scheduler" in bad.stderr
