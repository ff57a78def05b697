"""The jobs as library functions: one module per ``calgraph`` subcommand, no argparse.

Each function takes the subcommand's parameters as keyword arguments (the CLI option names with
dashes as underscores, the CLI defaults), checks them (raising InputError naming the option),
writes its records into ``state`` and returns its result dict: what ``calgraph NAME --json``
prints, without the run's envelope (``command``, ``seed``, ``time_s``, ``recording``).

- ``context``        :class:`RunContext`: state, seed, ``log`` and ``progress`` callbacks
- ``demo``           :func:`~calgraph.estimation.jobs.demo.demo`, the end-to-end run (and ``plot_demo``)
- ``datasets``       :func:`~calgraph.estimation.jobs.datasets.datasets`, the registered datasets
- ``range``          :func:`~calgraph.estimation.jobs.range.range_image`, range from image flow
- ``cluster``        :func:`~calgraph.estimation.jobs.cluster.cluster`, mountain / subtractive / FCM
- ``handeye``        :func:`~calgraph.estimation.jobs.handeye.handeye`, hand/eye calibration
- ``handeye_plan``   :func:`~calgraph.estimation.jobs.handeye_plan.handeye_plan`, next-best hand/eye stations
- ``posegraph``      :func:`~calgraph.estimation.jobs.posegraph.posegraph`, optimise and certify a pose graph
- ``plan``           :func:`~calgraph.estimation.jobs.plan.plan` (and ``solve``), V*GRAPH / E*GRAPH
- ``mapmerge``       :func:`~calgraph.estimation.jobs.mapmerge.mapmerge`, merge two local maps
- ``batch``          :func:`~calgraph.estimation.jobs.batch.batch`, run a sweep spec
- ``batch_summary``  :func:`~calgraph.estimation.jobs.batch_summary.batch_summary`, summarise a results file

Importing this package is cheap: :func:`job_function` imports a job's module on first use.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from calgraph.estimation.errors import InputError
from calgraph.estimation.jobs.context import RunContext

__all__ = ["JOBS", "job_function", "RunContext"]

#: subcommand -> ``"module:function"`` of its library function (imported by :func:`job_function`)
JOBS: dict[str, str] = {
    "demo": "calgraph.estimation.jobs.demo:demo",
    "datasets": "calgraph.estimation.jobs.datasets:datasets",
    "range": "calgraph.estimation.jobs.range:range_image",
    "cluster": "calgraph.estimation.jobs.cluster:cluster",
    "handeye": "calgraph.estimation.jobs.handeye:handeye",
    "handeye-plan": "calgraph.estimation.jobs.handeye_plan:handeye_plan",
    "posegraph": "calgraph.estimation.jobs.posegraph:posegraph",
    "plan": "calgraph.estimation.jobs.plan:plan",
    "batch": "calgraph.estimation.jobs.batch:batch",
    "batch-summary": "calgraph.estimation.jobs.batch_summary:batch_summary",
    "mapmerge": "calgraph.estimation.jobs.mapmerge:mapmerge",
}


def job_function(name: str) -> Callable[..., dict[str, Any]]:
    """The library function of subcommand ``name`` (see :data:`JOBS`); InputError for an unknown name."""
    if name not in JOBS:
        raise InputError(f"unknown job {name!r} (have: {', '.join(JOBS)})", field="job")
    module, _, attr = JOBS[name].partition(":")
    fn: Callable[..., dict[str, Any]] = getattr(importlib.import_module(module), attr)
    return fn
