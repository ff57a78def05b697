"""Monte Carlo trial functions for :data:`estimation.batch.TASKS`: pure functions of parameters and a seed.

Each takes keyword arguments only (``seed`` plus its parameters, with defaults) and returns a flat
dict of numbers, so that a sweep (``calgraph batch``) can run it anywhere and summarise the results.
"""

from __future__ import annotations

import numpy as np

from calgraph.estimation.errors import DegenerateError

__all__ = ["linear_fit_trial", "handeye_trial"]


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


def handeye_trial(
    *,
    seed: int,
    n_stations: int = 15,
    setup: str = "eye_in_hand",
    measurement: str = "pose",
    residual: str = "pose",
    method: str = "graph",
    rot_deg: float = 0.1,
    trans_mm: float = 1.0,
    pixel_px: float = 0.5,
    n_outliers: int = 0,
    robust: str | None = None,
    errors_in_variables: bool = True,
) -> dict[str, float]:
    """One Monte Carlo hand/eye trial: a seeded random session, one calibration, its errors.

    The session is :func:`datasets.handeye_synth.make_random_session` with the same noise on hand
    and camera poses (``rot_deg`` deg, ``trans_mm`` mm per axis; target points ``trans_mm``,
    pixels ``pixel_px``), calibrated by :func:`estimation.handeye.calibrate` (``method``,
    ``residual``; no covariance, no observability check, to time the solve alone).

    Returns
    -------
    dict
        ``X_rot_err_deg``, ``X_trans_err_mm``, ``Y_rot_err_deg``, ``Y_trans_err_mm`` (errors
        against the simulated truth), ``iterations``, ``final_cost`` and ``solve_time_s``.
    """
    from calgraph.datasets.handeye_synth import make_random_session
    from calgraph.datasets.handeye_types import HandEyeSigmas
    from calgraph.estimation.geometry import pose_error
    from calgraph.estimation.handeye import calibrate

    r = float(np.deg2rad(rot_deg))
    mm = trans_mm * 1e-3
    sigmas = HandEyeSigmas(r, mm, r, mm, mm, pixel_px)
    data = make_random_session(n_stations, setup, sigmas, seed, n_outliers, measurement)
    assert data.truth is not None
    res = calibrate(
        data,
        method=method,
        residual=residual,
        robust=robust,
        errors_in_variables=errors_in_variables,
        covariance=False,
        check_observability=False,
    )
    x_rot, x_trans = pose_error(res.X, data.truth.X)
    y_rot, y_trans = pose_error(res.Y, data.truth.Y)
    return {
        "X_rot_err_deg": float(np.degrees(x_rot)),
        "X_trans_err_mm": 1e3 * x_trans,
        "Y_rot_err_deg": float(np.degrees(y_rot)),
        "Y_trans_err_mm": 1e3 * y_trans,
        "iterations": res.iterations,
        "final_cost": res.final_cost,
        "solve_time_s": res.time_s,
    }
