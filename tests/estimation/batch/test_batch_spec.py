"""Sweep specs: expansion into tasks with stable ids, field-naming errors, YAML and JSON alike."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from batch_helpers import linear_fit_spec as _spec

from calgraph.estimation import batch
from calgraph.estimation.errors import InputError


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


def test_spec_keys_misplaced_or_unknown_say_where_they_belong() -> None:
    with pytest.raises(InputError) as e:
        batch.parse_spec({"job": "linear_fit", "count": 5}, path="sweep.yaml")
    assert e.value.field == "count"
    assert "it belongs inside seeds; accepted at the top level: job, params, axes, seeds, repetitions" in str(e.value)
    with pytest.raises(InputError) as e:
        batch.parse_spec({"job": "linear_fit", "seeds": {"count": 2, "repetitions": 3}}, path="sweep.yaml")
    assert e.value.field == "seeds.repetitions" and "belongs at the top level" in str(e.value)
    with pytest.raises(InputError, match=r"unknown key 'repetition' \(did you mean 'repetitions'\?\)"):
        batch.parse_spec({"job": "linear_fit", "repetition": 3}, path="sweep.yaml")
