"""The dataset registry: ``load("name", **params)`` and ``list_datasets()``.

A dataset is registered once, by the module that knows how to make it, with
what it contains, its units and frames, and where it came from.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from calgraph.estimation.errors import InputError

__all__ = ["DatasetInfo", "register", "load", "list_datasets", "info", "shared_dir"]


def shared_dir() -> Path:
    """The team's ``shared/`` folder: ``$CALGRAPH_SHARED`` if set, else ``../shared`` beside the project root.

    It holds real data for benchmarks and tests (developer machines and CI);
    a user's fresh clone has none, and code that needs it must say so.
    """
    env = os.environ.get("CALGRAPH_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared"


@dataclass(frozen=True)
class DatasetInfo:
    """What a registered dataset is.

    ``kind`` is one of "posegraph", "handeye", "mapmerge", "planning",
    "cluster", "range"; ``source`` says where it came from ("synthetic,
    seeded", "gtsam wheel Data/", ...); ``size`` is a short human string
    (e.g. "2500 poses, 4949 edges"), computed lazily by ``size_fn``.
    """

    name: str
    kind: str
    description: str
    units_frames: str
    source: str
    loader: Callable[..., Any] = field(repr=False)
    size_fn: Callable[[], str] | None = field(default=None, repr=False)
    available_fn: Callable[[], bool] | None = field(default=None, repr=False)

    @property
    def size(self) -> str:
        return self.size_fn() if self.size_fn is not None else ""

    @property
    def available(self) -> bool:
        return self.available_fn() if self.available_fn is not None else True


_REGISTRY: dict[str, DatasetInfo] = {}


def register(info_: DatasetInfo) -> DatasetInfo:
    """Add a dataset; a second registration under the same name is a bug."""
    if info_.name in _REGISTRY:
        raise ValueError(f"dataset {info_.name!r} registered twice")
    _REGISTRY[info_.name] = info_
    return info_


def list_datasets(kind: str | None = None) -> list[DatasetInfo]:
    """All registered datasets (of one ``kind`` if given), sorted by kind then name."""
    items = [d for d in _REGISTRY.values() if kind is None or d.kind == kind]
    return sorted(items, key=lambda d: (d.kind, d.name))


def info(name: str, kind: str | None = None, *, field: str = "dataset") -> DatasetInfo:
    """The :class:`DatasetInfo` of ``name``; with ``kind``, it must be a dataset of that kind.

    :class:`InputError` (naming ``field``) for an unknown name or one of another kind, listing the
    known names (those of ``kind`` if given).
    """
    d = _REGISTRY.get(name)
    if d is not None and (kind is None or d.kind == kind):
        return d
    names = ", ".join(sorted((x.name for x in list_datasets(kind)), key=str.lower)) or "none"
    what = f"{kind} dataset" if kind else "dataset"
    if d is None:
        raise InputError(f"unknown {what} {name!r}; known: {names}", field=field)
    raise InputError(f"dataset {name!r} is a {d.kind} dataset, not a {kind} one; {kind} datasets: {names}", field=field)


def load(name: str, **params: Any) -> Any:
    """Load dataset ``name``; ``params`` go to its loader (e.g. ``seed=0``)."""
    d = info(name)
    if not d.available:
        raise InputError(f"dataset {name!r} is not available on this machine ({d.source})", field="dataset")
    return d.loader(**params)
