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


# Bounded work (issue 16): every limit is checked before anything is expanded, so each of these
# tests returns at once; before, the first two ran until the machine killed them.

_SMALL = {"job": "linear_fit", "params": {"n_points": 8}, "axes": {"noise_sigma": [0.1, 1.0, 3.0]}}


def _write_yaml(tmp_path: Path, text: str) -> Path:
    pytest.importorskip("yaml")
    p = tmp_path / "s.yaml"
    p.write_text(text)
    return p


def test_ten_million_seeds_fail_fast_naming_the_cap(tmp_path: Path) -> None:
    p = _write_yaml(tmp_path, "job: linear_fit\nseeds: {count: 10000000}\n")
    with pytest.raises(InputError) as e:
        batch.load_spec(p)
    assert e.value.path == str(p) and e.value.field == "seeds"
    msg = str(e.value)
    assert "10000000 tasks (1 axis point(s) x 10000000 seed(s) x 1 repetition(s))" in msg
    assert f"more than the cap of {batch.spec.MAX_TASKS} tasks" in msg and "--max-tasks" in msg


def test_huge_repetitions_fail_fast(tmp_path: Path) -> None:
    p = tmp_path / "s.json"
    p.write_text(json.dumps({**_SMALL, "seeds": [0, 1], "repetitions": 10**400}))
    with pytest.raises(InputError) as e:
        batch.load_spec(p)
    # 3 x 2 x 10^400 = 6e400: printed as its order of magnitude, not 400 digits
    assert e.value.field == "repetitions" and "about 10^400 tasks" in str(e.value)
    with pytest.raises(InputError, match=r"about 10\^20 tasks"):
        batch.parse_spec({"job": "linear_fit", "seeds": {"start": 0, "count": 10**20}})
    with pytest.raises(InputError, match=r"about 10\^19 tasks"):
        batch.parse_spec({"job": "linear_fit", "seeds": {"start": 0, "count": 10**20 - 1}})


def test_max_tasks_is_the_exact_cap() -> None:
    raw = {**_SMALL, "seeds": {"count": 4}}  # 3 x 4 = 12 tasks
    assert batch.parse_spec(raw, max_tasks=12).n_tasks == 12
    with pytest.raises(InputError, match="12 tasks .* more than the cap of 11 tasks"):
        batch.parse_spec(raw, max_tasks=11)
    with pytest.raises(InputError) as e:
        batch.parse_spec(raw, max_tasks=0)
    assert e.value.field == "--max-tasks"
    big = {"job": "linear_fit", "seeds": {"count": batch.spec.MAX_TASKS + 1}}
    with pytest.raises(InputError):
        batch.parse_spec(big)
    assert batch.parse_spec(big, max_tasks=batch.spec.MAX_TASKS + 1).n_tasks == batch.spec.MAX_TASKS + 1


def test_cli_max_tasks_option(cli, tmp_path: Path) -> None:
    (tmp_path / "s.json").write_text(json.dumps({**_SMALL, "seeds": [0, 1]}))  # 6 tasks
    r = cli("batch", "s.json", "--json", "--quiet", "--max-tasks", "5")
    assert r.code == 2 and "more than the cap of 5 tasks" in r.json["error"] and "--max-tasks" in r.json["error"]
    assert not (tmp_path / "s.jsonl").exists()
    r = cli("batch", "s.json", "--json", "--quiet", "--max-tasks", "6")
    assert r.code == 0, r.stderr
    assert r.json["ran"] == 6 and r.json["failed"] == 0
    r = cli("batch", "s.json", "--json", "--quiet", "--max-tasks", "0")
    assert r.code == 2 and "--max-tasks" in r.json["error"]


def test_billion_laughs_is_refused_before_expansion(tmp_path: Path) -> None:
    levels = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for k in range(1, 9):
        prev, cur = chr(ord("a") + k - 1), chr(ord("a") + k)
        levels.append(f"{cur}: &{cur} [" + ", ".join([f"*{prev}"] * 9) + "]")
    p = _write_yaml(tmp_path, "job: linear_fit\nparams:\n" + "".join(f"  {line}\n" for line in levels))
    with pytest.raises(InputError) as e:
        batch.load_spec(p)
    assert e.value.path == str(p) and f"more than {batch.spec.MAX_SPEC_ALIASES} YAML aliases" in str(e.value)
    # lines 4-11 hold 9 aliases each: the 33rd is on line 7
    assert e.value.line == 7


def test_few_aliases_load_like_the_expanded_spec(tmp_path: Path) -> None:
    p = _write_yaml(
        tmp_path, "job: linear_fit\nparams: {n_points: &n 8}\naxes:\n  noise_sigma: &s [0.1, 1.0]\nseeds: [*n]\n"
    )
    a = batch.load_spec(p)
    b = batch.parse_spec({**_SMALL, "axes": {"noise_sigma": [0.1, 1.0]}, "seeds": [8]})
    assert [t.task_id for t in batch.expand(a)] == [t.task_id for t in batch.expand(b)]


def test_alias_expansion_and_recursion_limits(tmp_path: Path) -> None:
    # 30 aliases (within the limit) of a 10000-value list: 300k values once expanded
    base = "[" + ", ".join(["0"] * 10_000) + "]"
    p = _write_yaml(tmp_path, f"job: linear_fit\nparams:\n  a: &a {base}\n  b: [" + ", ".join(["*a"] * 30) + "]\n")
    with pytest.raises(InputError, match=f"more than the limit of {batch.spec.MAX_SPEC_VALUES} values"):
        batch.load_spec(p)
    p = _write_yaml(tmp_path, "job: linear_fit\nparams:\n  a: &a [1, *a]\n")
    with pytest.raises(InputError, match="contains itself"):
        batch.load_spec(p)


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_nesting_depth_is_limited(tmp_path: Path, suffix: str) -> None:
    if suffix == ".yaml":
        pytest.importorskip("yaml")
    for depth in (20_000, batch.spec.MAX_SPEC_DEPTH):  # beyond Python's recursion limit, and just over ours
        p = tmp_path / f"deep{suffix}"
        # the top-level mapping and params are 2 levels: this nests depth + 1 deep
        p.write_text('{"job": "linear_fit", "params": {"x": ' + "[" * (depth - 1) + "]" * (depth - 1) + "}}")
        with pytest.raises(InputError) as e:
            batch.load_spec(p)
        assert e.value.path == str(p)
        assert f"nested deeper than the limit of {batch.spec.MAX_SPEC_DEPTH}" in str(e.value)


def test_check_nesting_boundary() -> None:
    from calgraph.estimation.files import check_nesting

    nested: list[object] = []
    for _ in range(9):
        nested = [nested]  # 10 levels
    check_nesting(nested, max_depth=10)
    with pytest.raises(InputError, match="limit of 9"):
        check_nesting(nested, max_depth=9)
    shared = [0] * 5
    check_nesting([shared, shared], max_nodes=13)  # 1 + 2 x (1 + 5) values
    with pytest.raises(InputError, match="limit of 12 values"):
        check_nesting([shared, shared], max_nodes=12)


def test_spec_file_size_and_numbers_are_limited(tmp_path: Path) -> None:
    p = tmp_path / "big.json"
    p.write_text(json.dumps({"job": "linear_fit", "seeds": list(range(200_000))}))  # about 1.3 MB
    assert p.stat().st_size > batch.spec.MAX_SPEC_BYTES
    with pytest.raises(InputError, match=f"larger than the limit of {batch.spec.MAX_SPEC_BYTES} bytes") as e:
        batch.load_spec(p)
    assert e.value.path == str(p)
    p = tmp_path / "long.json"
    p.write_text('{"job": "linear_fit", "repetitions": ' + "9" * 5000 + "}")
    with pytest.raises(InputError, match="invalid JSON") as e:
        batch.load_spec(p)
    assert e.value.path == str(p)


def test_unreadable_spec_files_name_the_file(tmp_path: Path) -> None:
    (tmp_path / "d.yaml").mkdir()
    (tmp_path / "b.json").write_bytes(b"\xff\xfe{}")
    for name, words in (("d.yaml", "is a directory; expected a sweep spec"), ("b.json", "not UTF-8 text")):
        with pytest.raises(InputError, match=words) as e:
            batch.load_spec(tmp_path / name)
        assert e.value.path == str(tmp_path / name)
