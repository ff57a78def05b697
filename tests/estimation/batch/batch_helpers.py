"""Shared by the batch tests: the linear-fit sweep spec most of them run."""

from __future__ import annotations

from typing import Any

from calgraph.estimation import batch


def linear_fit_spec(**over: Any) -> batch.SweepSpec:
    """40 linear_fit tasks (4 noise levels x 10 seeds, 25 points), with ``over`` replacing spec keys."""
    raw: dict[str, Any] = {
        "job": "linear_fit",
        "params": {"n_points": 25},
        "axes": {"noise_sigma": [0.01, 0.1, 1.0, 3.0]},
        "seeds": {"start": 0, "count": 10},
    }
    raw.update(over)
    return batch.parse_spec(raw)
