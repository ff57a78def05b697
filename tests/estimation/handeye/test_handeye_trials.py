"""The hand/eye Monte Carlo trial of the batch registry."""

from __future__ import annotations

import pytest

from calgraph.estimation.errors import InputError


def test_handeye_trial_recovers_exact_data_and_errors_scale_with_noise() -> None:
    from calgraph.estimation.handeye.trials import handeye_trial

    tiny = handeye_trial(seed=3, n_stations=10, rot_deg=1e-9, trans_mm=1e-9, pixel_px=1e-9)
    assert tiny["X_rot_err_deg"] < 1e-6 and tiny["X_trans_err_mm"] < 1e-6
    assert tiny["Y_rot_err_deg"] < 1e-6 and tiny["Y_trans_err_mm"] < 1e-6
    # same seed, same standard-normal draws, noise x10: to first order every error is x10 and the
    # whitened cost is unchanged (small-noise perturbation theory of the least-squares estimate)
    for measurement, residual in (("pose", "pose"), ("points", "position")):
        lo = handeye_trial(
            seed=3, n_stations=10, measurement=measurement, residual=residual, rot_deg=0.01, trans_mm=0.1
        )
        hi = handeye_trial(seed=3, n_stations=10, measurement=measurement, residual=residual, rot_deg=0.1, trans_mm=1.0)
        for k in ("X_rot_err_deg", "X_trans_err_mm", "Y_rot_err_deg", "Y_trans_err_mm"):
            assert hi[k] / lo[k] == pytest.approx(10.0, rel=0.03), k
        assert hi["final_cost"] == pytest.approx(lo["final_cost"], rel=0.01)
    with pytest.raises(InputError, match="method"):
        handeye_trial(seed=0, method="no_such_method")
