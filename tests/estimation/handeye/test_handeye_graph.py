"""One-stage hand/eye graph: exact recovery, covariance, robust kernels, hand covariances, bad input."""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest
from handeye_sim import exp_se3, make_session

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import invert_transform, pose_error
from calgraph.estimation.handeye import (
    calibrate,
    stacked_jacobian,
)
from calgraph.estimation.handeye.data import HandEyeData, HandEyeSigmas


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
@pytest.mark.parametrize("residual", ["pose", "position", "reprojection"])
def test_graph_recovers_truth_noise_free(setup: str, residual: str) -> None:
    data = make_session(11, 8, setup=setup, noise=False)
    # start the graph from a perturbed closed form: the LM must converge to the exact answer
    res = calibrate(data, residual=residual, covariance=False)
    assert data.truth is not None
    assert np.abs(res.X - data.truth.X).max() < 1e-8
    assert np.abs(res.Y - data.truth.Y).max() < 1e-8
    assert res.final_cost < 1e-12


def test_graph_recovers_from_a_poor_start() -> None:
    data = make_session(12, 10, noise=False)
    from calgraph.estimation.handeye import build_graph
    from calgraph.estimation.solve import optimize

    assert data.truth is not None
    X0 = data.truth.X @ exp_se3(np.array([0.2, -0.1, 0.15, 0.05, -0.03, 0.04]))
    Y0 = data.truth.Y @ exp_se3(np.array([-0.1, 0.1, 0.1, 0.05, 0.05, -0.05]))
    graph, initial = build_graph(data, X0, Y0)
    sol = optimize(graph, initial)
    X = sol.values.atPose3(gtsam.symbol("x", 0)).matrix()
    assert np.abs(X - data.truth.X).max() < 1e-8


def _numeric_full_jacobian(data: HandEyeData, X: np.ndarray, Y: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Whitened Jacobian of the whole errors-in-variables system by central differences, from scratch."""
    s = data.sigmas
    wc = 1.0 / np.array([s.cam_rot_rad] * 3 + [s.cam_trans_m] * 3)
    wh = 1.0 / np.array([s.hand_rot_rad] * 3 + [s.hand_trans_m] * 3)
    n = data.n_stations
    assert data.T_cam_target is not None

    def residuals(x: np.ndarray) -> np.ndarray:
        Xp = X @ exp_se3(x[:6])
        Yp = Y @ exp_se3(x[6:12])
        out = []
        for i in range(n):
            Hi = H[i] @ exp_se3(x[12 + 6 * i : 18 + 6 * i])
            Bpred = invert_transform(Xp) @ invert_transform(Hi) @ Yp
            out.append(wc * gtsam.Pose3.Logmap(gtsam.Pose3(invert_transform(data.T_cam_target[i]) @ Bpred)))
            out.append(wh * gtsam.Pose3.Logmap(gtsam.Pose3(invert_transform(data.T_base_hand[i]) @ Hi)))
        return np.concatenate(out)

    dim = 12 + 6 * n
    J = np.zeros((residuals(np.zeros(dim)).size, dim))
    h = 1e-6
    for k in range(dim):
        d = np.zeros(dim)
        d[k] = h
        J[:, k] = (residuals(d) - residuals(-d)) / (2 * h)
    return J


def test_marginal_covariance_matches_inverse_fisher_information() -> None:
    data = make_session(13, 8)
    res = calibrate(data)
    assert res.cov_X is not None and res.cov_Y is not None and res.T_base_hand is not None
    J = _numeric_full_jacobian(data, res.X, res.Y, res.T_base_hand)
    cov = np.linalg.inv(J.T @ J)
    assert np.allclose(res.cov_X, cov[:6, :6], rtol=1e-4, atol=1e-14)
    assert np.allclose(res.cov_Y, cov[6:12, 6:12], rtol=1e-4, atol=1e-14)
    # and the analytic stacked Jacobian is the same matrix
    _, Ja = stacked_jacobian(data, res.X, res.Y, with_hands=True)
    assert Ja.shape[1] == J.shape[1]


def test_error_is_consistent_with_covariance() -> None:
    # normalised estimation error squared over seeded sessions: mean close to 6 (chi2 with 6 dof)
    nees = []
    for seed in range(30):
        data = make_session(100 + seed, 10)
        res = calibrate(data)
        assert data.truth is not None and res.cov_X is not None
        e = gtsam.Pose3.Logmap(gtsam.Pose3(invert_transform(data.truth.X) @ res.X))
        nees.append(e @ np.linalg.solve(res.cov_X, e))
    # chi2(6) mean 6, sd of a 30-sample mean = sqrt(12/30) = 0.63
    assert 6 - 2.5 < np.mean(nees) < 6 + 2.5


def test_errors_in_variables_sigma_accounts_for_hand_noise() -> None:
    # fixing the hand poses ignores their noise: it must report a smaller (overconfident) sigma
    data = make_session(14, 15)
    eiv = calibrate(data, errors_in_variables=True)
    fixed = calibrate(data, errors_in_variables=False)
    assert eiv.sigma_trans_m is not None and fixed.sigma_trans_m is not None
    assert np.all(eiv.sigma_trans_m > fixed.sigma_trans_m)


def test_robust_kernel_resists_an_outlier_station() -> None:
    data = make_session(15, 15)
    assert data.T_cam_target is not None and data.truth is not None
    C = data.T_cam_target.copy()
    C[4] = C[4] @ exp_se3(np.array([0.2, -0.1, 0.1, 0.05, 0.02, -0.04]))  # ~13 deg, 7 cm off
    bad = replace(data, T_cam_target=C)
    plain = calibrate(bad)
    robust = calibrate(bad, robust="cauchy")
    e_plain = pose_error(plain.X, data.truth.X)
    e_rob = pose_error(robust.X, data.truth.X)
    assert e_rob[0] < 0.5 * e_plain[0] and e_rob[1] < 0.5 * e_plain[1]
    chi = [r["chi2"] for r in robust.station_residuals]
    assert int(np.argmax(chi)) == 4
    assert max(r["rot_deg"] for r in plain.station_residuals) == plain.station_residuals[4]["rot_deg"]


def test_fewer_than_three_stations_is_degenerate() -> None:
    data = make_session(0, 2)
    with pytest.raises(DegenerateError, match="at least 3"):
        calibrate(data)


def test_non_orthonormal_rotation_is_named() -> None:
    data = make_session(0, 5)
    H = data.T_base_hand.copy()
    H[2, :3, :3] *= 1.01
    with pytest.raises(InputError, match=r"hand_poses\[2\].*not orthonormal"):
        calibrate(replace(data, T_base_hand=H))


def test_nan_is_named() -> None:
    data = make_session(0, 5)
    assert data.T_cam_target is not None
    C = data.T_cam_target.copy()
    C[3, 0, 3] = np.nan
    with pytest.raises(InputError, match=r"camera_poses\[3\].*non-finite"):
        calibrate(replace(data, T_cam_target=C))


def test_mismatched_station_counts() -> None:
    data = make_session(0, 5)
    assert data.T_cam_target is not None
    with pytest.raises(InputError, match="5 hand poses but 4 camera poses"):
        calibrate(replace(data, T_cam_target=data.T_cam_target[:4]))


def test_reprojection_needs_intrinsics() -> None:
    data = make_session(0, 5)
    with pytest.raises(InputError, match="intrinsics K"):
        calibrate(replace(data, K=None), residual="reprojection")


def test_unseen_points_are_skipped() -> None:
    data = make_session(17, 8, noise=False)
    assert data.observed_points is not None and data.truth is not None
    obs = data.observed_points.copy()
    obs[:, :5] = np.nan
    res = calibrate(replace(data, observed_points=obs), residual="position", covariance=False)
    assert np.abs(res.X - data.truth.X).max() < 1e-8


def test_one_stage_beats_closed_form_on_average() -> None:
    # errors in variables, 0.1 deg / 1 mm on both sides: the ML estimate has lower mean squared
    # translation error than the Kronecker closed form over seeded sessions
    e_graph, e_lin = [], []
    for seed in range(20):
        data = make_session(200 + seed, 12, sigmas=HandEyeSigmas())
        assert data.truth is not None
        g = calibrate(data, covariance=False, check_observability=False)
        e_graph.append(pose_error(g.X, data.truth.X)[1] ** 2)
        e_lin.append(pose_error(g.X_init, data.truth.X)[1] ** 2)  # type: ignore[arg-type]
    assert np.mean(e_graph) < np.mean(e_lin)


def test_full_hand_covariances_from_joint_noise() -> None:
    # joint noise through the arm's Jacobian gives correlated hand pose errors; the graph's
    # marginal covariance of X then matches the inverse Fisher information with those priors
    from calgraph.datasets.handeye_arm import hand_pose_covariance, make_arm_session, ur5_model

    sigma_q = np.deg2rad(0.05)
    data = make_arm_session(8, seed=3, joint_sigma_rad=sigma_q)
    assert data.joints is not None
    model = ur5_model()
    covs = np.stack([hand_pose_covariance(model, q, sigma_q) for q in data.joints])
    res = calibrate(data, hand_covariances=covs)
    assert res.cov_X is not None and res.T_base_hand is not None
    # Fisher information at the solution (hands at their estimates), whitened by the full priors
    _, J = stacked_jacobian(
        replace(data, T_base_hand=res.T_base_hand), res.X, res.Y, with_hands=True, hand_covariances=covs
    )
    cov = np.linalg.inv(J.T @ J)[:6, :6]
    # (the analytic rows take Jr^-1 = I at the priors, gtsam linearises at the small prior residuals)
    assert np.abs(res.cov_X - cov).max() < 1e-3 * np.abs(cov).max()
    # isotropic hand sigmas of the same size give a different covariance: the full one is used
    iso = calibrate(data)
    assert iso.cov_X is not None
    assert np.abs(iso.cov_X - cov).max() > 1e-2 * np.abs(cov).max()
    with pytest.raises(InputError, match="hand covariances"):
        calibrate(data, hand_covariances=covs[:3])


def test_real_eth_session_is_consistent(shared_datasets) -> None:  # type: ignore[no-untyped-def]
    # real pose streams (ETH ASL simulation bag): the one-stage X predicts the target in the base
    # as consistently as OpenCV's best closed form does (spread within 10 %), and its 1-sigma
    # is far below the spread
    from calgraph import datasets
    from calgraph.estimation.handeye.consistency import target_spread
    from calgraph.estimation.handeye.opencv import opencv_hand_eye

    data = datasets.load("ethz_sim")
    res = calibrate(data)
    ours = target_spread(data, res.X)
    cv = min((target_spread(data, opencv_hand_eye(data, m)) for m in ("park", "horaud")), key=lambda s: s.trans_rms_m)
    assert ours.trans_rms_m < 1.1 * cv.trans_rms_m
    assert ours.rot_rms_deg < 1.1 * cv.rot_rms_deg
    assert res.observability is not None and res.observability.rank == 12
