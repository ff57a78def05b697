"""Closed-form hand/eye solvers: exact recovery on noise-free data, mutual agreement on noisy data."""

from __future__ import annotations

import numpy as np
import pytest
from handeye_sim import make_session

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import pose_error, so3_exp, so3_log
from calgraph.estimation.handeye.closed_form import LINEAR_METHODS, equation_terms, solve_linear
from calgraph.estimation.handeye.data import HandEyeSigmas


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
@pytest.mark.parametrize("method", sorted(LINEAR_METHODS))
def test_exact_recovery_noise_free(method: str, setup: str) -> None:
    data = make_session(3, 8, setup=setup, noise=False)
    X, Y = solve_linear(data, method)
    assert data.truth is not None
    assert np.abs(X - data.truth.X).max() < 1e-9
    assert np.abs(Y - data.truth.Y).max() < 1e-9


def test_equation_holds_for_truth() -> None:
    # the model equation Y = A_i X B_i, independent of any solver
    data = make_session(4, 5, setup="eye_to_hand", noise=False)
    A, B = equation_terms(data)
    assert data.truth is not None and B is not None
    for a, b in zip(A, B, strict=True):
        assert np.abs(a @ data.truth.X @ b - data.truth.Y).max() < 1e-12


def test_methods_agree_on_noisy_data() -> None:
    # 0.1 deg / 1 mm noise, 20 stations: every closed form lands within a degree and a centimetre
    # of the truth and of each other
    data = make_session(5, 20, sigmas=HandEyeSigmas())
    assert data.truth is not None
    sols = {m: solve_linear(data, m) for m in LINEAR_METHODS}
    for X, _ in sols.values():
        dr, dt = pose_error(X, data.truth.X)
        assert np.degrees(dr) < 1.0 and dt < 0.01
    Xs = [X for X, _ in sols.values()]
    for Xa in Xs:
        for Xb in Xs:
            dr, dt = pose_error(Xa, Xb)
            assert np.degrees(dr) < 1.0 and dt < 0.01


def test_so3_log_exp_roundtrip_near_pi() -> None:
    rng = np.random.default_rng(0)
    for th in [1e-10, 0.3, 2.0, np.pi - 1e-7]:
        k = rng.normal(size=3)
        w = th * k / np.linalg.norm(k)
        R = so3_exp(w)
        assert np.abs(so3_exp(so3_log(R)) - R).max() < 1e-6


def test_unknown_method_is_input_error() -> None:
    with pytest.raises(InputError, match="unknown linear method"):
        solve_linear(make_session(0, 4), "magic")
