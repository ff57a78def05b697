"""``HandEyeData.stations``: a subset of stations is the same session cut station by station."""

from __future__ import annotations

import numpy as np

from calgraph.datasets.handeye_synth import make_random_session
from calgraph.estimation.handeye.data import HandEyeSigmas


def test_stations_cuts_every_per_station_array_and_drops_the_truth():
    data = make_random_session(8, "eye_in_hand", HandEyeSigmas(), 3, 0, "pixels")
    idx = np.array([6, 1, 4])
    sub = data.stations(idx)
    assert sub.n_stations == 3 and sub.truth is None
    for name in ("T_base_hand", "T_cam_target", "observed_points", "pixels", "joints"):
        full = getattr(data, name)
        part = getattr(sub, name)
        if full is None:
            assert part is None
        else:
            np.testing.assert_array_equal(part, np.stack([np.asarray(full)[k] for k in idx]))
    np.testing.assert_array_equal(sub.target_points, data.target_points)  # per session, not cut
    one = data.stations(slice(5, 6))
    np.testing.assert_array_equal(one.T_base_hand[0], data.T_base_hand[5])
