"""Median/p90 tables per group and error-vs-parameter plots of a sweep: the ``calgraph batch-summary`` job."""

from __future__ import annotations

from typing import Any

from calgraph.estimation import batch as sweeps
from calgraph.estimation.errors import InputError
from calgraph.estimation.jobs import _check
from calgraph.estimation.jobs.context import LogFn, ProgressFn
from calgraph.estimation.state.store import SharedState

__all__ = ["batch_summary"]


def _names(text: str | None) -> list[str] | None:
    return None if text is None else [s.strip() for s in text.split(",") if s.strip()]


def batch_summary(
    *,
    results: str,
    group_by: str | None = None,
    metrics: str | None = None,
    plot: str | None = None,
    plot_x: str | None = None,
    linear: bool = False,
    markdown: str | None = None,
    seed: int = 0,
    state: SharedState | None = None,
    log: LogFn | None = None,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Summarise the batch results file ``results`` (JSON lines): the markdown table and optional plot.

    ``group_by`` ("A,B"; default: the parameters that vary), ``metrics`` ("M1,M2"; default: every numeric
    result field), ``plot`` (a PNG of the first metric against ``plot_x``, default the first numeric
    group-by parameter; log-log unless ``linear``), ``markdown`` (also write the table to this file).
    ``seed``, ``state``, ``log`` and ``progress`` are unused.
    """
    _check.text(results, "results")
    for value, option in (
        (group_by, "--group-by"),
        (metrics, "--metrics"),
        (plot, "--plot"),
        (plot_x, "--plot-x"),
        (markdown, "--markdown"),
    ):
        _check.text(value, option, optional=True)
    _check.output(plot, "--plot")
    _check.output(markdown, "--markdown")
    _check.flag(linear, "--linear")
    _check.integer(seed, "--seed")
    records = sweeps.read_results(results)
    if not records:
        raise InputError("no records in the file", path=results)
    groups, fields, rows = sweeps.summarize(records, _names(group_by), _names(metrics))
    table = sweeps.markdown_table(groups, fields, rows)
    out: dict[str, Any] = {
        "results": str(results),
        "records": len(records),
        "failed": sum(1 for r in records if r.get("status") != "ok"),
        "group_by": groups,
        "metrics": fields,
        "rows": rows,
        "markdown": table,
    }
    if markdown:
        from calgraph.estimation.files import write_atomic

        write_atomic(markdown, table + "\n", field="--markdown")
        out["markdown_file"] = str(markdown)
    if plot:
        if not fields:
            raise InputError("no numeric metric to plot", field="--metrics")
        numeric = [
            g for g in groups if all(isinstance(row[g], (int, float)) and not isinstance(row[g], bool) for row in rows)
        ]
        x = plot_x or (numeric[0] if numeric else None)
        if x is None:
            raise InputError("no numeric parameter varies in the records: give --plot-x", field="--plot-x")
        by = [g for g in groups if g != x]
        out["plot"] = str(sweeps.plot_metric(records, x, fields[0], plot, by=by, log=not linear))
    return out
