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
from calgraph.estimation.files import check_keys, check_nesting, load_json, read_text
from calgraph.estimation.schemas import validate_json

__all__ = [
    "MAX_SPEC_ALIASES",
    "MAX_SPEC_BYTES",
    "MAX_SPEC_DEPTH",
    "MAX_SPEC_VALUES",
    "MAX_TASKS",
    "SweepSpec",
    "Task",
    "canonical_json",
    "task_id",
    "load_spec",
    "parse_spec",
]

_SPEC_KEYS = ("job", "params", "axes", "seeds", "repetitions")

#: default cap on the tasks a spec expands to (``--max-tasks`` / ``max_tasks=`` raise it)
MAX_TASKS = 100_000
#: size limit of a spec file (bytes): a spec lists axes and seeds, not data
MAX_SPEC_BYTES = 1 << 20
#: nesting limit of a spec's lists and mappings
MAX_SPEC_DEPTH = 32
#: YAML aliases (``*name``) a spec may use
MAX_SPEC_ALIASES = 32
#: values a spec may hold once its aliases are expanded
MAX_SPEC_VALUES = 200_000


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


def load_spec(path: str | os.PathLike[str], *, max_tasks: int = MAX_TASKS) -> SweepSpec:
    """Read and validate a sweep spec from a ``.yaml``/``.yml`` or ``.json`` file.

    The work is bounded before anything is expanded: the file is at most :data:`MAX_SPEC_BYTES`,
    nests at most :data:`MAX_SPEC_DEPTH` deep, uses at most :data:`MAX_SPEC_ALIASES` YAML aliases
    and :data:`MAX_SPEC_VALUES` values once they are expanded, and expands to at most ``max_tasks``
    tasks (:func:`parse_spec`).

    Raises
    ------
    InputError
        Unreadable file, bad syntax (with its line), a limit above exceeded, or an invalid field
        (named in the message).
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml"):
        raw = _load_yaml(p)
    elif suffix == ".json":
        raw = load_json(p, max_bytes=MAX_SPEC_BYTES, max_depth=MAX_SPEC_DEPTH, what="sweep spec")
    else:
        raise InputError(f"unknown spec format {p.suffix!r}: expected .yaml, .yml or .json", path=p)
    check_nesting(raw, max_depth=MAX_SPEC_DEPTH, max_nodes=MAX_SPEC_VALUES, path=p)
    return parse_spec(raw, path=str(p), max_tasks=max_tasks)


def _load_yaml(p: Path) -> Any:
    """Parse a YAML spec with the safe loader, refusing more than :data:`MAX_SPEC_ALIASES` aliases."""
    text = read_text(p, max_bytes=MAX_SPEC_BYTES, what="sweep spec")
    try:
        import yaml
    except ImportError as exc:  # pragma: no cover - pyyaml is in the dist extra
        raise InputError("YAML specs need pyyaml: pip install 'calgraph[dist]' (or use JSON)", path=p) from exc

    class _AliasLimit(Exception):
        def __init__(self, line: int) -> None:
            self.line = line

    class Loader(yaml.SafeLoader):
        """The safe loader, counting aliases as the document is composed (before any is expanded)."""

        aliases = 0

        def compose_node(self, parent: Any, index: Any) -> Any:
            if self.check_event(yaml.AliasEvent):
                self.aliases += 1
                if self.aliases > MAX_SPEC_ALIASES:
                    raise _AliasLimit(self.peek_event().start_mark.line + 1)
            return super().compose_node(parent, index)

    loader = None
    try:
        loader = Loader(text)  # its reader refuses unprintable characters (NUL, control bytes) at once
        return loader.get_single_data()
    except _AliasLimit as exc:
        raise InputError(
            f"more than {MAX_SPEC_ALIASES} YAML aliases (*name); a spec needs few, and many can expand exponentially",
            path=p,
            line=exc.line,
        ) from None
    except yaml.reader.ReaderError as exc:
        at = text.count("\n", 0, exc.position) + 1
        raise InputError(f"invalid YAML: {exc.reason} (character #x{exc.character:04x})", path=p, line=at) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        raise InputError(f"invalid YAML: {getattr(exc, 'problem', exc)}", path=p, line=line) from None
    except RecursionError:
        raise InputError(f"lists and mappings nested deeper than the limit of {MAX_SPEC_DEPTH}", path=p) from None
    except ValueError as exc:  # e.g. an integer literal over sys.get_int_max_str_digits()
        raise InputError(f"invalid YAML value: {exc}", path=p) from None
    finally:
        if loader is not None:
            loader.dispose()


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


def parse_spec(raw: Any, *, path: str | None = None, max_tasks: int = MAX_TASKS) -> SweepSpec:
    """Validate a spec given as a mapping (see the module docstring); errors name the field.

    The number of tasks is checked against ``max_tasks`` before the seeds are listed or anything is
    expanded, so ``seeds: {count: 10000000}`` fails at once.
    """

    validate_json(raw, "batch_spec", path)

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
        raise bad(f"expected an integer >= 1, got {_short_repr(reps)}", "repetitions")
    _check_task_count(axes, seeds, reps, max_tasks, bad)
    spec = SweepSpec(job=job, params=dict(params), axes=axes, seeds=list(seeds), repetitions=reps, path=path)
    from calgraph.estimation.batch.jobs import _check_job  # jobs imports this module

    _check_job(spec)
    return spec


def _count_text(n: int) -> str:
    """A count for a message: whole up to 15 digits, else its order of magnitude (no huge str())."""
    n = abs(n)
    if n < 10**15:
        return str(n)
    d = int(n.bit_length() * 0.30103)  # log10(2): floor(log10(n)) is d, d - 1 or d + 1
    while 10**d > n:
        d -= 1
    while 10 ** (d + 1) <= n:
        d += 1
    return f"about 10^{d}"


def _short_repr(v: Any) -> str:
    """``repr`` of a value for a message; integers too long to print whole are given by their size."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 10**15:
        return f"an integer of {_count_text(v)}"
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


def _check_task_count(
    axes: Mapping[str, list[Any]],
    seeds: range | list[int],
    reps: int,
    max_tasks: int,
    bad: Callable[[str, str | None], InputError],
) -> None:
    """Refuse a spec of more than ``max_tasks`` tasks, naming the largest factor (nothing is expanded)."""
    if isinstance(max_tasks, bool) or not isinstance(max_tasks, int) or max_tasks < 1:
        raise InputError(f"expected an integer >= 1, got {max_tasks!r}", field="--max-tasks")
    points = math.prod(len(v) for v in axes.values())
    n_seeds = seeds.stop - seeds.start if isinstance(seeds, range) else len(seeds)
    n = points * n_seeds * reps
    if n <= max_tasks:
        return
    factors = {"axes": points, "seeds": n_seeds, "repetitions": reps}
    largest = max(factors, key=lambda k: factors[k])
    raise bad(
        f"the sweep expands to {_count_text(n)} tasks ({_count_text(points)} axis point(s) x "
        f"{_count_text(n_seeds)} seed(s) x {_count_text(reps)} repetition(s)), more than the cap of "
        f"{max_tasks} tasks; raise the cap with --max-tasks N (max_tasks= in Python) if you mean it",
        largest,
    )


def _parse_seeds(raw: Any, bad: Callable[[str, str | None], InputError], path: str | None) -> range | list[int]:
    if isinstance(raw, Mapping):
        check_keys(
            raw, ("start", "count"), where="seeds", path=path, belongs=dict.fromkeys(_SPEC_KEYS, "at the top level")
        )
        start, count = raw.get("start", 0), raw.get("count")
        for name, v in (("start", start), ("count", count)):
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "count" else 0):
                raise bad(
                    f"expected an integer >= {1 if name == 'count' else 0}, got {_short_repr(v)}", f"seeds.{name}"
                )
        return range(start, start + count)
    if isinstance(raw, list) and raw:
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in raw):
            raise bad("expected non-negative integers", "seeds")
        if len(set(raw)) != len(raw):
            raise bad("repeated seeds (use repetitions to rerun a task)", "seeds")
        return list(raw)
    raise bad("expected a non-empty list of integers or {start: S, count: N}", "seeds")
