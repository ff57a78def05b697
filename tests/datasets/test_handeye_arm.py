"""The simulated arm: pinocchio FK against a numpy DH product, Jacobian, IK, and the sessions built on it."""

from __future__ import annotations

import gtsam
import numpy as np
import pinocchio as pin
import pytest

from calgraph import datasets
from calgraph.datasets.handeye_arm import (
    UR5_DH,
    forward_kinematics,
    hand_jacobian,
    hand_pose_covariance,
    make_arm_session,
    solve_ik,
    ur5_model,
)
from calgraph.estimation.geometry import PinholeCamera, invert_transform, project_points
from calgraph.estimation.handeye.data import HandEyeSigmas
from calgraph.perception.chessboard import Chessboard

EXACT = HandEyeSigmas(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _dh_product(q: np.ndarray) -> np.ndarray:
    """Independent standard-DH forward kinematics: prod Rz(q) Tz(d) Tx(a) Rx(alpha), written out entrywise."""
    T = np.eye(4)
    for qi, d, a, al in zip(q, UR5_DH.d, UR5_DH.a, UR5_DH.alpha, strict=True):
        ct, st, ca, sa = np.cos(qi), np.sin(qi), np.cos(al), np.sin(al)
        A = np.array(
            [
                [ct, -st * ca, st * sa, a * ct],
                [st, ct * ca, -ct * sa, a * st],
                [0.0, sa, ca, d],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        T = T @ A
    return T


def _log(T: np.ndarray) -> np.ndarray:
    return np.asarray(gtsam.Pose3.Logmap(gtsam.Pose3(T)))


def test_fk_matches_dh_product() -> None:
    rng = np.random.default_rng(0)
    model = ur5_model()
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 6)
        np.testing.assert_allclose(forward_kinematics(model, q), _dh_product(q), atol=1e-12)
    # UR5 at zero: arm stretched along -x, flange at x = -(0.425 + 0.39225), y = -(0.10915 + 0.0823)
    np.testing.assert_allclose(
        forward_kinematics(model, np.zeros(6))[:3, 3], [-0.81725, -0.19145, 0.089159 - 0.09465], atol=1e-12
    )


def test_hand_jacobian_matches_numerical_derivative() -> None:
    model = ur5_model()
    q = np.array([0.3, -1.2, 1.4, -0.8, -1.5, 0.7])
    J = hand_jacobian(model, q)
    T0 = forward_kinematics(model, q)
    h = 1e-6
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = h
        plus = _log(invert_transform(T0) @ forward_kinematics(model, q + dq))
        minus = _log(invert_transform(T0) @ forward_kinematics(model, q - dq))
        np.testing.assert_allclose((plus - minus) / (2 * h), J[:, k], atol=1e-7)
    C = hand_pose_covariance(model, q, 0.01)
    np.testing.assert_allclose(C, 1e-4 * J @ J.T, atol=1e-15)


def test_ik_reaches_forward_kinematics_of_random_configurations() -> None:
    rng = np.random.default_rng(1)
    model = ur5_model()
    for _ in range(10):
        q_ref = np.asarray(UR5_DH.q_home) + rng.uniform(-0.6, 0.6, 6)
        T = forward_kinematics(model, q_ref)
        q = solve_ik(model, T, UR5_DH.q_home)
        assert q is not None
        np.testing.assert_allclose(forward_kinematics(model, q), T, atol=1e-9)


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_arm_session_exact_and_in_view(setup: str) -> None:
    d = make_arm_session(15, setup, sigmas=EXACT, seed=3)
    model = ur5_model()
    X, Y = d.truth.X, d.truth.Y
    assert d.joints is not None and d.joints.shape == (15, 6)
    cam = PinholeCamera()
    for q, H, C in zip(d.joints, d.T_base_hand, d.T_cam_target, strict=True):
        np.testing.assert_allclose(_dh_product(q), H, atol=1e-12)  # the hand poses are FK of the stored joints
        if setup == "eye_in_hand":
            np.testing.assert_allclose(H @ X @ C, Y, atol=1e-9)
        else:
            np.testing.assert_allclose(X @ C, H @ Y, atol=1e-9)
        p_cam = (C @ _board_h().T).T[:, :3]
        uv = project_points(p_cam, cam.K, cam.dist)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < 1280) & (uv[:, 1] >= 0) & (uv[:, 1] < 720) & (p_cam[:, 2] > 0)
        assert inside.mean() >= 0.75  # the target is in view
        assert np.all(np.abs(q) <= np.pi)  # within limits (wrapped)
    # every joint origin above the table
    data = model.createData()
    for q in d.joints:
        pin.forwardKinematics(model, data, q)
        assert min(data.oMi[j].translation[2] for j in range(2, model.njoints)) > 0


def _board_h() -> np.ndarray:
    p = Chessboard().points
    return np.c_[p, np.ones(len(p))]


def test_joint_noise_propagates_through_fk() -> None:
    sigma_q = np.deg2rad(0.05)
    d = make_arm_session(
        60, "eye_in_hand", sigmas=HandEyeSigmas(cam_rot_rad=0.0, cam_trans_m=0.0), seed=4, joint_sigma_rad=sigma_q
    )
    for q, H in zip(d.joints, d.T_base_hand, strict=True):
        np.testing.assert_allclose(_dh_product(q), H, atol=1e-12)  # measured pose = FK(measured joints)
    xi = np.stack([_log(invert_transform(t) @ m) for t, m in zip(d.truth.T_base_hand, d.T_base_hand, strict=True)])
    rms_rot = np.sqrt(np.mean(xi[:, :3] ** 2))
    rms_trans = np.sqrt(np.mean(xi[:, 3:] ** 2))
    # the stored per-axis sigmas are the first-order RMS equivalent of the joint noise
    assert rms_rot / d.sigmas.hand_rot_rad == pytest.approx(1.0, abs=0.2)
    assert rms_trans / d.sigmas.hand_trans_m == pytest.approx(1.0, abs=0.2)
    # six joints of 0.05 deg: the hand rotation noise is of the same order, not zero nor huge
    assert 0.3 * sigma_q < d.sigmas.hand_rot_rad < 3 * sigma_q


def test_arm_registry_and_determinism() -> None:
    a = datasets.load("handeye_synth_arm", seed=5, n_stations=6)
    b = datasets.load("handeye_synth_arm", seed=5, n_stations=6)
    assert a.n_stations == 6 and a.setup == "eye_in_hand"
    np.testing.assert_array_equal(a.joints, b.joints)
    np.testing.assert_array_equal(a.T_cam_target, b.T_cam_target)
