"""Sweep specs: the validated :class:`SweepSpec`, the :class:`Task` it expands to, and stable task ids."""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import check_keys

__all__ = ["SweepSpec", "Task", "canonical_json", "task_id", "load_spec", "parse_spec"]

_SPEC_KEYS = ("job", "params", "axes", "seeds", "repetitions")


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: the job, fixed parameters, axes (name -> values), seeds, repetitions."""

    job: str
    params: dict[str, Any]
    axes: dict[str, list[Any]]
    seeds: list[int]
    repetitions: int = 1
    path: str | None = None

    @property
    def n_tasks(self) -> int:
        return math.prod(len(v) for v in self.axes.values()) * len(self.seeds) * self.repetitions


@dataclass(frozen=True)
class Task:
    """One independent unit of work: ``job`` run with ``params`` and ``seed`` (repetition ``repetition``)."""

    task_id: str
    job: str
    params: dict[str, Any]
    seed: int
    repetition: int = 0
    #: the function to call, when given as an object rather than by name (see :func:`map_tasks`)
    fn: Callable[..., Mapping[str, Any]] | None = field(default=None, compare=False, repr=False)


def canonical_json(obj: Any) -> str:
    """Compact JSON with sorted keys: equal values give equal strings (the basis of task ids)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def task_id(job: str, params: Mapping[str, Any], seed: int, repetition: int = 0) -> str:
    """Stable id of a task: the first 16 hex digits of the SHA-256 of its canonical JSON.

    Repetition 0 hashes without the repetition, so raising ``repetitions`` later keeps the ids of
    the runs already done.
    """
    key: dict[str, Any] = {"job": job, "params": dict(params), "seed": int(seed)}
    if repetition:
        key["repetition"] = int(repetition)
    return hashlib.sha256(canonical_json(key).encode()).hexdigest()[:16]


def load_spec(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and validate a sweep spec from a ``.yaml``/``.yml`` or ``.json`` file.

    Raises
    ------
    InputError
        Unreadable file, bad syntax (with its line), or an invalid field (named in the message).
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise InputError(f"cannot read sweep spec: {exc.strerror}", path=p) from exc
    if p.suffix.lower() in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError as exc:  # pragma: no cover - pyyaml is in the dist extra
            raise InputError("YAML specs need pyyaml: pip install 'calgraph[dist]' (or use JSON)", path=p) from exc
        try:
            raw = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            line = None if mark is None else mark.line + 1
            raise InputError(f"invalid YAML: {getattr(exc, 'problem', exc)}", path=p, line=line) from exc
    elif p.suffix.lower() == ".json":
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"invalid JSON: {exc.msg}", path=p, line=exc.lineno) from exc
    else:
        raise InputError(f"unknown spec format {p.suffix!r}: expected .yaml, .yml or .json", path=p)
    return parse_spec(raw, path=str(p))


def _is_json_value(v: Any) -> bool:
    if v is None or isinstance(v, (bool, str)):
        return True
    if isinstance(v, (int, float)):
        return not isinstance(v, float) or math.isfinite(v)
    if isinstance(v, list):
        return all(_is_json_value(x) for x in v)
    if isinstance(v, dict):
        return all(isinstance(k, str) and _is_json_value(x) for k, x in v.items())
    return False


def parse_spec(raw: Any, *, path: str | None = None) -> SweepSpec:
    """Validate a spec given as a mapping (see the module docstring); errors name the field."""

    def bad(message: str, fld: str | None = None) -> InputError:
        return InputError(message, path=path, field=fld)

    if not isinstance(raw, Mapping):
        raise bad(f"a sweep spec is a mapping with keys {', '.join(_SPEC_KEYS)}; got {type(raw).__name__}")
    check_keys(raw, _SPEC_KEYS, path=path, belongs={"start": "inside seeds", "count": "inside seeds"})
    job = raw.get("job")
    if not isinstance(job, str) or not job:
        raise bad("expected the name of a task, a 'module:function' or a calgraph subcommand", "job")
    params = raw.get("params", {}) or {}
    if not isinstance(params, Mapping):
        raise bad(f"expected a mapping of fixed parameters, got {type(params).__name__}", "params")
    for k, v in params.items():
        if not isinstance(k, str) or not _is_json_value(v):
            raise bad("expected a JSON value (number, string, bool, null, list, mapping)", f"params.{k}")
    axes_raw = raw.get("axes", {}) or {}
    if not isinstance(axes_raw, Mapping):
        raise bad(f"expected a mapping of parameter name -> list of values, got {type(axes_raw).__name__}", "axes")
    axes: dict[str, list[Any]] = {}
    for k, v in axes_raw.items():
        if not isinstance(v, list) or not v:
            raise bad("expected a non-empty list of values", f"axes.{k}")
        if not all(_is_json_value(x) for x in v):
            raise bad("expected JSON values", f"axes.{k}")
        if len({canonical_json(x) for x in v}) != len(v):
            raise bad("the list has repeated values (the tasks would repeat)", f"axes.{k}")
        if k in params:
            raise bad(f"{k!r} is both a fixed parameter and an axis", f"axes.{k}")
        axes[str(k)] = list(v)
    seeds = _parse_seeds(raw.get("seeds", [0]), bad, path)
    reps = raw.get("repetitions", 1)
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
        raise bad(f"expected an integer >= 1, got {reps!r}", "repetitions")
    spec = SweepSpec(job=job, params=dict(params), axes=axes, seeds=seeds, repetitions=reps, path=path)
    from calgraph.estimation.batch.jobs import _check_job  # jobs imports this module

    _check_job(spec)
    return spec


def _parse_seeds(raw: Any, bad: Callable[[str, str | None], InputError], path: str | None) -> list[int]:
    if isinstance(raw, Mapping):
        check_keys(
            raw, ("start", "count"), where="seeds", path=path, belongs=dict.fromkeys(_SPEC_KEYS, "at the top level")
        )
        start, count = raw.get("start", 0), raw.get("count")
        for name, v in (("start", start), ("count", count)):
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "count" else 0):
                raise bad(f"expected an integer >= {1 if name == 'count' else 0}, got {v!r}", f"seeds.{name}")
        return list(range(start, start + count))
    if isinstance(raw, list) and raw:
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in raw):
            raise bad("expected non-negative integers", "seeds")
        if len(set(raw)) != len(raw):
            raise bad("repeated seeds (use repetitions to rerun a task)", "seeds")
        return list(raw)
    raise bad("expected a non-empty list of integers or {start: S, count: N}", "seeds")
