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
    from calgraph.perception.flow_range.motion import _pinhole_flow_kernel, _rays_and_jacobian

    K = np.array([[150.0, 0.3, 80.0], [0.0, 148.0, 60.0], [0.0, 0.0, 1.0]])
    cam = camera_model(K=K)
    rot, trans = motion_field(cam, (40, 50), CameraVelocity(OMEGA, V))  # through d pi / dP, float64
    cols, rows = np.meshgrid(np.arange(50.0), np.arange(40.0))
    _, xy = _rays_and_jacobian(cam, (40, 50))  # normalised coordinates, float32
    np.testing.assert_allclose(xy[1], (rows - 60.0) / 148.0, rtol=1e-6)
    np.testing.assert_allclose(xy[0], (cols - 80.0 - 0.3 * xy[1]) / 150.0, rtol=1e-6, atol=1e-7)
    fsf = np.array([150.0, 0.3, 148.0], dtype=np.float32)
    omega, v = np.asarray(OMEGA, np.float32)[None], np.asarray(V, np.float32)[None]
    flow = _pinhole_flow_kernel(fsf, xy, omega, v, 4)[0]  # Longuet-Higgins & Prazdny, float32
    scale = np.abs(rot).max() + np.abs(trans).max()
    for a, b in ((rot[..., 0], flow[0]), (rot[..., 1], flow[1]), (trans[..., 0], flow[2]), (trans[..., 1], flow[3])):
        assert np.abs(a - b).max() < 1e-6 * scale
    # without the rotational part: the same translational flow
    np.testing.assert_array_equal(_pinhole_flow_kernel(fsf, xy, omega, v, 2)[0], flow[2:])
