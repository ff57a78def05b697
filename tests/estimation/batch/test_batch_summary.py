"""Summaries: medians and p90 per group match the statistics module; the batch-summary CLI."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

import pytest
from batch_helpers import linear_fit_spec as _spec

from calgraph.estimation import batch


def test_summary_medians_and_p90_match_the_statistics_module(tmp_path: Path, cli: Any) -> None:
    spec = _spec(axes={"noise_sigma": [0.01, 1.0], "n_points": [1, 5, 50]}, params={}, seeds={"start": 0, "count": 11})
    recs = batch.run_sweep(spec, results=tmp_path / "r.jsonl").records
    group_by, metrics, rows = batch.summarize(recs, metrics=["slope_err"])
    assert group_by == ["noise_sigma", "n_points"] and len(rows) == 6
    for row in rows:
        grp = [
            r
            for r in recs
            if r["params"]["noise_sigma"] == row["noise_sigma"] and r["params"]["n_points"] == row["n_points"]
        ]
        assert row["n"] == 11
        if row["n_points"] == 1:
            assert row["failed"] == 11 and row["slope_err_median"] is None
            continue
        vals = [r["result"]["slope_err"] for r in grp]
        assert row["slope_err_median"] == pytest.approx(statistics.median(vals), rel=1e-12)
        p90 = statistics.quantiles(vals, n=10, method="inclusive")[8]
        assert row["slope_err_p90"] == pytest.approx(p90, rel=1e-12)
    # error grows with noise (the slope error is proportional to sigma for the same draws)
    by = {(r["noise_sigma"], r["n_points"]): r for r in rows}
    assert by[(1.0, 50)]["slope_err_median"] == pytest.approx(100 * by[(0.01, 50)]["slope_err_median"], rel=1e-9)

    r = cli(
        "batch-summary",
        str(tmp_path / "r.jsonl"),
        "--metrics",
        "slope_err",
        "--group-by",
        "noise_sigma,n_points",
        "--plot",
        "err.png",
        "--markdown",
        "t.md",
        "--json",
    )
    assert r.code == 0, r.stderr
    assert (tmp_path / "err.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (tmp_path / "t.md").read_text()
    assert table.splitlines()[0] == "| noise_sigma | n_points | n | failed | slope_err median | slope_err p90 |"
    assert len(table.splitlines()) == 2 + 6
    bad = cli("batch-summary", str(tmp_path / "r.jsonl"), "--group-by", "sigma")
    assert bad.code == 2 and "--group-by" in bad.stderr
