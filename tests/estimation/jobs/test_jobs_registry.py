"""The jobs as library functions: complete keyword signatures, own checks, and the CLI's results."""

from __future__ import annotations

import argparse
import inspect
import math
from pathlib import Path
from typing import Any

import pytest

from calgraph.datasets.cluster_synth import make_blobs
from calgraph.estimation.cli import COMMANDS, _load
from calgraph.estimation.errors import InputError
from calgraph.estimation.files import to_jsonable
from calgraph.estimation.jobs import JOBS, job_function
from calgraph.estimation.state import SharedState

EXAMPLES = Path(__file__).resolve().parents[3] / "datasets" / "examples"
#: what the CLI adds around a job's result
ENVELOPE = ("command", "seed", "time_s", "recording")


def test_every_subcommand_has_a_job_function():
    assert list(JOBS) == list(COMMANDS)
    with pytest.raises(InputError):
        job_function("nosuchjob")


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_the_signature_is_the_cli_options_with_their_defaults(name):
    fn = job_function(name)
    params = inspect.signature(fn).parameters
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in params.values())
    assert {"seed", "state", "log", "progress"} <= set(params)
    assert params["seed"].default == 0
    parser = argparse.ArgumentParser()
    _load(name).add_arguments(parser)
    for action in parser._actions:
        if action.dest == "help":
            continue
        assert action.dest in params, f"{name}: no keyword {action.dest!r}"
        expected = inspect.Parameter.empty if action.required else action.default
        assert params[action.dest].default == expected, f"{name}: default of {action.dest!r}"


def _direct(result: dict[str, Any]) -> Any:
    return to_jsonable({k: v for k, v in result.items() if not k.endswith("time_s") and k != "timings_s"})


def _printed(json: dict[str, Any]) -> Any:
    return {k: v for k, v in json.items() if k not in ENVELOPE and not k.endswith("time_s") and k != "timings_s"}


def test_cluster_called_directly_returns_what_the_cli_prints(cli, tmp_path):
    f = tmp_path / "pts.csv"
    f.write_text("\n".join(",".join(map(str, p)) for p in make_blobs(seed=3).points))
    r = cli(
        "cluster", "--input", str(f), "--grid", "15", "--max-centers", "3", "--seed", "4", "--json", "--out", "c.rrd"
    )
    assert r.code == 0, r.stderr
    state = SharedState()
    direct = job_function("cluster")(input=str(f), grid="15", max_centers=3, seed=4, state=state)
    assert _direct(direct) == _printed(r.json)
    assert state.writes_under("perception/cluster")  # the writers went to the given state


def test_plan_called_directly_returns_what_the_cli_prints(cli):
    r = cli("plan", "--input", str(EXAMPLES / "plan_moving.json"), "--frames", "10", "--json", "--quiet")
    assert r.code == 0, r.stderr
    direct = job_function("plan")(input=str(EXAMPLES / "plan_moving.json"), frames=10)
    assert _direct(direct) == _printed(r.json)


def test_handeye_called_directly_returns_what_the_cli_prints(cli):
    r = cli("handeye", "--stations", "8", "--method", "tsai", "--seed", "2", "--json", "--out", "h.rrd")
    assert r.code == 0, r.stderr
    messages: list[str] = []
    direct = job_function("handeye")(stations=8, method="tsai", seed=2, log=messages.append)
    assert _direct(direct) == _printed(r.json)
    assert messages and messages[0].startswith("handeye: 8 stations")


def test_datasets_called_directly_returns_what_the_cli_prints(cli):
    r = cli("datasets", "--kind", "planning", "--json")
    assert job_function("datasets")(kind="planning") == _printed(r.json)


@pytest.mark.parametrize(
    "name, params, field",
    [
        ("handeye", {"method": "bogus"}, "--method"),
        ("handeye", {"input": "a.json", "dataset": "handeye_synth"}, "--dataset"),
        ("handeye", {"stations": 8.5}, "--stations"),
        ("cluster", {"norm": 3}, "--norm"),
        ("cluster", {"dump_mountain": "yes"}, "--dump-mountain"),
        ("range", {"frames": "5"}, "--frames"),
        ("posegraph", {"optimizer": "newton"}, "--optimizer"),
        ("plan", {"speed": math.nan, "algorithm": "fastest"}, "--algorithm"),
        ("mapmerge", {"robust": "tukey"}, "--robust"),
        ("batch", {"spec": "s.json", "executor": "cloud"}, "--executor"),
        ("datasets", {"action": "show"}, "action"),
        ("demo", {"seed": 1.5}, "--seed"),
    ],
)
def test_job_functions_check_their_parameters(name, params, field):
    with pytest.raises(InputError) as exc:
        job_function(name)(**params)
    assert exc.value.field == field
