"""Jobs: a subcommand becomes a task function in one place (resolve_job); every job then takes the function path."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import pytest

from calgraph.estimation import batch
from calgraph.estimation.batch import jobs
from calgraph.estimation.errors import InputError


def _typed_handeye(*, seed: int, stations: int = 10, method: str = "graph") -> dict[str, Any]:
    """Stands in for a typed subcommand function: the subcommand's options as keywords, its result dict."""
    return {"n_stations": stations, "method": method, "error_X": {"rot_deg": 0.01 * seed}, "solve_time_s": 0.5}


def test_resolve_job_is_the_one_place_a_subcommand_becomes_a_function(monkeypatch: pytest.MonkeyPatch) -> None:
    def resolve(name: str) -> Callable[..., Mapping[str, Any]] | None:
        return _typed_handeye if name == "handeye" else None

    monkeypatch.setattr(jobs, "resolve_job", resolve)
    spec = batch.parse_spec(
        {"job": "handeye", "params": {"stations": 8}, "axes": {"method": ["graph", "tsai"]}, "seeds": [0, 1]}
    )
    recs = batch.run_sweep(spec).records
    assert [r["status"] for r in recs] == ["ok"] * 4
    for r in recs:
        assert r["result"] == {"n_stations": 8, "method": r["params"]["method"], "error_X.rot_deg": 0.01 * r["seed"]}
        assert r["timings"] == {"solve_time_s": 0.5}
    # the spec is checked against the function's signature, before anything runs
    for raw, field in [
        ({"job": "handeye", "params": {"statons": 8}}, "params.statons"),
        ({"job": "handeye", "axes": {"seed": [1, 2]}}, "axes.seed"),
        ({"job": "batch"}, "job"),
    ]:
        with pytest.raises(InputError) as e:
            batch.parse_spec(raw)
        assert e.value.field == field


def test_registry_and_module_function_jobs_do_not_ask_resolve_job(monkeypatch: pytest.MonkeyPatch) -> None:
    asked: list[str] = []
    monkeypatch.setattr(jobs, "resolve_job", lambda name: asked.append(name))
    batch.parse_spec({"job": "linear_fit"})
    batch.parse_spec({"job": "calgraph.estimation.batch.trials:linear_fit_trial"})
    assert asked == []
    with pytest.raises(InputError):
        batch.parse_spec({"job": "no_such_job"})
    assert asked == ["no_such_job"]
