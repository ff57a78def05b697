import gtsam
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from calgraph.estimation.conversions import matrix_from_pose3, pose3_from_matrix
from calgraph.estimation.geometry import invert_transform

vec6 = st.lists(st.floats(-3, 3, allow_nan=False), min_size=6, max_size=6)


@settings(max_examples=50, deadline=None)
@given(vec6)
def test_pose3_round_trip_and_inverse(xi):
    T = gtsam.Pose3.Expmap(np.array(xi)).matrix()
    assert np.allclose(matrix_from_pose3(pose3_from_matrix(T)), T, atol=1e-12)
    assert np.allclose(invert_transform(T) @ T, np.eye(4), atol=1e-12)
