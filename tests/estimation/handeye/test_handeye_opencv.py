"""OpenCV hand/eye adapters: conventions, shapes and errors."""

from __future__ import annotations

import numpy as np
import pytest

from calgraph.datasets.handeye_arm import make_arm_session
from calgraph.datasets.handeye_synth import make_random_session
from calgraph.estimation.errors import InputError
from calgraph.estimation.handeye.data import HandEyeSigmas
from calgraph.estimation.handeye.opencv import (
    HAND_EYE_METHODS,
    ROBOT_WORLD_METHODS,
    opencv_hand_eye,
    opencv_robot_world,
    to_opencv_hand_eye,
)

EXACT = HandEyeSigmas(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("setup", ["eye_in_hand", "eye_to_hand"])
def test_opencv_recovers_truth_through_adapters(setup: str) -> None:
    for d in (make_random_session(12, setup, sigmas=EXACT, seed=1), make_arm_session(10, setup, sigmas=EXACT, seed=2)):
        for m in HAND_EYE_METHODS:
            np.testing.assert_allclose(opencv_hand_eye(d, m), d.truth.X, atol=1e-6, err_msg=m)
        for m in ROBOT_WORLD_METHODS:
            X, Y = opencv_robot_world(d, m)
            np.testing.assert_allclose(X, d.truth.X, atol=1e-6, err_msg=m)
            np.testing.assert_allclose(Y, d.truth.Y, atol=1e-6, err_msg=m)


def test_adapter_shapes_and_errors() -> None:
    d = make_random_session(5, seed=3)
    Rg, tg, Rc, tc = to_opencv_hand_eye(d)
    assert len(Rg) == 5 and Rg[0].shape == (3, 3) and tg[0].shape == (3, 1)
    np.testing.assert_array_equal(Rg[2], d.T_base_hand[2][:3, :3])  # eye-in-hand: gripper2base = T_base_hand
    np.testing.assert_array_equal(tc[4].ravel(), d.T_cam_target[4][:3, 3])
    with pytest.raises(InputError, match="camera poses"):
        opencv_hand_eye(make_random_session(5, seed=3, measurement="points"))
    with pytest.raises(InputError, match="unknown OpenCV"):
        opencv_hand_eye(d, "magic")
