"""The closed form (perception.flow_range.closed_form) on exact derivatives: machine precision."""

from __future__ import annotations

import numpy as np
from flow_truth import OMEGA, H, V, W, _exact_derivatives

from calgraph.estimation.geometry import camera_model
from calgraph.perception.flow_range import (
    CameraVelocity,
    inverse_range_from_derivatives,
    motion_field,
)


def test_closed_form_recovers_range_to_machine_precision_pinhole():
    K = np.array([[120.0, 0.0, 64.0], [0.0, 118.0, 50.0], [0.0, 0.0, 1.0]])
    Kinv = np.linalg.inv(K)

    def rays(c, r):
        return np.stack([c, r, np.ones_like(c)], axis=-1) @ Kinv.T

    Ix, Iy, It, truth = _exact_derivatives(rays, OMEGA, V)
    rot, trans = motion_field(camera_model(K=K), (H, W), CameraVelocity(OMEGA, V))
    rel = np.abs(1.0 / inverse_range_from_derivatives(Ix, Iy, It, rot, trans) - truth) / truth
    assert np.nanmedian(rel) < 1e-13
    assert np.nanpercentile(rel, 99) < 1e-11


def test_closed_form_recovers_range_to_machine_precision_spherical():
    theta_axis = np.linspace(-0.5, 0.5, W)
    phi_axis = np.linspace(0.35, -0.35, H)
    dth, dph = theta_axis[1] - theta_axis[0], phi_axis[1] - phi_axis[0]

    def rays(c, r):
        th, ph = theta_axis[0] + c * dth, phi_axis[0] + r * dph
        return np.stack([np.cos(ph) * np.sin(th), -np.sin(ph), np.cos(ph) * np.cos(th)], axis=-1)

    Ix, Iy, It, truth = _exact_derivatives(rays, OMEGA, V, seed=1)
    cam = camera_model(theta=theta_axis, phi=phi_axis)
    rot, trans = motion_field(cam, (H, W), CameraVelocity(OMEGA, V))
    rel = np.abs(1.0 / inverse_range_from_derivatives(Ix, Iy, It, rot, trans) - truth) / truth
    assert np.nanmedian(rel) < 1e-12
    assert np.nanpercentile(rel, 99) < 1e-10
