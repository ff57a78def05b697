"""The CasADi re-solve of the one-stage cost agrees with gtsam's solution."""

from __future__ import annotations

import numpy as np
import pytest
from handeye_sim import make_session

from calgraph.estimation.geometry import pose_error
from calgraph.estimation.handeye import calibrate
from calgraph.estimation.handeye.casadi import casadi_handeye


@pytest.mark.parametrize(
    ("setup", "residual", "eiv"),
    [
        ("eye_in_hand", "pose", True),
        ("eye_to_hand", "pose", True),
        ("eye_in_hand", "pose", False),
        ("eye_in_hand", "position", True),
        ("eye_to_hand", "reprojection", True),
    ],
)
def test_casadi_matches_gtsam(setup: str, residual: str, eiv: bool) -> None:
    data = make_session(21, 5, setup=setup)
    res = calibrate(data, residual=residual, errors_in_variables=eiv, covariance=False)
    assert res.X_init is not None and res.Y_init is not None
    cc = casadi_handeye(
        data, res.X_init, res.Y_init, residual=residual, errors_in_variables=eiv, reference=(res.X, res.final_cost)
    )
    assert cc.rot_diff_deg < 1e-6
    assert cc.trans_diff_m < 1e-8
    assert abs(cc.cost_diff) < 1e-8 * max(1.0, res.final_cost)
    assert pose_error(cc.Y, res.Y)[1] < 1e-8
    # and the solution is not the start: both solvers moved the same way
    assert np.abs(res.X - res.X_init).max() > 1e-6


@pytest.mark.parametrize("robust", ["huber", "cauchy"])
def test_casadi_matches_gtsam_with_robust_kernel(robust: str) -> None:
    from dataclasses import replace

    from handeye_sim import exp_se3

    data = make_session(22, 6)
    assert data.T_cam_target is not None
    C = data.T_cam_target.copy()
    C[2] = C[2] @ exp_se3(np.array([0.05, 0.0, -0.05, 0.02, 0.0, 0.01]))  # an outlier: the kernel is active
    data = replace(data, T_cam_target=C)
    res = calibrate(data, robust=robust, covariance=False)
    plain = calibrate(data, covariance=False)
    assert res.X_init is not None and res.Y_init is not None
    cc = casadi_handeye(data, res.X_init, res.Y_init, robust=robust, reference=(res.X, res.final_cost))
    assert cc.rot_diff_deg < 1e-4 and cc.trans_diff_m < 1e-6
    assert abs(cc.cost_diff) < 1e-6 * max(1.0, res.final_cost)
    # the kernel changes the answer by far more than the two solvers differ
    assert pose_error(plain.X, res.X)[1] > 100 * cc.trans_diff_m
