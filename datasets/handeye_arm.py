"""Hand/eye sessions from a simulated 6-DOF arm (pinocchio kinematics).

The arm is a hand-written UR5-like serial chain from standard Denavit-
Hartenberg parameters (Denavit & Hartenberg 1955; UR5 values as published by
Universal Robots), built as a ``pinocchio.Model``: joint i rotates about its
local z axis and the next joint sits at ``Tz(d_i) Tx(a_i) Rx(alpha_i)``, so
``T_base_hand(q) = prod_i Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``; the "hand" frame
is the flange.

A session samples camera views of the chessboard exactly as
:mod:`calgraph.datasets.handeye_synth` does, turns each into the hand pose that
produces it, and keeps it only if inverse kinematics reaches it inside the
joint limits with every joint above the table (z > 0). The true hand poses
are then the forward kinematics of the true joints, so ``truth.T_base_hand``
is exactly reachable.

Hand-pose noise is either on the poses (``T_meas = T_true @ Exp(xi)``, as in
the random generator) or, with ``joint_sigma_rad``, on the joints:
``q_meas = q_true + N(0, joint_sigma_rad^2 I)`` and ``T_meas = FK(q_meas)``
(``data.joints`` holds ``q_meas``). Joint noise makes the pose noise
configuration dependent and correlated; :func:`hand_pose_covariance` gives
its first-order covariance per station, and ``data.sigmas.hand_*`` hold the
RMS per-axis equivalent over the session.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.datasets.handeye_synth import DEFAULT_CAMERA, _check_setup, sample_views, session_from_views
from calgraph.datasets.registry import DatasetInfo, register
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import (
    PinholeCamera,
    invert_transform,
    rotation_about,
    rotation_angles,
    transform_from_rt,
)
from calgraph.estimation.handeye.data import HandEyeData, HandEyeSigmas
from calgraph.perception.chessboard import DEFAULT_BOARD, Chessboard

__all__ = [
    "DHParameters",
    "UR5_DH",
    "build_dh_model",
    "ur5_model",
    "forward_kinematics",
    "hand_jacobian",
    "hand_pose_covariance",
    "solve_ik",
    "make_arm_session",
]

FloatArray = NDArray[np.float64]
HAND_FRAME = "hand"


@dataclass(frozen=True)
class DHParameters:
    """Standard DH parameters of a serial arm of revolute joints (metres, radians).

    ``d``, ``a``, ``alpha`` have one entry per joint; ``q_min``/``q_max`` are
    the joint limits; ``q_home`` a configuration with the flange pointing down
    over the workspace (the inverse-kinematics start).
    """

    d: tuple[float, ...]
    a: tuple[float, ...]
    alpha: tuple[float, ...]
    q_min: tuple[float, ...]
    q_max: tuple[float, ...]
    q_home: tuple[float, ...]

    @property
    def n_joints(self) -> int:
        return len(self.d)


UR5_DH = DHParameters(
    d=(0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823),
    a=(0.0, -0.425, -0.39225, 0.0, 0.0, 0.0),
    alpha=(np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0),
    q_min=(-2 * np.pi,) * 6,
    q_max=(2 * np.pi,) * 6,
    q_home=(0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0),
)


def _dh_link(d: float, a: float, alpha: float) -> FloatArray:
    """(4, 4) ``Tz(d) Tx(a) Rx(alpha)``."""
    return transform_from_rt(rotation_about([1, 0, 0], alpha), [a, 0.0, d])


def build_dh_model(dh: DHParameters) -> Any:
    """A ``pinocchio.Model`` of the DH chain: joints ``joint1..n`` (revolute z), frame ``"hand"`` at the flange."""
    import pinocchio as pin

    model = pin.Model()
    model.name = "dh_arm"
    parent = 0
    placement = pin.SE3.Identity()
    for i in range(dh.n_joints):
        jid = model.addJoint(
            parent,
            pin.JointModelRZ(),
            placement,
            f"joint{i + 1}",
            np.array([100.0]),  # max effort (unused)
            np.array([3.0]),  # max velocity (unused)
            np.array([dh.q_min[i]]),
            np.array([dh.q_max[i]]),
        )
        link = _dh_link(dh.d[i], dh.a[i], dh.alpha[i])
        placement = pin.SE3(link[:3, :3], link[:3, 3])
        parent = jid
    model.addFrame(pin.Frame(HAND_FRAME, parent, 0, placement, pin.FrameType.OP_FRAME))
    return model


@cache
def ur5_model() -> Any:
    """The UR5-like arm as a ``pinocchio.Model`` (cached)."""
    return build_dh_model(UR5_DH)


def forward_kinematics(model: Any, q: ArrayLike) -> FloatArray:
    """(4, 4) ``T_base_hand`` of the ``"hand"`` frame at joints ``q`` (rad)."""
    import pinocchio as pin

    data = model.createData()
    fid = model.getFrameId(HAND_FRAME)
    pin.framesForwardKinematics(model, data, np.asarray(q, dtype=float))
    return np.asarray(data.oMf[fid].homogeneous, dtype=float)


def hand_jacobian(model: Any, q: ArrayLike) -> FloatArray:
    """(6, n) Jacobian of the hand pose in the hand (local) frame, rows ordered rotation first.

    ``FK(q + dq) ~= FK(q) @ Exp(J @ dq)`` with gtsam's tangent ordering
    ``(omega, v)`` (pinocchio's own ordering is linear first; rows are swapped).
    """
    import pinocchio as pin

    data = model.createData()
    J = pin.computeFrameJacobian(model, data, np.asarray(q, dtype=float), model.getFrameId(HAND_FRAME), pin.LOCAL)
    return np.vstack([J[3:], J[:3]])


def hand_pose_covariance(model: Any, q: ArrayLike, joint_sigma_rad: float | ArrayLike) -> FloatArray:
    """(6, 6) first-order covariance of the hand pose error ``xi`` (rotation first, hand frame).

    With ``q_meas = q + dq``, ``dq ~ N(0, diag(joint_sigma_rad^2))``:
    ``FK(q_meas) ~= FK(q) @ Exp(xi)``, ``cov(xi) = J diag(sigma^2) J^T``.
    """
    J = hand_jacobian(model, q)
    s = np.broadcast_to(np.asarray(joint_sigma_rad, dtype=float), (J.shape[1],))
    return J @ np.diag(s**2) @ J.T


def solve_ik(
    model: Any,
    T_base_hand: ArrayLike,
    q0: ArrayLike,
    *,
    tol: float = 1e-10,
    max_iter: int = 200,
    damping: float = 1e-8,
) -> FloatArray | None:
    """Joints reaching ``T_base_hand`` by damped Gauss-Newton on ``Log(FK(q)^-1 T)``, or None.

    Returns None when it does not converge to ``tol`` (norm of the 6-D
    error) within ``max_iter`` or leaves the joint limits.
    """
    import pinocchio as pin

    data = model.createData()
    fid = model.getFrameId(HAND_FRAME)
    T = np.asarray(T_base_hand, dtype=float)
    target = pin.SE3(T[:3, :3], T[:3, 3])
    q = np.asarray(q0, dtype=float).copy()
    for _ in range(max_iter):
        pin.framesForwardKinematics(model, data, q)
        err_se3 = data.oMf[fid].actInv(target)
        err = pin.log6(err_se3).vector
        if np.linalg.norm(err) < tol:
            q = (q + np.pi) % (2 * np.pi) - np.pi  # wrap into [-pi, pi)
            if np.any(q < model.lowerPositionLimit) or np.any(q > model.upperPositionLimit):
                return None
            return q
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
        J = pin.Jlog6(err_se3) @ J
        step = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
        n = np.linalg.norm(step)
        if n > 0.5:
            step *= 0.5 / n
        q = q + step
    return None


def _joints_above_table(model: Any, q: FloatArray) -> bool:
    import pinocchio as pin

    data = model.createData()
    pin.forwardKinematics(model, data, q)
    return all(data.oMi[j].translation[2] > 0.0 for j in range(2, model.njoints))


def _arm_truth(setup: str, rng: np.random.Generator, board: Chessboard) -> tuple[FloatArray, FloatArray]:
    """A realistic camera mount and board placement for the UR5 workspace."""
    cam_mount = transform_from_rt(
        rotation_about([0, 0, 1], rng.uniform(-np.pi, np.pi))
        @ rotation_about(_unit(rng), np.deg2rad(10) * rng.uniform()),
        np.array([*rng.uniform(-0.06, 0.06, 2), rng.uniform(0.03, 0.08)]),
    )
    # board face-up on the table (its z into the table), centre ~0.45 m in front of the base
    flip = rotation_about([1, 0, 0], np.pi) @ rotation_about([0, 0, 1], rng.uniform(-np.pi, np.pi))
    if setup == "eye_in_hand":
        centre = np.array([0.45, 0.0, 0.0]) + np.r_[rng.uniform(-0.05, 0.05, 2), 0.0]
        return cam_mount, transform_from_rt(flip, centre - flip @ board.center)
    # camera on a post looking at the workspace; board on the flange facing away from it
    eye = np.array([1.1, 0.0, 0.6]) + rng.uniform(-0.05, 0.05, 3)
    look = np.array([0.45, 0.0, 0.35])
    z = (look - eye) / np.linalg.norm(look - eye)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    X = transform_from_rt(np.stack([x, np.cross(z, x), z], axis=1), eye)
    Rb = rotation_about([1, 0, 0], np.pi) @ rotation_about([0, 0, 1], rng.uniform(-np.pi, np.pi))
    return X, transform_from_rt(Rb, np.array([0.0, 0.0, 0.01]) - Rb @ board.center)


def _unit(rng: np.random.Generator) -> FloatArray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def make_arm_session(
    n_stations: int = 20,
    setup: str = "eye_in_hand",
    sigmas: HandEyeSigmas | None = None,
    seed: int = 0,
    n_outliers: int = 0,
    measurement: str = "pose",
    *,
    joint_sigma_rad: float | None = None,
    dh: DHParameters = UR5_DH,
    board: Chessboard = DEFAULT_BOARD,
    camera: PinholeCamera = DEFAULT_CAMERA,
    X: ArrayLike | None = None,
    Y: ArrayLike | None = None,
    outlier_rot_deg: float = 5.0,
    outlier_trans_m: float = 0.02,
    max_tries: int = 5000,
) -> HandEyeData:
    """A seeded hand/eye session on a simulated UR5-like arm.

    Parameters are as in :func:`calgraph.datasets.handeye_synth.make_random_session`,
    plus ``joint_sigma_rad`` (noise on joints propagated through forward
    kinematics instead of pose noise; ``sigmas.hand_*`` are then replaced by
    the RMS per-axis equivalent) and ``dh`` (the arm). ``data.joints`` holds
    the measured joints, ``truth.T_base_hand`` the FK of the true joints.
    Default truth: a camera mounted 3-8 cm along the flange axis (eye-in-hand)
    or on a post 1.1 m from the base (eye-to-hand), the board on the table
    0.45 m in front of the base or on the flange.
    """
    _check_setup(setup)
    if not 0 <= n_outliers <= n_stations:
        raise InputError(f"n_outliers must be in [0, {n_stations}], got {n_outliers}", field="n_outliers")
    sigmas = HandEyeSigmas() if sigmas is None else sigmas
    rng = np.random.default_rng(seed)
    model = ur5_model() if dh == UR5_DH else build_dh_model(dh)
    X0, Y0 = _arm_truth(setup, rng, board)
    X_ = X0 if X is None else np.asarray(X, dtype=float)
    Y_ = Y0 if Y is None else np.asarray(Y, dtype=float)
    iX, iY = invert_transform(X_), invert_transform(Y_)

    q_true: list[FloatArray] = []
    H_true: list[FloatArray] = []
    kept: list[FloatArray] = []
    q_prev = np.asarray(dh.q_home, dtype=float)
    for _ in range(max_tries):
        view = sample_views(1, rng, board=board, camera=camera)[0]
        if kept:  # keep consecutive stations 15-60 deg apart, as the random generator does
            if not np.deg2rad(15) <= rotation_angles(kept[-1][:3, :3].T @ view[:3, :3]) <= np.deg2rad(60):
                continue
        C = invert_transform(view)
        H = Y_ @ view @ iX if setup == "eye_in_hand" else X_ @ C @ iY
        q = None
        for start in (q_prev, np.asarray(dh.q_home, dtype=float)):
            q = solve_ik(model, H, start)
            if q is not None and _joints_above_table(model, q):
                break
            q = None
        if q is None:
            continue
        kept.append(view)
        q_true.append(q)
        H_true.append(forward_kinematics(model, q))
        q_prev = q
        if len(q_true) == n_stations:
            break
    else:
        raise InputError(f"could not find {n_stations} reachable views in {max_tries} tries")

    Q = np.stack(q_true)
    Ht = np.stack(H_true)
    if setup == "eye_in_hand":
        views = np.stack([invert_transform(iX @ invert_transform(h) @ Y_) for h in Ht])
    else:
        views = np.stack([iY @ invert_transform(h) @ X_ for h in Ht])
    measured_hand = None
    joints = Q
    if joint_sigma_rad is not None:
        joints = Q + rng.normal(0.0, 1.0, Q.shape) * joint_sigma_rad
        measured_hand = np.stack([forward_kinematics(model, q) for q in joints])
        covs = np.stack([hand_pose_covariance(model, q, joint_sigma_rad) for q in Q])
        rot = float(np.sqrt(np.mean(np.trace(covs[:, :3, :3], axis1=1, axis2=2)) / 3))
        trans = float(np.sqrt(np.mean(np.trace(covs[:, 3:, 3:], axis1=1, axis2=2)) / 3))
        sigmas = replace(sigmas, hand_rot_rad=rot, hand_trans_m=trans)
    out = np.zeros(n_stations, dtype=bool)
    out[rng.choice(n_stations, size=n_outliers, replace=False)] = True
    return session_from_views(
        views,
        setup=setup,
        X=X_,
        Y=Y_,
        rng=rng,
        sigmas=sigmas,
        measurement=measurement,
        board=board,
        camera=camera,
        outliers=out,
        outlier_rot_deg=outlier_rot_deg,
        outlier_trans_m=outlier_trans_m,
        true_hand=Ht,
        measured_hand=measured_hand,
        joints=joints,
        source=(
            f"handeye_synth_arm(setup={setup}, measurement={measurement}, n={n_stations}, seed={seed}, "
            f"joint_sigma_rad={joint_sigma_rad})"
        ),
    )


def _arm_loader(seed: int = 0, n_stations: int = 20, **kw: Any) -> HandEyeData:
    return make_arm_session(n_stations=n_stations, seed=seed, **kw)


register(
    DatasetInfo(
        name="handeye_synth_arm",
        kind="handeye",
        description="Synthetic eye-in-hand session on a UR5-like arm (pinocchio FK/IK), joints stored",
        units_frames="metres, radians; X = T_hand_cam (flange), Y = T_base_target; joints in rad",
        source="synthetic, seeded (params: seed, n_stations, setup, joint_sigma_rad, sigmas, ...)",
        loader=_arm_loader,
        size_fn=lambda: "20 stations (n_stations=)",
    )
)
