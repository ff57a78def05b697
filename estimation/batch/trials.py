"""Monte Carlo trial functions for :data:`calgraph.estimation.batch.TASKS`: pure functions of parameters and a seed.

Each takes keyword arguments only (``seed`` plus its parameters, with defaults) and returns a flat
dict of numbers, so that a sweep (``calgraph batch``) can run it anywhere and summarise the results.
The hand/eye trial is :func:`calgraph.estimation.handeye.trials.handeye_trial`.
"""

from __future__ import annotations

import numpy as np

from calgraph.estimation.errors import DegenerateError

__all__ = ["linear_fit_trial"]


def linear_fit_trial(
    *, seed: int, n_points: int = 50, noise_sigma: float = 0.1, slope: float = 2.0, intercept: float = -1.0
) -> dict[str, float]:
    """One Monte Carlo trial of a straight-line least-squares fit (a cheap, pure-numpy task).

    Draws ``x ~ U(0, 1)`` (``n_points``) and ``y = intercept + slope * x + N(0, noise_sigma^2)`` from
    ``np.random.default_rng(seed)`` and fits ``[1, x] @ [intercept, slope] = y`` with
    :func:`numpy.linalg.lstsq` (SVD). The closed form it must agree with is
    ``slope = cov(x, y) / var(x)``, ``intercept = mean(y) - slope * mean(x)``.

    Returns
    -------
    dict
        ``slope``, ``intercept`` (estimates), ``slope_err``, ``intercept_err`` (absolute errors
        against the truth) and ``residual_rms``.

    Raises
    ------
    DegenerateError
        Fewer than two points: the slope is not observable.
    """
    if n_points < 2:
        raise DegenerateError("slope of the line", f"{n_points} point(s) given, at least 2 are needed")
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 1.0, n_points)
    y = intercept + slope * x + rng.normal(0.0, noise_sigma, n_points)
    A = np.column_stack([np.ones(n_points), x])
    (b0, b1), *_ = np.linalg.lstsq(A, y, rcond=None)
    r = y - A @ np.array([b0, b1])
    return {
        "slope": float(b1),
        "intercept": float(b0),
        "slope_err": abs(float(b1) - slope),
        "intercept_err": abs(float(b0) - intercept),
        "residual_rms": float(np.sqrt(np.mean(r**2))),
    }
