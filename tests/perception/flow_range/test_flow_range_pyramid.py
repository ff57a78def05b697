"""The pyramid step (perception.flow_range.pyramid): coarse camera, upsampled start value."""

from __future__ import annotations

import numpy as np

from calgraph.estimation.geometry import camera_model
from calgraph.perception.flow_range.pyramid import coarse_camera, pyr_down, upsample_inverse_range


def test_coarse_pinhole_sees_the_fine_pixel_at_twice_its_coordinates():
    K = np.array([[150.0, 0.0, 80.0], [0.0, 148.0, 60.0], [0.0, 0.0, 1.0]])
    fine, coarse = camera_model(K=K), coarse_camera(camera_model(K=K), (60, 80))
    P = np.array([[0.3, -0.2, 2.0], [-0.5, 0.1, 3.0]])
    np.testing.assert_allclose(fine.project(P), 2.0 * coarse.project(P), rtol=1e-12)


def test_coarse_spherical_camera_keeps_the_even_pixels():
    theta, phi = np.meshgrid(np.linspace(-0.5, 0.5, 41), np.linspace(0.35, -0.35, 31))
    coarse = coarse_camera(camera_model(theta=theta, phi=phi), (16, 21))
    np.testing.assert_array_equal(coarse.theta, theta[::2, ::2])
    np.testing.assert_array_equal(coarse.phi, phi[::2, ::2])


def test_pyr_down_halves_the_frames_and_upsampling_keeps_a_constant_and_fills_bad_values():
    frames = np.random.default_rng(0).random((3, 40, 50))
    assert pyr_down(frames).shape == (3, 20, 25)
    q = np.full((20, 25), 0.4)
    q[3, 4] = np.nan
    q[5, 6] = -1.0
    up = upsample_inverse_range(q, (40, 50))
    assert up.shape == (40, 50) and up.dtype == np.float32
    np.testing.assert_allclose(up, 0.4, rtol=1e-6)
