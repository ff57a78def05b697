"""Subcommands as tasks: the library function of the subcommand, giving what ``calgraph NAME --json`` prints."""

from __future__ import annotations

import inspect
import pickle
from pathlib import Path
from typing import Any

import pytest

from calgraph.estimation import batch
from calgraph.estimation.batch.jobs import SubcommandTask
from calgraph.estimation.errors import DegenerateError


def test_resolve_job_runs_a_subcommand_like_the_cli(tmp_path: Path, cli: Any) -> None:
    fn = batch.resolve_job("handeye")
    assert isinstance(fn, SubcommandTask) and pickle.loads(pickle.dumps(fn)) == fn
    got = dict(fn(seed=3, stations=8, method="tsai"))
    direct = cli("handeye", "--stations", "8", "--method", "tsai", "--seed", "3", "--json", "--out", "d.rrd")
    assert direct.code == 0
    want = {k: v for k, v in direct.json.items() if k not in ("command", "seed", "time_s", "recording")}
    assert set(got) == set(want)
    assert got["error_X"] == want["error_X"] and got["method"] == "tsai" and got["n_stations"] == 8
    with pytest.raises(DegenerateError) as e:
        fn(seed=0, stations=2)
    assert "at least 3" in str(e.value)


def test_resolve_job_knows_only_the_subcommands_a_sweep_can_run() -> None:
    assert batch.resolve_job("batch") is None and batch.resolve_job("batch-summary") is None
    assert batch.resolve_job("linear_fit") is None and batch.resolve_job("no_such_job") is None
    assert batch.resolve_job("datasets") == SubcommandTask("datasets")


def test_a_subcommand_task_signature_is_its_options_without_the_plumbing() -> None:
    params = inspect.signature(SubcommandTask("handeye")).parameters
    assert {"seed", "stations", "method", "robust_k"} <= set(params)
    assert not {"state", "log", "progress"} & set(params)
