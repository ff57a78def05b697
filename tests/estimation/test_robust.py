"""The one robust-kernel vocabulary: CasADi costs equal gtsam's m-estimator losses, names are checked."""

from __future__ import annotations

import casadi as ca
import gtsam
import numpy as np
import pytest

from calgraph.estimation.errors import InputError
from calgraph.estimation.robust import DEFAULT_WIDTH, KERNELS, casadi_cost, check_kernel, check_width, robust_noise

_GTSAM = {
    "huber": gtsam.noiseModel.mEstimator.Huber,
    "cauchy": gtsam.noiseModel.mEstimator.Cauchy,
    "gemanmcclure": gtsam.noiseModel.mEstimator.GemanMcClure,
    "tukey": gtsam.noiseModel.mEstimator.Tukey,
}


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("k", [None, 0.7, 3.0])
def test_casadi_cost_equals_gtsam_loss(kernel: str, k: float | None) -> None:
    m = _GTSAM[kernel].Create(DEFAULT_WIDTH[kernel] if k is None else k)
    for e in [0.0, 0.3, 0.7, 1.0, 1.345, 2.0, 4.6851, 7.5, 40.0]:
        got = float(ca.DM(casadi_cost(ca.DM(e * e), kernel, k)))
        assert got == pytest.approx(m.loss(e), rel=1e-12, abs=1e-15)


def test_no_kernel_is_half_the_squared_norm_and_leaves_the_noise_model() -> None:
    assert float(ca.DM(casadi_cost(ca.DM(4.0), None))) == 2.0
    assert float(ca.DM(casadi_cost(ca.DM(4.0), "none"))) == 2.0
    base = gtsam.noiseModel.Isotropic.Sigma(3, 0.5)
    assert robust_noise(base, None) is base


def test_robust_noise_whitens_like_the_kernel() -> None:
    """A Huber-wrapped unit model: loss of a residual far out is linear in its norm (gtsam's Robust.loss)."""
    base = gtsam.noiseModel.Unit.Create(3)
    model = robust_noise(base, "huber", 1.0)
    r = np.array([3.0, 4.0, 0.0])  # norm 5
    assert model.loss(model.squaredMahalanobisDistance(r)) == pytest.approx(1.0 * 5.0 - 0.5, rel=1e-12)


def test_bad_names_and_widths_are_input_errors() -> None:
    with pytest.raises(InputError, match="unknown robust kernel 'welsch'"):
        check_kernel("welsch")
    with pytest.raises(InputError, match="expected one of"):
        check_kernel("tukey", ("huber", "cauchy"))
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="finite number > 0"):
            check_width(bad)
    assert check_width(None) is None and check_width(2) == 2.0


def test_the_kernels_refuse_a_bad_width_for_library_callers_too() -> None:
    from calgraph.estimation.robust import m_estimator

    for bad in (-1.0, 0.0, float("nan")):
        with pytest.raises(InputError, match="finite number > 0"):
            m_estimator("huber", bad)
        with pytest.raises(InputError, match="finite number > 0"):
            casadi_cost(ca.DM(1.0), "cauchy", bad)
