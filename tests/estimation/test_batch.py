"""Batch sweeps: executors agree, resume after a kill repeats nothing, failures are records, specs are checked."""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from test_trials import closed_form_line

from calgraph.estimation import batch
from calgraph.estimation.errors import InputError
from calgraph.estimation.trials import linear_fit_trial

ROOT = Path(__file__).resolve().parents[2]


def _spec(**over: Any) -> batch.SweepSpec:
    raw: dict[str, Any] = {
        "job": "linear_fit",
        "params": {"n_points": 25},
        "axes": {"noise_sigma": [0.01, 0.1, 1.0, 3.0]},
        "seeds": {"start": 0, "count": 10},
    }
    raw.update(over)
    return batch.parse_spec(raw)


def test_expand_is_the_cartesian_product_with_stable_ids() -> None:
    spec = _spec(axes={"noise_sigma": [0.1, 1.0], "slope": [1, 2, 3]}, seeds=[4, 9], repetitions=2)
    tasks = batch.expand(spec)
    assert len(tasks) == spec.n_tasks == 2 * 3 * 2 * 2
    combos = {(t.params["noise_sigma"], t.params["slope"], t.seed, t.repetition) for t in tasks}
    assert combos == {(n, s, seed, r) for n in (0.1, 1.0) for s in (1, 2, 3) for seed in (4, 9) for r in (0, 1)}
    assert all(t.params["n_points"] == 25 for t in tasks)
    assert len({t.task_id for t in tasks}) == len(tasks)
    # ids are a function of the task only: same in a new expansion, independent of key order
    assert [t.task_id for t in batch.expand(spec)] == [t.task_id for t in tasks]
    t0 = tasks[0]
    assert batch.task_id("linear_fit", dict(reversed(list(t0.params.items()))), t0.seed) == t0.task_id
    # raising repetitions keeps the ids of repetition 0
    one = {t.task_id for t in batch.expand(_spec(axes=spec.axes, seeds=[4, 9]))}
    assert one == {t.task_id for t in tasks if t.repetition == 0}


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


def test_results_file_torn_tail_and_corruption(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    spec = _spec(seeds=[0, 1])
    batch.run_sweep(spec, results=out)
    good = out.read_bytes()
    out.write_bytes(good + b'{"task_id": "ab')
    assert len(batch.read_results(out)) == 8
    rep = batch.run_sweep(spec, results=out, resume=True)
    assert rep.n_ran == 0 and out.read_bytes() == good  # the torn tail was cut off
    lines = good.splitlines(keepends=True)
    out.write_bytes(b"".join(lines[:3]) + b"{not json\n" + b"".join(lines[3:]))
    with pytest.raises(InputError) as e:
        batch.read_results(out)
    assert e.value.line == 4 and e.value.path == str(out)


@pytest.mark.parametrize(
    ("raw", "field"),
    [
        ({"params": {}}, "job"),
        ({"job": "no_such_job"}, "job"),
        ({"job": "linear_fit", "axes": {"noise_sigma": []}}, "axes.noise_sigma"),
        ({"job": "linear_fit", "axes": {"noise_sigma": 0.1}}, "axes.noise_sigma"),
        ({"job": "linear_fit", "axes": {"noise_sigma": [1, 1]}}, "axes.noise_sigma"),
        ({"job": "linear_fit", "axes": {"sigma": [1, 2]}}, "axes.sigma"),
        ({"job": "linear_fit", "params": {"n_pts": 3}}, "params.n_pts"),
        ({"job": "linear_fit", "params": {"slope": 1}, "axes": {"slope": [1, 2]}}, "axes.slope"),
        ({"job": "linear_fit", "seeds": {"start": 0, "count": 0}}, "seeds.count"),
        ({"job": "linear_fit", "seeds": {"begin": 0}}, "seeds.begin"),
        ({"job": "linear_fit", "seeds": [1, -2]}, "seeds"),
        ({"job": "linear_fit", "repetitions": 0}, "repetitions"),
        ({"job": "linear_fit", "reps": 2}, "reps"),
        ({"job": "datasets", "params": {"knd": "x"}}, "params.knd"),
        ({"job": "datasets", "params": {"seed": 3}}, "params.seed"),
    ],
)
def test_spec_errors_name_the_field(raw: dict[str, Any], field: str) -> None:
    with pytest.raises(InputError) as e:
        batch.parse_spec(raw, path="sweep.yaml")
    assert e.value.field == field and e.value.path == "sweep.yaml"
    assert f"[{field}]" in str(e.value)


def test_yaml_and_json_specs_load_the_same(tmp_path: Path) -> None:
    pytest.importorskip("yaml")
    (tmp_path / "s.yaml").write_text(
        "job: linear_fit\nparams: {n_points: 8}\naxes:\n  noise_sigma: [0.1, 1.0]\nseeds: {start: 3, count: 2}\n"
    )
    (tmp_path / "s.json").write_text(
        json.dumps(
            {"job": "linear_fit", "params": {"n_points": 8}, "axes": {"noise_sigma": [0.1, 1.0]}, "seeds": [3, 4]}
        )
    )
    a, b = batch.load_spec(tmp_path / "s.yaml"), batch.load_spec(tmp_path / "s.json")
    assert [t.task_id for t in batch.expand(a)] == [t.task_id for t in batch.expand(b)]
    (tmp_path / "bad.yaml").write_text("job: linear_fit\naxes:\n  noise_sigma: [1, 2\n")
    with pytest.raises(InputError) as e:
        batch.load_spec(tmp_path / "bad.yaml")
    assert e.value.line is not None and e.value.path.endswith("bad.yaml")


def test_summary_medians_and_p90_match_the_statistics_module(tmp_path: Path, cli: Any) -> None:
    spec = _spec(axes={"noise_sigma": [0.01, 1.0], "n_points": [1, 5, 50]}, params={}, seeds={"start": 0, "count": 11})
    recs = batch.run_sweep(spec, results=tmp_path / "r.jsonl").records
    group_by, metrics, rows = batch.summarize(recs, metrics=["slope_err"])
    assert group_by == ["noise_sigma", "n_points"] and len(rows) == 6
    for row in rows:
        grp = [
            r
            for r in recs
            if r["params"]["noise_sigma"] == row["noise_sigma"] and r["params"]["n_points"] == row["n_points"]
        ]
        assert row["n"] == 11
        if row["n_points"] == 1:
            assert row["failed"] == 11 and row["slope_err_median"] is None
            continue
        vals = [r["result"]["slope_err"] for r in grp]
        assert row["slope_err_median"] == pytest.approx(statistics.median(vals), rel=1e-12)
        p90 = statistics.quantiles(vals, n=10, method="inclusive")[8]
        assert row["slope_err_p90"] == pytest.approx(p90, rel=1e-12)
    # error grows with noise (the slope error is proportional to sigma for the same draws)
    by = {(r["noise_sigma"], r["n_points"]): r for r in rows}
    assert by[(1.0, 50)]["slope_err_median"] == pytest.approx(100 * by[(0.01, 50)]["slope_err_median"], rel=1e-9)

    r = cli(
        "batch-summary",
        str(tmp_path / "r.jsonl"),
        "--metrics",
        "slope_err",
        "--group-by",
        "noise_sigma,n_points",
        "--plot",
        "err.png",
        "--markdown",
        "t.md",
        "--json",
    )
    assert r.code == 0, r.stderr
    assert (tmp_path / "err.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (tmp_path / "t.md").read_text()
    assert table.splitlines()[0] == "| noise_sigma | n_points | n | failed | slope_err median | slope_err p90 |"
    assert len(table.splitlines()) == 2 + 6
    bad = cli("batch-summary", str(tmp_path / "r.jsonl"), "--group-by", "sigma")
    assert bad.code == 2 and "--group-by" in bad.stderr


def test_map_tasks_keeps_the_order_of_runs() -> None:
    runs = [({"noise_sigma": s, "n_points": 6}, seed) for seed in (5, 1, 3) for s in (0.5, 0.05)]
    recs = batch.map_tasks("linear_fit", runs)
    assert [(r["params"]["noise_sigma"], r["seed"]) for r in recs] == [(p["noise_sigma"], s) for p, s in runs]
    direct = [linear_fit_trial(seed=s, **p) for p, s in runs]
    assert [r["result"] for r in recs] == direct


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


def test_repetitions_rerun_the_same_pure_task(tmp_path: Path) -> None:
    rep = batch.run_sweep(_spec(seeds=[3], repetitions=3), results=tmp_path / "r.jsonl")
    assert rep.n_tasks == 12 and len({r["task_id"] for r in rep.records}) == 12
    for sigma in (0.01, 0.1, 1.0, 3.0):
        runs = [r for r in rep.records if r["params"]["noise_sigma"] == sigma]
        assert sorted(r["repetition"] for r in runs) == [0, 1, 2]
        assert all(r["result"] == runs[0]["result"] for r in runs)


def test_a_results_file_has_one_writer(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    spec = _spec(seeds=[0])
    second: list[Any] = []

    def start_another(rec: dict[str, Any]) -> None:
        if not second:
            with pytest.raises(InputError, match="in use") as e:
                batch.run_sweep(spec, results=out, resume=True)
            second.append(e.value)

    batch.run_sweep(spec, results=out, on_record=start_another)
    assert second and len(batch.read_results(out)) == 4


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
