"""The motion field (perception.flow_range.motion): the pinhole fast path against the general Jacobian."""

from __future__ import annotations

import numpy as np
from flow_truth import OMEGA, V

from calgraph.estimation.geometry import camera_model
from calgraph.perception.flow_range import (
    CameraVelocity,
    motion_field,
)


def test_pinhole_fast_path_matches_the_general_jacobian():
    from calgraph.perception.flow_range.motion import _pinhole_flow_components

    K = np.array([[150.0, 0.3, 80.0], [0.0, 148.0, 60.0], [0.0, 0.0, 1.0]])
    cam = camera_model(K=K)
    rot, trans = motion_field(cam, (40, 50), CameraVelocity(OMEGA, V))  # through d pi / dP
    cols, rows = np.meshgrid(np.arange(50.0), np.arange(40.0))
    yn = (rows - 60.0) / 148.0
    xn = (cols - 80.0 - 0.3 * yn) / 150.0
    (r0, r1), (t0, t1) = _pinhole_flow_components(K, xn, yn, OMEGA, V)  # Longuet-Higgins & Prazdny
    scale = np.abs(rot).max() + np.abs(trans).max()
    for a, b in ((rot[..., 0], r0), (rot[..., 1], r1), (trans[..., 0], t0), (trans[..., 1], t1)):
        assert np.abs(a - b).max() < 1e-6 * scale
