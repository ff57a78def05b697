"""The JSON Schemas shipped in calgraph/datasets/schemas: valid draft 2020-12 schemas, satisfied by every
shipped example and every registered dataset that is a JSON document, and checked by the readers before
they convert anything, with the project's own messages (file, JSON path, what was expected)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from jsonschema import Draft202012Validator

from calgraph import datasets
from calgraph.estimation.errors import InputError
from calgraph.estimation.schemas import SCHEMAS, load_schema, schema_path, validate_json

REPO = Path(__file__).resolve().parents[2]
#: shipped example files -> their schema
EXAMPLES = {
    **{p: "handeye" for p in (REPO / "datasets" / "examples").glob("handeye*.json")},
    **{p: "planning_problem" for p in (REPO / "datasets" / "examples").glob("plan_*.json")},
    **{p: "batch_spec" for p in (REPO / "docs" / "batch_examples").glob("*.yaml")},
}


@pytest.mark.parametrize("name", sorted(SCHEMAS))
def test_schema_is_a_valid_draft_2020_12_schema(name: str) -> None:
    schema = load_schema(name)
    Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert "docs/formats.md#" in schema["description"]


def test_every_schema_file_is_registered_and_shipped() -> None:
    on_disk = {p.name.removesuffix(".schema.json") for p in (REPO / "datasets" / "schemas").glob("*.schema.json")}
    assert on_disk == set(SCHEMAS)
    assert all(schema_path(n).is_file() for n in SCHEMAS)
    pyproject = (REPO / "pyproject.toml").read_text()
    assert '"schemas/*.schema.json"' in pyproject  # package data: the wheel ships them


def test_all_json_example_files_are_covered() -> None:
    shipped = set((REPO / "datasets" / "examples").glob("*.json"))
    assert shipped and shipped <= set(EXAMPLES)


@pytest.mark.parametrize("path", sorted(EXAMPLES), ids=lambda p: p.name)
def test_shipped_example_validates(path: Path) -> None:
    if path.suffix == ".yaml":
        yaml = pytest.importorskip("yaml")
        doc = yaml.safe_load(path.read_text())
    else:
        doc = json.loads(path.read_text())
    validate_json(doc, EXAMPLES[path], path)


def _as_json(obj: Any) -> tuple[str, Any]:
    """A dataset as the JSON document its format writes, and that format's schema."""
    from calgraph.datasets.handeye_json import handeye_to_dict
    from calgraph.datasets.mapmerge_json import map_to_json
    from calgraph.estimation.handeye import HandEyeData
    from calgraph.estimation.mapmerge import MapPair

    if isinstance(obj, dict):
        return "planning_problem", obj
    if isinstance(obj, HandEyeData):
        return "handeye", handeye_to_dict(obj)
    assert isinstance(obj, MapPair), type(obj)
    doc: dict[str, Any] = {"maps": [map_to_json(obj.map_a), map_to_json(obj.map_b)]}
    if obj.prior_T_a_b is not None:
        doc["prior_T_a_b"] = np.asarray(obj.prior_T_a_b).tolist()
    return "mapmerge", json.loads(json.dumps(doc))


#: registered datasets in a JSON format (planning problems are JSON dicts; the synthetic hand/eye and
#: map sessions as their writers save them); real sessions are read from other formats
JSON_DATASETS = [
    d.name
    for d in datasets.list_datasets()
    if d.kind in ("planning", "handeye", "mapmerge") and "synthetic" in d.source and not d.name.endswith("_arm")
]


def test_the_dataset_list_is_not_empty() -> None:
    assert {"planning_static", "planning_moving", "handeye_synth", "mapmerge_rooms"} <= set(JSON_DATASETS)


@pytest.mark.parametrize("name", JSON_DATASETS)
def test_registered_json_dataset_validates(name: str) -> None:
    kw = {"n_stations": 5} if datasets.info(name).kind == "handeye" else {}
    schema, doc = _as_json(datasets.load(name, seed=3, **kw))
    validate_json(doc, schema, name)


# ---- the readers validate first, with the project's messages


def _mapmerge_doc() -> dict[str, Any]:
    m = {
        "points": [[0, 0, 2.0], [1, 0, 3.0]],
        "point_view": [0, 0],
        "view_points": [np.eye(4).tolist()],
        "fov_deg": [70, 50],
        "range_m": [0.5, 8],
    }
    return {"maps": [m, json.loads(json.dumps(m))]}


def _handeye_doc() -> dict[str, Any]:
    return {"setup": "eye_in_hand", "hand_poses": [np.eye(4).tolist()] * 3, "camera_poses": [np.eye(4).tolist()] * 3}


def _plan_doc() -> dict[str, Any]:
    return {"obstacles": [[[1, 1], [2, 1], [2, 2]]], "start": [0, 0], "goal": [3, 3]}


@pytest.mark.parametrize(
    ("schema", "doc", "mutate", "field", "words"),
    [
        ("handeye", _handeye_doc, lambda d: d.update(K=[[1, 0], [0, 1]]), "K", "expected a list of 3, got a list of 2"),
        ("handeye", _handeye_doc, lambda d: d.update(image_size=[640, 0]), "image_size[1]", "must be >= 1, got 0"),
        ("handeye", _handeye_doc, lambda d: d.update(source=3), "source", "expected a string, got 3"),
        ("handeye", _handeye_doc, lambda d: d["hand_poses"].pop(), "hand_poses", "at least 3 stations are needed"),
        ("mapmerge", _mapmerge_doc, lambda d: d.update(gravity_aligned="yes"), "gravity_aligned", "true or false"),
        ("mapmerge", _mapmerge_doc, lambda d: d["maps"][1].pop("fov_deg"), "maps[1].fov_deg", "missing required"),
        (
            "mapmerge",
            _mapmerge_doc,
            lambda d: d["maps"][0]["fov_deg"].__setitem__(0, 190),
            "maps[0].fov_deg[0]",
            "must be < 180, got 190",
        ),
        (
            "planning_problem",
            _plan_doc,
            lambda d: d["obstacles"].append(
                {"vertices": [[5, 5], [6, 5], [6, 6]], "velocity": [1, 0], "waypoints": [[0, 0, 0]]}
            ),
            "obstacles[1]",
            "give either velocity or waypoints, not both",
        ),
        ("planning_problem", _plan_doc, lambda d: d["obstacles"][0].pop(), "obstacles[0]", "at least 3 vertices"),
        ("planning_problem", _plan_doc, lambda d: d.update(allow_wait="no"), "allow_wait", "expected true or false"),
        ("batch_spec", lambda: {"job": "linear_fit"}, lambda d: d.update(seeds=5), "seeds", "{start: S, count: N}"),
        ("batch_spec", lambda: {"job": "linear_fit"}, lambda d: d.update(job=""), "job", "non-empty string"),
    ],
)
def test_schema_errors_name_the_json_path(schema: str, doc: Any, mutate: Any, field: str, words: str) -> None:
    d = doc()
    validate_json(d, schema, "f.json")  # the unmutated document is valid
    mutate(d)
    with pytest.raises(InputError) as e:
        validate_json(d, schema, "f.json")
    assert e.value.field == field and e.value.path == "f.json"
    assert words in e.value.message and str(e.value).startswith(f"f.json [{field}]: ")


def _refuse(*args: Any, **kwargs: Any) -> Any:
    raise AssertionError("the reader converted the document before validating it")


def test_readers_validate_before_converting(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import calgraph.datasets.handeye_json as hj
    import calgraph.datasets.mapmerge_json as mj
    import calgraph.estimation.batch.spec as spec
    import calgraph.planning.problem as pp
    from calgraph.estimation import batch
    from calgraph.planning import load_problem

    monkeypatch.setattr(hj, "_poses", _refuse)
    monkeypatch.setattr(mj, "parse_map", _refuse)
    monkeypatch.setattr(pp, "_point", _refuse)
    monkeypatch.setattr(spec, "_parse_seeds", _refuse)
    cases = [
        (hj.load_handeye_json, {**_handeye_doc(), "K": [[1]]}, "K"),
        (mj.read_mapmerge_json, {**_mapmerge_doc(), "prior_T_a_b": [[1]]}, "prior_T_a_b"),
        (load_problem, {**_plan_doc(), "robot_radius": -1}, "robot_radius"),
        (batch.load_spec, {"job": "linear_fit", "repetitions": 0}, "repetitions"),
    ]
    for reader, doc, field in cases:
        f = tmp_path / "in.json"
        f.write_text(json.dumps(doc))
        with pytest.raises(InputError) as e:
            reader(f)
        assert e.value.field == field and e.value.path == str(f)
