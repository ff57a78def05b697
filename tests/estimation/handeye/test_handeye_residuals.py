"""Factor residuals: analytic identification Jacobians against central differences."""

from __future__ import annotations

import numpy as np
import pytest
from handeye_sim import exp_se3, make_session

from calgraph.estimation.handeye import (
    pose_residual,
    position_residual,
    reprojection_residual,
)


def _numeric_jacobians(f, X, Y, H, h=1e-6):  # type: ignore[no-untyped-def]
    """Central differences of f(X, Y, H) w.r.t. right perturbations of each pose."""
    out = []
    for which in range(3):
        cols = []
        for k in range(6):
            d = np.zeros(6)
            d[k] = h
            args_p = [X, Y, H]
            args_m = [X, Y, H]
            args_p[which] = args_p[which] @ exp_se3(d)
            args_m[which] = args_m[which] @ exp_se3(-d)
            cols.append((f(*args_p) - f(*args_m)) / (2 * h))
        out.append(np.stack(cols, axis=1))
    return out


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
@pytest.mark.parametrize("residual", ["pose", "position", "reprojection"])
def test_identification_jacobian_matches_central_differences(setup: str, residual: str) -> None:
    data = make_session(7, 3, setup=setup)
    rng = np.random.default_rng(1)
    assert data.truth is not None
    # evaluate away from the optimum so that Jr^-1(r) is not the identity
    X = data.truth.X @ exp_se3(rng.normal(0, 0.05, 6))
    Y = data.truth.Y @ exp_se3(rng.normal(0, 0.05, 6))
    H = data.T_base_hand[1]
    q = data.target_points
    assert q is not None and data.K is not None and data.T_cam_target is not None
    if residual == "pose":
        B = data.T_cam_target[1]

        def f(X, Y, H):  # type: ignore[no-untyped-def]
            return pose_residual(setup, X, Y, H, B)

    elif residual == "position":
        obs = data.observed_points[1]  # type: ignore[index]

        def f(X, Y, H):  # type: ignore[no-untyped-def]
            return position_residual(setup, X, Y, H, q, obs)

    else:
        pix = data.pixels[1]  # type: ignore[index]

        def f(X, Y, H):  # type: ignore[no-untyped-def]
            return reprojection_residual(setup, X, Y, H, q, pix, data.K, data.dist)

    r, jx, jy, jh = f(X, Y, H)
    nx, ny, nh = _numeric_jacobians(lambda *a: f(*a)[0], X, Y, H)
    scale = max(1.0, np.abs(nx).max())
    for ana, num in [(jx, nx), (jy, ny), (jh, nh)]:
        assert np.abs(ana - num).max() < 1e-5 * scale
