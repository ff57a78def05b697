"""Batch runs: Monte Carlo and dataset sweeps as independent tasks, in-process, in local processes or on Dask.

A *sweep spec* (YAML or JSON) declares the work::

    job: linear_fit                 # a task of TASKS, "package.module:function", or a CLI subcommand
    params: {n_points: 50}          # fixed parameters
    axes:                           # swept parameters: the cartesian product of the lists
      noise_sigma: [0.01, 0.1, 1.0]
    seeds: {start: 0, count: 100}   # or a list [0, 1, 5]
    repetitions: 1                  # runs of each (params, seed); >1 only to take timing medians

:func:`expand` turns it into :class:`Task` objects, one per (axis point, seed, repetition), each a pure
function of its parameters and seed, with a stable id: a hash of the canonical JSON of job, parameters
and seed (and repetition, when > 0), so the same task has the same id in every run, on every machine.

A task runs either a registered Python function (``fn(*, seed, **params) -> {name: number}``, see
:data:`TASKS`) or a CLI subcommand in-process with ``--seed SEED --json --quiet`` and the parameters as
options (``noise_deg: 0.5`` becomes ``--noise-deg 0.5``; ``true`` a bare flag; a list several values;
the key ``args`` positional arguments), so any job can be swept. A task's result is flattened to one
level (``{"a": {"b": 1}}`` -> ``{"a.b": 1}``; lists longer than :data:`MAX_LIST` are dropped).

:func:`run_sweep` executes the tasks and appends one JSON record per task to a JSON-lines results file
as each completes (flushed and fsynced, so a killed sweep loses nothing already finished). With
``resume=True`` the tasks already in the file are skipped; a torn last line (the process was killed
while writing it) is detected, ignored and cut off. A task that raises is recorded with its error
type and message and the sweep goes on. Records do not depend on the executor except in the
:data:`TIMING_FIELDS`.

Executors: ``"inprocess"`` (default), ``"processes"`` (:class:`concurrent.futures.ProcessPoolExecutor`)
and ``"dask"`` (``dask.distributed``: a ``LocalCluster`` on 127.0.0.1, or an existing cluster given by
its scheduler address). Dask is imported only when that executor is used. With an existing cluster the
workers must be able to import calgraph (same version) and, for ``module:function`` jobs, that module.

The summary half (:func:`summarize`, :func:`markdown_table`, :func:`plot_metric`) turns a results file
into median/p90 tables per group and error-vs-noise plots.

Modules:

- :mod:`~calgraph.estimation.batch.registry`: :data:`TASKS`, the named task functions.
- :mod:`~calgraph.estimation.batch.spec`: :class:`SweepSpec`, :class:`Task`, :func:`load_spec`,
  :func:`parse_spec`, stable :func:`task_id`.
- :mod:`~calgraph.estimation.batch.jobs`: what a task runs (:func:`resolve_job`, :func:`run_task`,
  :func:`expand`) and the record it makes.
- :mod:`~calgraph.estimation.batch.results`: the JSON-lines results file (:func:`read_results`).
- :mod:`~calgraph.estimation.batch.executors`: in-process, local processes, Dask (:data:`EXECUTORS`).
- :mod:`~calgraph.estimation.batch.sweep`: :func:`run_sweep`, :func:`map_tasks`, :func:`comparable`.
- :mod:`~calgraph.estimation.batch.summary`: :func:`summarize`, :func:`markdown_table`, :func:`plot_metric`.
"""

from __future__ import annotations

from calgraph.estimation.batch.executors import EXECUTORS, WORKER_ENV
from calgraph.estimation.batch.jobs import MAX_LIST, TIMING_FIELDS, expand, resolve_job, run_task
from calgraph.estimation.batch.registry import TASKS
from calgraph.estimation.batch.results import read_results
from calgraph.estimation.batch.spec import SweepSpec, Task, canonical_json, load_spec, parse_spec, task_id
from calgraph.estimation.batch.summary import default_group_by, default_metrics, markdown_table, plot_metric, summarize
from calgraph.estimation.batch.sweep import SweepReport, comparable, map_tasks, run_sweep

__all__ = [
    "TASKS",
    "EXECUTORS",
    "TIMING_FIELDS",
    "MAX_LIST",
    "WORKER_ENV",
    "SweepSpec",
    "Task",
    "SweepReport",
    "load_spec",
    "parse_spec",
    "expand",
    "task_id",
    "canonical_json",
    "resolve_job",
    "run_task",
    "run_sweep",
    "map_tasks",
    "read_results",
    "comparable",
    "summarize",
    "default_group_by",
    "default_metrics",
    "markdown_table",
    "plot_metric",
]
