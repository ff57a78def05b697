"""Ground-truth-free consistency: the spread of the predicted target pose."""

from __future__ import annotations

import numpy as np
import pytest

from calgraph.datasets.handeye_synth import make_random_session
from calgraph.estimation.geometry import rotation_about, transform_from_rt
from calgraph.estimation.handeye.consistency import pose_spread, predicted_Y, target_spread
from calgraph.estimation.handeye.data import HandEyeSigmas

EXACT = HandEyeSigmas(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_spread_zero_at_truth_and_known_values() -> None:
    for setup in ("eye_in_hand", "eye_to_hand"):
        d = make_random_session(8, setup, sigmas=EXACT, seed=4)
        np.testing.assert_allclose(predicted_Y(d, d.truth.X), np.broadcast_to(d.truth.Y, (8, 4, 4)), atol=1e-12)
        s = target_spread(d, d.truth.X)
        assert s.rot_rms_deg < 1e-9 and s.trans_rms_m < 1e-12
    # symmetric rotations +-a about z and translations +-t along x: RMS = a and t exactly
    a, t = np.deg2rad(2.0), 0.003
    T = np.stack([transform_from_rt(rotation_about([0, 0, 1], sg * a), [sg * t, 0.0, 0.0]) for sg in (-1, 1, -1, 1)])
    s = pose_spread(T)
    assert s.rot_rms_deg == pytest.approx(2.0, abs=1e-9) and s.trans_rms_m == pytest.approx(t, abs=1e-15)
    assert s.rot_max_deg == pytest.approx(2.0, abs=1e-9)


def test_reprojection_rms_of_exact_data_is_zero_at_the_true_X_and_grows_away_from_it() -> None:
    from calgraph.datasets.handeye_synth import make_random_session
    from calgraph.estimation.geometry import pose_error
    from calgraph.estimation.geometry.lie import transform_from_twist
    from calgraph.estimation.handeye import HandEyeSigmas, reprojection_rms

    for setup in ("eye_in_hand", "eye_to_hand"):
        data = make_random_session(8, setup, HandEyeSigmas(0, 0, 0, 0, 0, 0), seed=3, measurement="pixels")
        assert data.truth is not None
        rms, Y = reprojection_rms(data, data.truth.X)
        assert rms < 1e-6
        rot, trans = pose_error(Y, data.truth.Y)
        assert rot < 1e-9 and trans < 1e-9
        off = data.truth.X @ transform_from_twist([0.0, 0.0, 0.0, 0.005, 0.0, 0.0])  # 5 mm along x
        assert reprojection_rms(data, off)[0] > 0.5
