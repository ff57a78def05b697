"""The JSON Schemas of calgraph's JSON inputs, and the one place that validates a document against them.

The schemas (JSON Schema draft 2020-12) ship with the package in ``calgraph/datasets/schemas/``
(:func:`schema_path`), so that editors can validate the files people write; the readers call
:func:`validate_json` on the parsed document before they convert anything (no numpy, no gtsam
until the document has the documented shape). docs/formats.md describes each format.

A failure is the project's own :class:`~calgraph.estimation.errors.InputError`, naming the file,
the JSON path of the bad field (``maps[0].stereo.baseline_m``) and what was expected. An unknown
key is reported by :func:`calgraph.estimation.files.check_keys` from the schema's ``properties``
(in their order) and its ``x-belongs`` annotation (key -> where it belongs; ``{where}`` in the
text is the object's path, ``{parent}`` its parent's), so the message says where a misplaced key
belongs. Other annotations the validator reads (JSON Schema ignores unknown keywords): ``x-errors`` (keyword -> message,
``{got}`` is the offending value's size or text) and ``x-at-parent`` (report errors of this
node at its parent's path, e.g. one bad seed as ``seeds``).

This module imports nothing from the project but the errors and the file helpers; jsonschema is
imported on first use (it is not needed to start the command line).
"""

from __future__ import annotations

import itertools
import json
import os
from functools import cache
from pathlib import Path
from typing import Any

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import check_keys, key_path

__all__ = ["SCHEMAS", "load_schema", "schema_path", "validate_json"]

#: schema name -> what it describes (file ``NAME.schema.json``)
SCHEMAS: dict[str, str] = {
    "handeye": "hand/eye session (calgraph handeye --input)",
    "mapmerge": "two local maps to merge (calgraph mapmerge --input)",
    "planning_problem": "planning problem, static or moving (calgraph plan --input)",
    "batch_spec": "sweep spec, YAML or JSON (calgraph batch SPEC)",
}

#: errors collected before the one to report is chosen
MAX_ERRORS = 1000

_TYPES = {
    "object": "a JSON object",
    "array": "a list",
    "number": "a number",
    "integer": "an integer",
    "string": "a string",
    "boolean": "true or false",
    "null": "null",
}


def schema_path(name: str) -> Path:
    """The file of schema ``name`` (one of :data:`SCHEMAS`), inside the installed package."""
    if name not in SCHEMAS:
        raise KeyError(f"unknown schema {name!r}; known: {', '.join(SCHEMAS)}")
    import calgraph

    return Path(calgraph.__file__).resolve().parent / "datasets" / "schemas" / f"{name}.schema.json"


@cache
def load_schema(name: str) -> dict[str, Any]:
    """The parsed schema ``name`` (cached)."""
    with open(schema_path(name), encoding="utf-8") as f:
        schema: dict[str, Any] = json.load(f)
    return schema


@cache
def _validator(name: str) -> Any:
    from jsonschema import Draft202012Validator

    return Draft202012Validator(load_schema(name))


def validate_json(data: Any, schema_name: str, path: str | os.PathLike[str] | None = None) -> None:
    """Check a parsed document against schema ``schema_name``; raise :class:`InputError` on the first error.

    Parameters
    ----------
    data
        The parsed JSON (or YAML) document.
    schema_name
        One of :data:`SCHEMAS`.
    path
        The file, for the message.

    Raises
    ------
    InputError
        Naming the file, the field's JSON path (``hand_poses[3]``) and what was expected. Unknown
        keys come first (with the keys accepted there), then the error nearest the top of the
        document (among the first :data:`MAX_ERRORS` found).
    """
    # at most MAX_ERRORS are looked at: a huge document with a bad value in every entry costs no more
    errors = list(itertools.islice(_validator(schema_name).iter_errors(data), MAX_ERRORS))
    if not errors:
        return
    raise _input_error(_first(errors), None if path is None else str(path))


def _first(errors: list[Any]) -> Any:
    """The error to report: unknown keys first, then the shallowest, in document order."""
    order = {id(e): i for i, e in enumerate(errors)}
    return min(
        errors,
        key=lambda e: (e.validator != "additionalProperties", len(e.absolute_path), order[id(e)]),
    )


def _where(parts: Any) -> str:
    out = ""
    for p in parts:
        out = f"{out}[{p}]" if isinstance(p, int) else key_path(out, p)
    return out


def _got(value: Any) -> str:
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "an object"
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _input_error(err: Any, path: str | None) -> InputError:
    node = err.schema if isinstance(err.schema, dict) else {}
    kw, want, inst = err.validator, err.validator_value, err.instance
    if kw in ("anyOf", "oneOf") and err.context and kw not in node.get("x-errors", {}):
        return _input_error(_first(list(err.context)), path)
    parts = list(err.absolute_path)
    if node.get("x-at-parent") and parts:
        parts = parts[:-1]
    where = _where(parts)
    if kw == "additionalProperties" and want is False and isinstance(inst, dict):
        parent = _where(parts[:-1])
        belongs = {
            k: v.replace("{where}", where).replace("{parent}", parent) for k, v in node.get("x-belongs", {}).items()
        }
        check_keys(inst, node.get("properties", {}), where=where, path=path, belongs=belongs)
    field = where or None
    custom = node.get("x-errors", {}).get(kw)
    if kw == "required" and isinstance(inst, dict):
        missing = next(k for k in want if k not in inst)
        field = key_path(where, missing)
        desc = node.get("properties", {}).get(missing, {}).get("description")
        message = f"missing required field {missing!r}" + (f" ({desc})" if desc else "")
    elif custom is not None:
        message = custom.replace("{got}", str(len(inst)) if isinstance(inst, (list, dict)) else _got(inst))
    elif kw == "type":
        kinds = [want] if isinstance(want, str) else list(want)
        expected = " or ".join(_TYPES.get(k, k) for k in kinds)
        message = f"expected {expected}{'' if where else ' at the top level'}, got {_got(inst)}"
    elif kw == "enum":
        message = f"expected one of {json.dumps(want)}, got {_got(inst)}"
    elif kw in ("minItems", "maxItems"):
        lo, hi = node.get("minItems"), node.get("maxItems")
        if lo is not None and lo == hi:
            message = f"expected a list of {lo}, got {_got(inst)}"
        elif kw == "minItems":
            message = f"expected at least {want} entries, got {len(inst)}"
        else:
            message = f"expected at most {want} entries, got {len(inst)}"
    elif kw in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum"):
        op = {"minimum": ">=", "exclusiveMinimum": ">", "maximum": "<=", "exclusiveMaximum": "<"}[kw]
        message = f"must be {op} {want}, got {_got(inst)}"
    elif kw == "uniqueItems":
        message = "the list has repeated values"
    elif kw == "minLength":
        message = "expected a non-empty string"
    else:
        message = f"does not match the schema ({kw}): {err.message}"
    return InputError(message, path=path, field=field)
