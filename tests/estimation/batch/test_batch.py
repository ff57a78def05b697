"""Jobs: failures are records, module:function and CLI-subcommand jobs, timings and error locations.

(Named test_batch.py: ``test_batch:timed_task`` is a job name the tests run and assert.)"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest
from batch_helpers import linear_fit_spec as _spec

from calgraph.estimation import batch
from calgraph.estimation.errors import InputError


def test_failed_task_is_recorded_and_the_sweep_goes_on(tmp_path: Path) -> None:
    spec = _spec(axes={"n_points": [1, 10, 2]}, params={}, seeds=[0, 1, 2])
    out = tmp_path / "r.jsonl"
    rep = batch.run_sweep(spec, results=out)
    assert rep.n_tasks == 9 and rep.n_failed == 3
    recs = batch.read_results(out)
    assert len(recs) == 9
    bad = [r for r in recs if r["status"] == "error"]
    assert {r["params"]["n_points"] for r in bad} == {1}
    assert all(r["error"]["type"] == "DegenerateError" and "at least 2" in r["error"]["message"] for r in bad)
    good = [r for r in recs if r["status"] == "ok"]
    assert {r["params"]["n_points"] for r in good} == {2, 10}
    # with 2 points the line passes through both: zero residual
    assert all(r["result"]["residual_rms"] < 1e-12 for r in good if r["params"]["n_points"] == 2)


def timed_task(*, seed: int, fail_on: int = -1) -> dict[str, Any]:
    """A ``module:function`` task for the tests: reports a timing, fails on one seed."""
    if seed == fail_on:
        raise ZeroDivisionError("seed chosen to fail")
    return {"value": seed * 0.5, "solver": {"iterations": seed, "solve_time_s": time.perf_counter()}}


def test_module_function_jobs_timings_and_error_location() -> None:
    spec = batch.parse_spec({"job": "test_batch:timed_task", "params": {"fail_on": 2}, "seeds": [0, 1, 2, 3]})
    a, b = batch.run_sweep(spec).records, batch.run_sweep(spec).records
    ok = [r for r in a if r["status"] == "ok"]
    assert len(ok) == 3
    for r in ok:
        assert r["result"] == {"value": r["seed"] * 0.5, "solver.iterations": r["seed"]}
        assert set(r["timings"]) == {"solver.solve_time_s"}
    assert [r["timings"] for r in a if "timings" in r] != [r["timings"] for r in b if "timings" in r]
    assert batch.comparable(a) == batch.comparable(b)  # the timings are excluded
    (err,) = [r for r in a if r["status"] == "error"]
    assert err["seed"] == 2 and err["error"]["type"] == "ZeroDivisionError"
    assert err["error"]["where"].startswith("test_batch.py:") and err["error"]["where"].endswith("(timed_task)")
    assert "solver.solve_time_s" in batch.default_metrics(a)
    with pytest.raises(InputError) as e:
        batch.parse_spec({"job": "test_batch:no_such_function"})
    assert e.value.field == "job"


def test_map_tasks_with_a_function_object_on_worker_processes() -> None:
    runs = [({"fail_on": 3}, seed) for seed in range(6)]
    seen: list[str] = []
    here = batch.map_tasks(timed_task, runs, on_record=lambda r: seen.append(r["task_id"]))
    there = batch.map_tasks(timed_task, runs, executor="processes", workers=2)
    assert [r["seed"] for r in here] == [r["seed"] for r in there] == list(range(6))
    assert batch.comparable(here) == batch.comparable(there)
    assert sorted(seen) == sorted(r["task_id"] for r in here)
    assert here[0]["job"] == "test_batch:timed_task" and here[3]["status"] == "error"
    assert [r["result"]["value"] for r in there if r["status"] == "ok"] == [0.0, 0.5, 1.0, 2.0, 2.5]


def test_a_cli_subcommand_swept_gives_what_the_cli_prints(tmp_path: Path, cli: Any) -> None:
    spec = {"job": "handeye", "params": {"stations": 8}, "axes": {"method": ["graph", "tsai"]}, "seeds": [0, 1]}
    (tmp_path / "h.json").write_text(json.dumps(spec))
    r = cli("batch", "h.json", "--json", "--quiet")
    assert r.code == 0, r.stderr
    assert r.json["ran"] == 4 and r.json["failed"] == 0
    recs = {(x["params"]["method"], x["seed"]): x for x in batch.read_results(tmp_path / "h.jsonl")}
    for (method, seed), rec in recs.items():
        direct = cli("handeye", "--stations", "8", "--method", method, "--seed", str(seed), "--json", "--out", "d.rrd")
        assert direct.code == 0
        for k in ("rot_deg", "trans_mm"):
            assert rec["result"][f"error_X.{k}"] == direct.json["error_X"][k]
        assert rec["result"]["method"] == method and rec["result"]["n_stations"] == 8
    assert not list(tmp_path.glob("handeye*.rrd"))  # the sweep wrote no recordings of its own
    # a failing subcommand is a record with the calgraph error type
    (tmp_path / "bad.json").write_text(json.dumps({"job": "handeye", "params": {"stations": 2}}))
    bad = cli("batch", "bad.json", "--json", "--quiet")
    assert bad.code == 0 and bad.json["failed"] == 1
    (rec,) = batch.read_results(tmp_path / "bad.jsonl")
    assert rec["error"]["type"] == "DegenerateError" and "at least 3" in rec["error"]["message"]
