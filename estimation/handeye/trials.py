"""The hand/eye Monte Carlo trial of :data:`calgraph.estimation.batch.TASKS`: a pure function of a seed."""

from __future__ import annotations

import numpy as np

from calgraph.estimation.geometry import pose_error
from calgraph.estimation.handeye.data import HandEyeSigmas
from calgraph.estimation.handeye.graph import calibrate

__all__ = ["handeye_trial"]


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

    The session is :func:`calgraph.datasets.handeye_synth.make_random_session` with the same noise on hand
    and camera poses (``rot_deg`` deg, ``trans_mm`` mm per axis; target points ``trans_mm``,
    pixels ``pixel_px``), calibrated by :func:`calgraph.estimation.handeye.graph.calibrate` (``method``,
    ``residual``; no covariance, no observability check, to time the solve alone).

    Returns
    -------
    dict
        ``X_rot_err_deg``, ``X_trans_err_mm``, ``Y_rot_err_deg``, ``Y_trans_err_mm`` (errors
        against the simulated truth), ``iterations``, ``final_cost`` and ``solve_time_s``.
    """
    # the generator is imported here: calgraph.estimation.handeye does not depend on datasets/ at import time
    from calgraph.datasets.handeye_synth import make_random_session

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
