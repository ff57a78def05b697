"""Summaries of a results file: median/p90 tables per group of parameter values, error-vs-noise plots."""

from __future__ import annotations

import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from calgraph.estimation.batch.spec import canonical_json
from calgraph.estimation.errors import InputError

__all__ = ["default_group_by", "default_metrics", "summarize", "markdown_table", "plot_metric"]


def _group_key_value(v: Any) -> Any:
    return canonical_json(v) if isinstance(v, (list, dict)) else v


def _sort_key(v: Any) -> tuple[int, Any]:
    if isinstance(v, bool) or v is None:
        return (0, str(v))
    if isinstance(v, (int, float)):
        return (1, v)
    return (2, str(v))


def default_group_by(records: Sequence[Mapping[str, Any]]) -> list[str]:
    """The parameters whose values differ between records (the swept axes), plus ``job`` if several."""
    keys: list[str] = []
    for r in records:
        for k in r.get("params", {}):
            if k not in keys:
                keys.append(k)
    varying = [k for k in keys if len({canonical_json(r.get("params", {}).get(k)) for r in records}) > 1]
    if len({r.get("job") for r in records}) > 1:
        varying.insert(0, "job")
    return varying


def _values(r: Mapping[str, Any]) -> dict[str, Any]:
    """A record's result fields and its timings, in one mapping."""
    return {**(r.get("result") or {}), **(r.get("timings") or {})}


def default_metrics(records: Sequence[Mapping[str, Any]]) -> list[str]:
    """Numeric result fields (then timings), in first-seen order."""
    names: list[str] = []
    for r in records:
        for k, v in _values(r).items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in names:
                names.append(k)
    return names


def summarize(
    records: Sequence[Mapping[str, Any]],
    group_by: Sequence[str] | None = None,
    metrics: Sequence[str] | None = None,
) -> tuple[list[str], list[str], list[dict[str, Any]]]:
    """Median and 90th percentile of each metric per group of parameter values.

    Parameters
    ----------
    records
        Batch records (see :func:`run_task`).
    group_by
        Parameter names (or ``job``, ``seed``) to group by; default: the parameters that vary.
    metrics
        Result fields; default: every numeric one.

    Returns
    -------
    (group_by, metrics, rows)
        Each row: the group values, ``n`` (records), ``failed``, and ``<metric>_median``,
        ``<metric>_p90`` (None where the group has no finite value). Percentiles are numpy's
        linear interpolation. Rows are sorted by group values.
    """
    group_by = list(default_group_by(records) if group_by is None else group_by)
    metrics = list(default_metrics(records) if metrics is None else metrics)
    known_params = {k for r in records for k in r.get("params", {})} | {"job", "seed", "repetition"}
    for g in group_by:
        if g not in known_params:
            raise InputError(
                f"no parameter {g!r} in the records (they have: {', '.join(sorted(known_params))})", field="--group-by"
            )
    known_metrics = {k for r in records for k in _values(r)}
    for m in metrics:
        if m not in known_metrics:
            raise InputError(
                f"no result field {m!r} in the records (they have: {', '.join(sorted(known_metrics))})",
                field="--metrics",
            )

    def value(r: Mapping[str, Any], g: str) -> Any:
        return r.get(g) if g in ("job", "seed", "repetition") else r.get("params", {}).get(g)

    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault(tuple(_group_key_value(value(r, g)) for g in group_by), []).append(r)
    rows = []
    for key in sorted(groups, key=lambda k: tuple(_sort_key(v) for v in k)):
        rs = groups[key]
        row: dict[str, Any] = dict(zip(group_by, key, strict=True))
        row["n"] = len(rs)
        row["failed"] = sum(1 for r in rs if r.get("status") != "ok")
        for m in metrics:
            vals = np.array(
                [
                    float(v)
                    for r in rs
                    if r.get("status") == "ok"
                    for v in [_values(r).get(m)]
                    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                ]
            )
            row[f"{m}_median"] = float(np.median(vals)) if vals.size else None
            row[f"{m}_p90"] = float(np.percentile(vals, 90)) if vals.size else None
        rows.append(row)
    return group_by, metrics, rows


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def markdown_table(group_by: Sequence[str], metrics: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> str:
    """A markdown table of :func:`summarize` rows: group columns, n, failed, median and p90 per metric."""
    cols = [*group_by, "n", "failed"] + [f"{m}_{s}" for m in metrics for s in ("median", "p90")]
    heads = [*group_by, "n", "failed"] + [f"{m} {s}" for m in metrics for s in ("median", "p90")]
    lines = ["| " + " | ".join(heads) + " |", "|" + "|".join(" --- " for _ in heads) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(row.get(c)) for c in cols) + " |")
    return "\n".join(lines)


def plot_metric(
    records: Sequence[Mapping[str, Any]],
    x: str,
    metric: str,
    out: str | os.PathLike[str],
    *,
    by: Sequence[str] = (),
    log: bool = True,
    title: str | None = None,
) -> Path:
    """Plot the median (line) and 10-90 % band of ``metric`` against parameter ``x`` (e.g. error vs noise).

    One line per combination of the ``by`` parameters. Written atomically as a PNG.

    Raises
    ------
    InputError
        ``x`` is not a numeric parameter of the records.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    group_by = [x, *by]
    _, _, rows = summarize(records, group_by, [metric])
    if not rows or not all(isinstance(r[x], (int, float)) and not isinstance(r[x], bool) for r in rows):
        raise InputError(f"the x axis {x!r} must be a numeric parameter", field="--plot-x")
    lines: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for row in rows:
        lines.setdefault(tuple(row[b] for b in by), []).append(row)
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
    for key, rs in lines.items():
        xs, med, lo, hi = [], [], [], []
        for r in rs:
            vals = [
                float(v)
                for rec in records
                if rec.get("status") == "ok"
                and rec.get("params", {}).get(x) == r[x]
                and all(_group_key_value(rec.get("params", {}).get(b)) == r[b] for b in by)
                for v in [_values(rec).get(metric)]
                if isinstance(v, (int, float)) and math.isfinite(v)
            ]
            if not vals:
                continue
            xs.append(float(r[x]))
            med.append(float(np.median(vals)))
            lo.append(float(np.percentile(vals, 10)))
            hi.append(float(np.percentile(vals, 90)))
        label = ", ".join(f"{b}={v}" for b, v in zip(by, key, strict=True)) or metric
        (ln,) = ax.plot(xs, med, "o-", label=label)
        ax.fill_between(xs, lo, hi, color=ln.get_color(), alpha=0.2)
    ax.set_xlabel(x)
    ax.set_ylabel(f"{metric} (median, 10-90 % band)")
    if log:
        from matplotlib.ticker import NullFormatter

        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())  # minor labels overlap on short decades
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title(title or f"{metric} vs {x}")
    fig.tight_layout()
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png")
    finally:
        plt.close(fig)
    from calgraph.estimation.files import write_atomic

    out = write_atomic(out, buf.getvalue(), field="--plot")
    return out
