"""Variance component estimation of the measurement sigmas."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from handeye_sim import make_session

from calgraph.estimation.handeye.data import HandEyeSigmas


def test_variance_components_recover_the_noise_level() -> None:
    # data with 0.3 deg / 3 mm on hand and camera, told the default 0.1 deg / 1 mm: the
    # rotation and translation factors bring the sigmas back to the truth
    from calgraph.estimation.handeye import estimate_sigmas

    r, t = np.deg2rad(0.3), 3e-3
    rot, trans = [], []
    for seed in range(4):
        data = make_session(300 + seed, 25, sigmas=HandEyeSigmas(r, t, r, t))
        est = estimate_sigmas(replace(data, sigmas=HandEyeSigmas()))
        assert est.converged
        rot.append(est.sigmas.cam_rot_rad / r)
        trans.append(est.sigmas.cam_trans_m / t)
    assert abs(np.mean(rot) - 1) < 0.1 and abs(np.mean(trans) - 1) < 0.1
