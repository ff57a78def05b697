"""The numpy pose-graph solver (``solver="schur"``) against gtsam on the same graph, and its Lie maths against gtsam."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from calgraph.datasets.handeye_synth import make_random_session
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import pose_error
from calgraph.estimation.geometry.lie import (
    adjoint,
    adjoint_batch,
    invert_transform,
    invert_transform_batch,
    se3_exp_batch,
    se3_log_batch,
    se3_log_derivative_batch,
)
from calgraph.estimation.handeye import HandEyeSigmas, calibrate


def _twists(rng: np.random.Generator, angle: float, k: int = 40) -> np.ndarray:
    xi = rng.normal(size=(k, 6))
    xi[:, :3] *= angle * rng.uniform(0.5, 1.0, (k, 1)) / np.linalg.norm(xi[:, :3], axis=1, keepdims=True)
    xi[0, :3] = 0.0
    return xi


@pytest.mark.parametrize("angle", [1e-9, 1e-5, 1e-3, 0.05, 0.199, 0.201, 0.7, 2.0, 3.1, np.pi - 1e-7])
def test_se3_batch_maths_match_gtsam(angle: float) -> None:
    """Exp, Log, Log derivative, adjoint, inverse on stacks equal gtsam's Pose3 (both sides of the series switch)."""
    xi = _twists(np.random.default_rng(int(1e6 * angle) % 1000), angle)
    T_ref = np.stack([gtsam.Pose3.Expmap(x).matrix() for x in xi])
    np.testing.assert_allclose(se3_exp_batch(xi), T_ref, atol=2e-15)
    np.testing.assert_allclose(se3_log_batch(T_ref), [gtsam.Pose3.Logmap(gtsam.Pose3(t)) for t in T_ref], atol=1e-14)
    np.testing.assert_allclose(se3_log_derivative_batch(xi), [gtsam.Pose3.LogmapDerivative(x) for x in xi], atol=1e-13)
    np.testing.assert_allclose(adjoint_batch(T_ref), [adjoint(t) for t in T_ref], atol=1e-15)
    np.testing.assert_allclose(invert_transform_batch(T_ref), [invert_transform(t) for t in T_ref], atol=1e-14)


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
@pytest.mark.parametrize("eiv", [True, False])
def test_schur_solver_matches_gtsam(setup: str, eiv: bool) -> None:
    """Same graph, same LM: X, Y, hand poses, costs, covariances and station residuals agree with gtsam's solve."""
    for seed, (n, rot_deg, mm) in enumerate([(6, 0.05, 0.5), (15, 0.2, 2.0), (30, 0.5, 5.0)]):
        r = np.deg2rad(rot_deg)
        data = make_random_session(n, setup, HandEyeSigmas(r, 1e-3 * mm, r, 1e-3 * mm), seed)
        a = calibrate(data, solver="gtsam", errors_in_variables=eiv, check_observability=False)
        b = calibrate(data, solver="schur", errors_in_variables=eiv, check_observability=False)
        for P, Q in ((a.X, b.X), (a.Y, b.Y)):
            rot, trans = pose_error(P, Q)
            assert np.degrees(rot) < 1e-6 and trans < 1e-8
        assert abs(a.iterations - b.iterations) <= 1  # the last, tolerance-level step may fall either side
        assert b.final_cost == pytest.approx(a.final_cost, rel=1e-11)
        assert b.initial_cost == pytest.approx(a.initial_cost, rel=1e-12)
        assert b.costs[0] == pytest.approx(a.costs[0], rel=1e-12)  # the first step: same lambda, same decrease
        assert a.cov_X is not None and b.cov_X is not None and a.cov_Y is not None and b.cov_Y is not None
        np.testing.assert_allclose(b.cov_X, a.cov_X, rtol=1e-6, atol=1e-9 * np.abs(a.cov_X).max())
        np.testing.assert_allclose(b.cov_Y, a.cov_Y, rtol=1e-6, atol=1e-9 * np.abs(a.cov_Y).max())
        if eiv:
            assert a.T_base_hand is not None and b.T_base_hand is not None
            np.testing.assert_allclose(b.T_base_hand, a.T_base_hand, atol=1e-8)
        for ra, rb in zip(a.station_residuals, b.station_residuals, strict=True):
            assert rb["chi2"] == pytest.approx(ra["chi2"], rel=1e-5, abs=1e-9)


def test_schur_solver_full_hand_covariances_and_hook() -> None:
    """Per-station full hand covariances (whitened by their square-root information) and the iteration hook."""
    data = make_random_session(12, "eye_in_hand", seed=4)
    rng = np.random.default_rng(0)
    covs = []
    for _ in range(12):  # correlated (off-diagonals about a third of the diagonal: gtsam keeps them)
        M = rng.normal(size=(6, 6))
        covs.append(np.diag([3e-6] * 3 + [1e-6] * 3) + 2e-7 * M @ M.T)
    covs_a = np.stack(covs)
    seen: list[tuple[int, float, float]] = []
    a = calibrate(data, solver="gtsam", hand_covariances=covs_a, check_observability=False)
    b = calibrate(
        data,
        solver="schur",
        hand_covariances=covs_a,
        check_observability=False,
        on_iteration=lambda i, e0, e1: seen.append((i, e0, e1)),
    )
    rot, trans = pose_error(a.X, b.X)
    assert np.degrees(rot) < 1e-6 and trans < 1e-8
    assert b.final_cost == pytest.approx(a.final_cost, rel=1e-11)
    assert [s[2] for s in seen] == b.costs
    assert seen[0][1] == pytest.approx(b.initial_cost) and seen[-1][2] == b.final_cost
    assert all(e1 <= e0 for _, e0, e1 in seen)


def test_schur_solver_options() -> None:
    data = make_random_session(10, seed=2)
    zero = calibrate(data, solver="schur", max_iterations=0, covariance=False, check_observability=False)
    assert zero.iterations == 0 and zero.final_cost == zero.initial_cost
    np.testing.assert_array_equal(zero.X, zero.X_init)
    # the default solver picks the numpy path for the pose residual, gtsam where it does not apply
    assert calibrate(data, covariance=False).final_cost == pytest.approx(
        calibrate(data, solver="schur", covariance=False).final_cost, rel=0, abs=0
    )
    robust = calibrate(data, robust="huber", covariance=False)
    assert robust.final_cost == calibrate(data, robust="huber", solver="gtsam", covariance=False).final_cost
    with pytest.raises(InputError, match="schur"):
        calibrate(data, robust="huber", solver="schur")
    with pytest.raises(InputError, match="solver"):
        calibrate(data, solver="ceres")
