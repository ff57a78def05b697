"""The registered datasets as rows: the ``calgraph datasets`` job."""

from __future__ import annotations

from typing import Any

from calgraph import datasets as registry
from calgraph.estimation.jobs import _check
from calgraph.estimation.jobs.context import LogFn, ProgressFn
from calgraph.estimation.state.store import SharedState

__all__ = ["datasets"]


def datasets(
    *,
    action: str = "list",
    kind: str | None = None,
    seed: int = 0,
    state: SharedState | None = None,
    log: LogFn | None = None,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """``{"datasets": [row, ...]}``: name, kind, available, size, description, units_frames, source per dataset.

    ``action`` is "list" (the only one); ``kind`` keeps the datasets of that kind (posegraph, handeye,
    mapmerge, planning, cluster, range). ``seed``, ``state``, ``log`` and ``progress`` are unused.
    """
    _check.choice(action, ["list"], "action")
    _check.text(kind, "--kind", optional=True)
    _check.integer(seed, "--seed")
    items = registry.list_datasets(kind)
    rows = [
        {
            "name": d.name,
            "kind": d.kind,
            "available": d.available,
            "size": d.size if d.available else "",
            "description": d.description,
            "units_frames": d.units_frames,
            "source": d.source,
        }
        for d in items
    ]
    return {"datasets": rows}
