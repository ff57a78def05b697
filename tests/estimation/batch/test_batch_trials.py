"""Trial functions of the batch registry: each against an independent closed form."""

from __future__ import annotations

import numpy as np
import pytest

from calgraph.estimation.batch.trials import linear_fit_trial
from calgraph.estimation.errors import DegenerateError


def closed_form_line(seed: int, n: int, sigma: float, slope: float, intercept: float) -> tuple[float, float]:
    """slope = cov(x, y) / var(x), intercept = mean(y) - slope mean(x), from the task's own draws."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 1.0, n)
    y = intercept + slope * x + rng.normal(0.0, sigma, n)
    b1 = float(np.sum((x - x.mean()) * (y - y.mean())) / np.sum((x - x.mean()) ** 2))
    return b1, float(y.mean() - b1 * x.mean())


def test_linear_fit_task_matches_closed_form() -> None:
    for seed, sigma in [(0, 0.1), (7, 2.0), (123, 1e-6)]:
        r = linear_fit_trial(seed=seed, n_points=40, noise_sigma=sigma, slope=-3.0, intercept=0.5)
        b1, b0 = closed_form_line(seed, 40, sigma, -3.0, 0.5)
        assert r["slope"] == pytest.approx(b1, rel=1e-10, abs=1e-12)
        assert r["intercept"] == pytest.approx(b0, rel=1e-10, abs=1e-12)
        assert r["slope_err"] == pytest.approx(abs(b1 + 3.0), abs=1e-10)
    with pytest.raises(DegenerateError, match="slope"):
        linear_fit_trial(seed=0, n_points=1)
