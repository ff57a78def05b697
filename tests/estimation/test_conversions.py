import gtsam
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calgraph.estimation.conversions import matrix_from_pose3, pose3_from_matrix
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import (
    as_transform,
    invert_transform,
    matrix_from_quat_wxyz,
    quat_wxyz_from_matrix,
    rotation_angle,
)

vec6 = st.lists(st.floats(-3, 3, allow_nan=False), min_size=6, max_size=6)


@settings(max_examples=50, deadline=None)
@given(vec6)
def test_pose3_round_trip_and_inverse(xi):
    T = gtsam.Pose3.Expmap(np.array(xi)).matrix()
    assert np.allclose(matrix_from_pose3(pose3_from_matrix(T)), T, atol=1e-12)
    assert np.allclose(invert_transform(T) @ T, np.eye(4), atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(vec6)
def test_quaternion_round_trip_and_angle(xi):
    w = np.array(xi[:3])
    R = gtsam.Rot3.Expmap(w).matrix()
    q = quat_wxyz_from_matrix(R)
    assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
    assert np.allclose(matrix_from_quat_wxyz(q), R, atol=1e-12)
    assert rotation_angle(R) == pytest.approx(np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(R))), abs=1e-9)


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
