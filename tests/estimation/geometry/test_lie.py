"""Group laws of calgraph.estimation.geometry.lie: SO(3), SE(3), SE(2) and quaternions.

In the style of jaxlie's group-axiom tests: every law is checked on random elements (hypothesis, bounded
examples) and on deliberately near-singular ones (rotation angles at 0, near the small-angle branch at
1e-8, and within 1e-12 .. 1e-6 of pi, where the log switches to its near-pi branch). Independent
references: scipy's matrix exponential, OpenCV's Rodrigues and gtsam (``Rot3``, ``Pose3``; its tangent is
``(omega, v)``, rotation first, as ours).
"""

import math

import cv2
import gtsam
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import (
    adjoint,
    as_rotation,
    as_transform,
    compose_planar,
    invert_transform,
    matrices_from_quat_xyzw,
    matrix_from_quat_wxyz,
    mean_transform,
    planar_pose_from_matrix,
    planar_pose_matrix,
    pose_error,
    project_to_so3,
    quat_wxyz_from_matrix,
    quat_xyzw_from_matrices,
    relative_planar,
    rotation_about,
    rotation_angle,
    rotation_angles,
    skew,
    so3_exp,
    so3_exp_batch,
    so3_log,
    so3_log_batch,
    transform_from_rt,
    transform_from_twist,
    twist_from_transform,
    uniform_rotation,
)

PI = math.pi
EXAMPLES = settings(max_examples=30, deadline=None)

#: rotation angles that hit the branches of exp/log: 0, tiny, either side of the 1e-8 small-angle switch,
#: ordinary, either side of the pi - 1e-6 near-pi switch, and within 1e-12 of pi
SPECIAL_ANGLES = [
    0.0,
    1e-15,
    1e-12,
    1e-9,
    1e-8 * (1 - 1e-6),
    1e-8 * (1 + 1e-6),
    1e-6,
    0.3,
    PI / 2,
    2.5,
    PI - 1e-3,
    PI - 1.001e-6,
    PI - 1e-6,
    PI - 0.999e-6,
    PI - 1e-7,
    PI - 1e-9,
    PI - 1e-12,
]


def _axes() -> np.ndarray:
    """(16, 3) unit axes: the coordinate axes, two diagonals and seeded random ones."""
    rng = np.random.default_rng(12)
    fixed = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [1, -2, 0.5]], dtype=float)
    a = np.vstack([fixed, rng.normal(size=(11, 3))])
    return a / np.linalg.norm(a, axis=1, keepdims=True)


AXES = _axes()

#: accuracy of our SO(3) log: the Rodrigues inverse ``th / (2 sin th) * vee(R - R^T)`` loses eps / (pi - th),
#: about 2e-10 just below its near-pi switch at pi - 1e-6 (gtsam's Rot3.Logmap stays near 1e-15 there)
LOG_ATOL = 1e-9


def _pose3_log_atol(angle: float) -> float:
    """Accuracy of gtsam 4.3's Pose3.Logmap (our twist_from_transform): it loses digits in v for rotation
    angles between about pi - 3e-3 and pi - 1e-5 (up to 9e-8 at pi - 1e-3, seen against scipy's expm)."""
    return 2e-7 if PI - 3e-3 < angle < PI - 1e-5 else 1e-9


finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
axis_st = st.tuples(finite, finite, finite).filter(lambda v: np.linalg.norm(v) > 0.1).map(lambda v: np.array(v))
angle_st = st.one_of(st.sampled_from(SPECIAL_ANGLES), st.floats(0.0, PI - 1e-12))
#: rotation vectors with angle in [0, pi), where log(exp(w)) = w
rotvec_st = st.builds(lambda a, th: th * a / np.linalg.norm(a), axis_st, angle_st)
trans_st = st.tuples(*[st.floats(-5.0, 5.0, allow_nan=False)] * 3).map(lambda v: np.array(v))
twist_st = st.builds(lambda w, v: np.concatenate([w, v]), rotvec_st, trans_st)
seed_st = st.integers(0, 2**32 - 1)
vec6 = st.lists(st.floats(-3, 3, allow_nan=False), min_size=6, max_size=6)


def _rotation(seed: int) -> np.ndarray:
    return uniform_rotation(np.random.default_rng(seed))


def _transform(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return transform_from_rt(uniform_rotation(rng), rng.normal(scale=3.0, size=3))


def _hat(xi: np.ndarray) -> np.ndarray:
    """(4, 4) se(3) matrix of ``(omega, v)``."""
    H = np.zeros((4, 4))
    H[:3, :3] = skew(xi[:3])
    H[:3, 3] = xi[3:]
    return H


def _wrap(a: float) -> float:
    return float(np.angle(np.exp(1j * a)))


# --------------------------------------------------------------------------- SO(3) exp / log


@pytest.mark.parametrize("angle", SPECIAL_ANGLES)
def test_so3_exp_log_round_trips_at_special_angles(angle):
    for a in AXES:
        w = angle * a
        R = so3_exp(w)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-14) and np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        assert np.allclose(so3_log(R), w, rtol=0, atol=LOG_ATOL), (angle, a)
        assert np.allclose(so3_exp(so3_log(R)), R, rtol=0, atol=LOG_ATOL), (angle, a)
        assert rotation_angle(R) == pytest.approx(angle, abs=1e-12)
    W = angle * AXES
    Rs = so3_exp_batch(W)
    assert np.allclose(Rs, [so3_exp(w) for w in W], rtol=0, atol=1e-14)
    assert np.allclose(so3_log_batch(Rs), [so3_log(R) for R in Rs], rtol=0, atol=LOG_ATOL)
    assert np.allclose(so3_log_batch(Rs), W, rtol=0, atol=LOG_ATOL)
    # rotation_angles is the arccos of the trace: it loses about sqrt(eps) near 0 and pi
    assert np.allclose(rotation_angles(Rs), angle, rtol=0, atol=1e-7)


def test_so3_log_at_exactly_pi_gives_either_sign():
    for a in AXES:
        R = so3_exp(PI * a)
        w = so3_log(R)
        assert np.linalg.norm(w) == pytest.approx(PI, abs=1e-12)
        assert min(np.abs(w - PI * a).max(), np.abs(w + PI * a).max()) < 1e-12
        assert np.allclose(so3_exp(w), R, rtol=0, atol=1e-12)
        assert np.allclose(so3_log_batch(R[None])[0], w, rtol=0, atol=1e-14)


def test_so3_log_is_continuous_across_the_near_pi_switch():
    # the log must not jump where it changes formula (angle pi - 1e-6)
    for a in AXES:
        lo, hi = so3_log(so3_exp((PI - 1e-6 - 1e-10) * a)), so3_log(so3_exp((PI - 1e-6 + 1e-10) * a))
        assert np.abs(hi - lo).max() < 1e-9


@EXAMPLES
@given(rotvec_st)
def test_so3_log_of_exp_is_identity_below_pi(w):
    R = so3_exp(w)
    assert np.allclose(so3_log(R), w, rtol=0, atol=LOG_ATOL)
    assert np.allclose(so3_log_batch(R[None])[0], w, rtol=0, atol=LOG_ATOL)
    assert np.allclose(so3_exp_batch(w[None])[0], R, rtol=0, atol=1e-14)


@EXAMPLES
@given(seed_st)
def test_so3_exp_of_log_is_identity_for_any_rotation(seed):
    R = _rotation(seed)
    w = so3_log(R)
    assert np.linalg.norm(w) <= PI + 1e-12
    assert np.allclose(so3_exp(w), R, rtol=0, atol=LOG_ATOL)
    assert rotation_angle(R) == pytest.approx(np.linalg.norm(w), abs=LOG_ATOL)


@EXAMPLES
@given(rotvec_st)
def test_so3_exp_and_log_match_gtsam_and_opencv(w):
    R = so3_exp(w)
    assert np.allclose(R, gtsam.Rot3.Expmap(w).matrix(), rtol=0, atol=1e-12)
    assert np.allclose(R, cv2.Rodrigues(w)[0], rtol=0, atol=1e-12)
    assert np.allclose(R, scipy.linalg.expm(skew(w)), rtol=0, atol=1e-12)
    if np.linalg.norm(w) < PI - 1e-6:  # gtsam and our log agree up to the sign ambiguity at pi
        assert np.allclose(so3_log(R), gtsam.Rot3.Logmap(gtsam.Rot3(R)), rtol=0, atol=1e-9)


@EXAMPLES
@given(rotvec_st, seed_st)
def test_so3_exp_laws(w, seed):
    R = so3_exp(w)
    # exp(-w) = exp(w)^-1 = exp(w)^T; exp(s w) exp(t w) = exp((s + t) w); conjugation Q exp(w) Q^T = exp(Q w)
    assert np.allclose(so3_exp(-w), R.T, rtol=0, atol=1e-14)
    assert np.allclose(so3_exp(0.3 * w) @ so3_exp(0.7 * w), R, rtol=0, atol=1e-13)
    Q = _rotation(seed)
    assert np.allclose(Q @ R @ Q.T, so3_exp(Q @ w), rtol=0, atol=1e-13)
    n = np.linalg.norm(w)
    if n > 0:
        assert np.allclose(rotation_about(w, n), R, rtol=0, atol=1e-13)
        assert np.allclose(rotation_about(7.0 * w, n), R, rtol=0, atol=1e-13)


@EXAMPLES
@given(trans_st, trans_st)
def test_skew_is_the_cross_product(a, b):
    assert np.allclose(skew(a) @ b, np.cross(a, b), rtol=0, atol=1e-12)
    assert np.allclose(skew(a), -skew(a).T)


@EXAMPLES
@given(seed_st)
def test_rotation_angle_and_angles(seed):
    R = _rotation(seed)
    th = rotation_angle(R)
    assert 0.0 <= th <= PI
    assert th == pytest.approx(np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(R))), abs=1e-9)
    assert rotation_angle(R.T) == pytest.approx(th, abs=1e-14)
    Rs = np.stack([R, R.T, np.eye(3)])
    assert np.allclose(rotation_angles(Rs), [th, th, 0.0], rtol=0, atol=1e-7)


@EXAMPLES
@given(seed_st)
def test_uniform_rotation_and_projection_give_rotations(seed):
    R = _rotation(seed)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-14) and np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    assert np.allclose(project_to_so3(R), R, rtol=0, atol=1e-14)
    assert np.allclose(as_rotation(R), R, rtol=0, atol=1e-14)
    noisy = R + np.random.default_rng(seed).normal(scale=1e-3, size=(3, 3))
    P = project_to_so3(noisy)
    assert np.allclose(P.T @ P, np.eye(3), atol=1e-14) and np.linalg.det(P) == pytest.approx(1.0, abs=1e-14)
    assert np.abs(P - R).max() < 1e-2


# --------------------------------------------------------------------------- quaternions


def _quat_mul_wxyz(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p q`` of ``(w, x, y, z)`` quaternions."""
    pw, pv, qw, qv = p[0], p[1:], q[0], q[1:]
    return np.concatenate([[pw * qw - pv @ qv], pw * qv + qw * pv + np.cross(pv, qv)])


quat_st = st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 4).filter(lambda q: np.linalg.norm(q) > 0.1)


@pytest.mark.parametrize("angle", SPECIAL_ANGLES + [PI])
def test_quaternion_round_trip_at_special_angles(angle):
    for a in AXES:
        R = so3_exp(angle * a)
        q = quat_wxyz_from_matrix(R)
        expected = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * a])
        assert q[0] >= 0 and np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
        assert np.allclose(matrix_from_quat_wxyz(q), R, rtol=0, atol=1e-14)
        assert min(np.abs(q - expected).max(), np.abs(q + expected).max()) < 1e-12
        assert np.allclose(matrix_from_quat_wxyz(expected), R, rtol=0, atol=1e-14)


@EXAMPLES
@given(quat_st, quat_st)
def test_quaternion_laws(q1, q2):
    q1, q2 = np.array(q1), np.array(q2)
    R1 = matrix_from_quat_wxyz(q1)
    # q and -q (and any positive or negative multiple) are the same rotation
    assert np.allclose(matrix_from_quat_wxyz(-q1), R1, rtol=0, atol=1e-14)
    assert np.allclose(matrix_from_quat_wxyz(3.5 * q1), R1, rtol=0, atol=1e-14)
    # the Hamilton product is the matrix product
    R12 = matrix_from_quat_wxyz(_quat_mul_wxyz(q1, q2))
    assert np.allclose(R12, R1 @ matrix_from_quat_wxyz(q2), rtol=0, atol=1e-13)
    # matrix -> quaternion gives back the unit quaternion with w >= 0
    u = q1 / np.linalg.norm(q1)
    q = quat_wxyz_from_matrix(R1)
    assert np.allclose(q, u if u[0] >= 0 else -u, rtol=0, atol=1e-12) or abs(u[0]) < 1e-12
    # gtsam's constructor Rot3.Quaternion(w, x, y, z) as an independent reference
    assert np.allclose(R1, gtsam.Rot3.Quaternion(*u).matrix(), rtol=0, atol=1e-13)


@EXAMPLES
@given(st.lists(seed_st, min_size=1, max_size=6))
def test_batch_xyzw_quaternions_agree_with_wxyz(seeds):
    Rs = np.stack([_rotation(s) for s in seeds])
    Q = quat_xyzw_from_matrices(Rs)
    assert Q.shape == (len(seeds), 4) and np.all(Q[:, 3] >= 0)
    for R, q in zip(Rs, Q, strict=True):
        assert np.allclose(q, np.roll(quat_wxyz_from_matrix(R), -1), rtol=0, atol=1e-15)
    assert np.allclose(matrices_from_quat_xyzw(Q), Rs, rtol=0, atol=1e-14)
    assert np.allclose(matrices_from_quat_xyzw(-2.0 * Q), Rs, rtol=0, atol=1e-14)
    # any leading shape
    Rs2 = np.stack([Rs, Rs.transpose(0, 2, 1)])
    assert quat_xyzw_from_matrices(Rs2).shape == (2, len(seeds), 4)
    assert np.allclose(matrices_from_quat_xyzw(quat_xyzw_from_matrices(Rs2)), Rs2, rtol=0, atol=1e-14)


@settings(max_examples=50, deadline=None)
@given(vec6)
def test_quaternion_round_trip_and_angle(xi):
    w = np.array(xi[:3])
    R = gtsam.Rot3.Expmap(w).matrix()
    q = quat_wxyz_from_matrix(R)
    assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
    assert np.allclose(matrix_from_quat_wxyz(q), R, atol=1e-12)
    assert rotation_angle(R) == pytest.approx(np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(R))), abs=1e-9)


# --------------------------------------------------------------------------- SE(3)


@EXAMPLES
@given(twist_st)
def test_se3_exp_log_round_trip(xi):
    T = transform_from_twist(xi)
    assert np.allclose(T, scipy.linalg.expm(_hat(xi)), rtol=0, atol=1e-10)
    assert np.allclose(T[3], [0, 0, 0, 1]) and np.allclose(T[:3, :3], so3_exp(xi[:3]), rtol=0, atol=1e-12)
    assert np.allclose(twist_from_transform(T), xi, rtol=0, atol=_pose3_log_atol(np.linalg.norm(xi[:3])))
    assert np.allclose(transform_from_twist(-xi), invert_transform(T), rtol=0, atol=1e-10)


@EXAMPLES
@given(seed_st)
def test_se3_exp_of_log_is_identity_for_any_transform(seed):
    T = _transform(seed)
    xi = twist_from_transform(T)
    assert np.linalg.norm(xi[:3]) <= PI + 1e-12
    # gtsam's Pose3.Logmap loses accuracy in v just below pi (see _pose3_log_atol)
    assert np.allclose(transform_from_twist(xi), T, rtol=0, atol=max(1e-10, _pose3_log_atol(np.linalg.norm(xi[:3]))))


@pytest.mark.parametrize("angle", SPECIAL_ANGLES)
def test_se3_exp_log_at_special_angles(angle):
    v = np.array([0.3, -1.2, 2.0])
    for a in AXES[:6]:
        xi = np.concatenate([angle * a, v])
        T = transform_from_twist(xi)
        assert np.allclose(T, scipy.linalg.expm(_hat(xi)), rtol=0, atol=1e-10)
        tol = _pose3_log_atol(angle)
        assert np.allclose(transform_from_twist(twist_from_transform(T)), T, rtol=0, atol=tol)
        assert np.allclose(twist_from_transform(T), xi, rtol=0, atol=tol)


@EXAMPLES
@given(seed_st, seed_st)
def test_se3_inverse_and_composition_laws(s1, s2):
    A, B = _transform(s1), _transform(s2)
    Ai = invert_transform(A)
    assert np.allclose(Ai @ A, np.eye(4), rtol=0, atol=1e-13) and np.allclose(A @ Ai, np.eye(4), rtol=0, atol=1e-13)
    assert np.allclose(Ai, np.linalg.inv(A), rtol=0, atol=1e-12)
    assert np.allclose(invert_transform(Ai), A, rtol=0, atol=1e-13)
    assert np.allclose(invert_transform(A @ B), invert_transform(B) @ Ai, rtol=0, atol=1e-12)
    assert np.allclose(invert_transform(np.eye(4)), np.eye(4))
    # points: p_a = T_a_b p_b and back
    p = np.array([0.4, -2.0, 1.5, 1.0])
    assert np.allclose(Ai @ (A @ p), p, rtol=0, atol=1e-12)
    assert np.allclose(transform_from_rt(A[:3, :3], A[:3, 3]), A)
    assert np.allclose(as_transform(A), A, rtol=0, atol=1e-14)


@EXAMPLES
@given(seed_st, twist_st)
def test_adjoint_law(seed, xi):
    T = _transform(seed)
    Ad = adjoint(T)
    assert np.allclose(T @ transform_from_twist(xi) @ invert_transform(T), transform_from_twist(Ad @ xi), atol=1e-9)
    assert np.allclose(T @ _hat(xi) @ invert_transform(T), _hat(Ad @ xi), rtol=0, atol=1e-10)
    assert np.allclose(Ad, gtsam.Pose3(T).AdjointMap(), rtol=0, atol=1e-12)
    assert np.allclose(adjoint(invert_transform(T)), np.linalg.inv(Ad), rtol=0, atol=1e-10)


@EXAMPLES
@given(seed_st, seed_st)
def test_adjoint_is_a_homomorphism(s1, s2):
    A, B = _transform(s1), _transform(s2)
    assert np.allclose(adjoint(A @ B), adjoint(A) @ adjoint(B), rtol=0, atol=1e-11)
    assert np.allclose(adjoint(np.eye(4)), np.eye(6))


@EXAMPLES
@given(seed_st, st.integers(1, 7))
def test_mean_of_identical_transforms_is_the_transform(seed, n):
    T = _transform(seed)
    assert np.allclose(mean_transform(np.stack([T] * n)), T, rtol=0, atol=1e-12)


def test_mean_transform_of_symmetric_perturbations():
    T = _transform(3)
    d = np.array([0.01, -0.02, 0.015])
    Ts = np.stack([T @ transform_from_rt(so3_exp(d), d), T @ transform_from_rt(so3_exp(-d), -d)])
    M = mean_transform(Ts)
    assert np.allclose(M[:3, :3], T[:3, :3], rtol=0, atol=1e-12)
    assert np.allclose(M[:3, 3], Ts[:, :3, 3].mean(axis=0), rtol=0, atol=1e-14)


@EXAMPLES
@given(seed_st, seed_st, seed_st)
def test_pose_error_laws(s1, s2, s3):
    A, B, Q = _transform(s1), _transform(s2), _rotation(s3)
    assert pose_error(A, A) == pytest.approx((0.0, 0.0), abs=1e-12)
    rot, trans = pose_error(A, B)
    assert rot == pytest.approx(rotation_angle(B[:3, :3].T @ A[:3, :3]), abs=1e-15)
    assert trans == pytest.approx(np.linalg.norm(A[:3, 3] - B[:3, 3]), abs=1e-15)
    assert pose_error(B, A) == pytest.approx((rot, trans), abs=1e-12)
    # a common left rotation of both rotation parts changes nothing
    QA, QB = A.copy(), B.copy()
    QA[:3, :3], QB[:3, :3] = Q @ A[:3, :3], Q @ B[:3, :3]
    assert pose_error(QA, QB) == pytest.approx((rot, trans), abs=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 0.5, PI - 1e-9])
def test_pose_error_of_a_known_perturbation(angle):
    T = _transform(5)
    d = transform_from_rt(so3_exp(angle * AXES[4]), [0.0, 0.0, 0.0])
    rot, trans = pose_error(T @ d, T)
    assert rot == pytest.approx(angle, abs=1e-12) and trans == 0.0


def test_as_transform_refuses_bad_blocks():
    T = np.eye(4)
    T[0, 0] = 1.1
    with pytest.raises(InputError, match="orthonormal"):
        as_transform(T, field="hand_poses[3]")
    T = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(InputError, match="reflection"):
        as_transform(T)
    T = np.eye(4)
    T[1, 3] = np.nan
    with pytest.raises(InputError, match=r"\[camera_poses\[0\]\].*non-finite"):
        as_transform(T, field="camera_poses[0]")
    with pytest.raises(InputError, match="4x4"):
        as_transform(np.eye(3))
    with pytest.raises(InputError, match="no direction"):
        matrix_from_quat_wxyz([0, 0, 0, 0])


# --------------------------------------------------------------------------- SE(2), planar poses

planar_st = st.tuples(
    st.floats(-10, 10, allow_nan=False), st.floats(-10, 10, allow_nan=False), st.floats(-7, 7, allow_nan=False)
).map(lambda p: np.array(p))


def _same_planar(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> bool:
    return bool(np.allclose(a[:2], b[:2], rtol=0, atol=atol) and abs(_wrap(a[2] - b[2])) < atol)


@EXAMPLES
@given(planar_st, planar_st, planar_st)
def test_planar_helpers_match_the_4x4_matrices(a, b, c):
    A, B = planar_pose_matrix(a), planar_pose_matrix(b)
    assert _same_planar(compose_planar(a, b), planar_pose_from_matrix(A @ B))
    assert _same_planar(relative_planar(a, b), planar_pose_from_matrix(invert_transform(A) @ B))
    assert np.allclose(planar_pose_matrix(planar_pose_from_matrix(A)), A, rtol=0, atol=1e-12)
    assert np.allclose(A[:3, :3], so3_exp([0.0, 0.0, a[2]]), rtol=0, atol=1e-12)
    # group laws: identity, inverse, associativity; the yaw comes back wrapped to (-pi, pi]
    zero = np.zeros(3)
    assert _same_planar(compose_planar(a, zero), a) and _same_planar(compose_planar(zero, a), a)
    assert np.allclose(relative_planar(a, a), zero, rtol=0, atol=1e-12)
    assert _same_planar(compose_planar(a, relative_planar(a, b)), b)
    assert _same_planar(compose_planar(compose_planar(a, b), c), compose_planar(a, compose_planar(b, c)), 1e-8)
    assert -PI <= compose_planar(a, b)[2] <= PI and -PI <= relative_planar(a, b)[2] <= PI


@settings(max_examples=50, deadline=None)
@given(vec6, vec6)
def test_planar_pose_helpers_match_gtsam_pose2(a, b):
    from calgraph.estimation.geometry import (
        compose_planar,
        planar_pose_from_matrix,
        planar_pose_matrix,
        relative_planar,
    )

    pa, pb = np.array(a[:3]), np.array(b[:3])
    Ga, Gb = gtsam.Pose2(*pa), gtsam.Pose2(*pb)
    for got, ref in ((compose_planar(pa, pb), Ga.compose(Gb)), (relative_planar(pa, pb), Ga.between(Gb))):
        assert np.allclose(got[:2], [ref.x(), ref.y()], atol=1e-9)
        assert abs(np.angle(np.exp(1j * (got[2] - ref.theta())))) < 1e-9
    assert np.allclose(planar_pose_from_matrix(planar_pose_matrix(pa)), [pa[0], pa[1], np.angle(np.exp(1j * pa[2]))])
