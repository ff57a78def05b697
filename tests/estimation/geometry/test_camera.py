"""Camera models of calgraph.estimation.geometry.camera against OpenCV, finite differences and round trips."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import (
    PinholeCamera,
    SphericalCamera,
    camera_model,
    distortion5,
    project_points,
    project_points_with_jacobian,
    so3_exp,
)

EXAMPLES = settings(max_examples=30, deadline=None)
seed_st = st.integers(0, 2**32 - 1)


def _random_setup(seed: int, m: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (m, 3) in front of the camera (|x/z|, |y/z| < 0.7), a K without skew and a random distortion."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(0.3, 20.0, size=m)
    xy = rng.uniform(-0.7, 0.7, size=(m, 2)) * z[:, None]
    P = np.column_stack([xy, z])
    fx, fy = rng.uniform(200.0, 1500.0, size=2)
    K = np.array([[fx, 0.0, rng.uniform(100, 900)], [0.0, fy, rng.uniform(100, 700)], [0.0, 0.0, 1.0]])
    dist = np.concatenate([rng.uniform(-0.3, 0.3, size=2), rng.uniform(-2e-3, 2e-3, size=2), rng.uniform(-0.1, 0.1, 1)])
    return P, K, dist


@EXAMPLES
@given(seed_st)
def test_project_points_matches_opencv(seed):
    P, K, dist = _random_setup(seed)
    ref = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, dist)[0].reshape(-1, 2)
    assert np.allclose(project_points(P, K, dist), ref, rtol=0, atol=1e-8)
    # with a pose: OpenCV's rvec is our so3 rotation vector
    rng = np.random.default_rng(seed + 1)
    rvec, tvec = rng.normal(scale=0.05, size=3), rng.normal(scale=0.05, size=3)
    ref = cv2.projectPoints(P, rvec, tvec, K, dist)[0].reshape(-1, 2)
    assert np.allclose(project_points(P @ so3_exp(rvec).T + tvec, K, dist), ref, rtol=0, atol=1e-8)
    # shorter distortion vectors are zero-padded, as OpenCV reads 4 coefficients
    ref4 = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, dist[:4])[0].reshape(-1, 2)
    assert np.allclose(project_points(P, K, dist[:4]), ref4, rtol=0, atol=1e-8)
    ref0 = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, None)[0].reshape(-1, 2)
    assert np.allclose(project_points(P, K, None), ref0, rtol=0, atol=1e-8)


def test_project_points_behind_the_camera_is_nan():
    K = PinholeCamera().K
    P = np.array([[0.1, 0.2, 1.0], [0.1, 0.2, 0.0], [0.1, 0.2, -1.0]])
    uv = project_points(P, K, PinholeCamera().dist)
    assert np.all(np.isfinite(uv[0])) and np.all(np.isnan(uv[1:]))
    u, J = project_points_with_jacobian(P, K, np.asarray(PinholeCamera().dist))
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(J))  # clamped depth for solvers


def test_distortion5_pads_and_truncates():
    assert np.array_equal(distortion5(None), np.zeros(5))
    assert np.array_equal(distortion5([0.1, 0.2]), [0.1, 0.2, 0, 0, 0])
    assert np.array_equal(distortion5(np.arange(8.0)), [0, 1, 2, 3, 4])


@EXAMPLES
@given(seed_st, st.booleans())
def test_projection_jacobian_matches_central_differences(seed, with_skew):
    P, K, dist = _random_setup(seed, m=20)
    if with_skew:
        K[0, 1] = 3.5
    u, J = project_points_with_jacobian(P, K, dist)
    assert np.allclose(u, project_points(P, K, dist), rtol=0, atol=1e-9)
    J_fd = np.zeros_like(J)
    for k in range(3):
        h = 1e-6 * np.maximum(1.0, np.abs(P[:, k]))
        dP = np.zeros_like(P)
        dP[:, k] = h
        J_fd[:, :, k] = (project_points(P + dP, K, dist) - project_points(P - dP, K, dist)) / (2 * h[:, None])
    scale = np.abs(J).max(axis=(1, 2), keepdims=True)
    assert np.all(np.abs(J - J_fd) <= 1e-6 * scale + 1e-9)


@EXAMPLES
@given(seed_st)
def test_pinhole_rays_then_project_give_back_the_pixel_grid(seed):
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(3, 40)), int(rng.integers(3, 40))
    f = rng.uniform(50.0, 800.0)
    K = np.array([[f, rng.uniform(-2, 2), w / 2 + rng.normal()], [0, f * rng.uniform(0.8, 1.2), h / 2], [0, 0, 1]])
    cam = camera_model(K=K)
    assert isinstance(cam, PinholeCamera) and np.array_equal(cam.K, K)
    rays = cam.rays((h, w))
    assert rays.shape == (h, w, 3) and np.allclose(np.linalg.norm(rays, axis=-1), 1.0) and np.all(rays[..., 2] > 0)
    cols, rows = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    grid = np.stack([cols, rows], axis=-1)
    for r in (1.0, 0.37, 12.0):  # any range along the ray
        assert np.allclose(cam.project(r * rays), grid, rtol=0, atol=1e-9)
    # projection_jacobian is d(col, row)/dP at P = rays
    J = cam.projection_jacobian(rays)
    eps = 1e-6
    for k in range(3):
        d = np.zeros(3)
        d[k] = eps
        fd = (cam.project(rays + d) - cam.project(rays - d)) / (2 * eps)
        assert np.allclose(J[..., k], fd, rtol=1e-6, atol=1e-6)


def test_pinhole_camera_model_matches_project_points():
    cam = PinholeCamera()
    P, _, _ = _random_setup(4)
    assert np.array_equal(cam.project(P), project_points(P, cam.K, cam.dist))
    assert cam.project(P.reshape(4, 10, 3)).shape == (4, 10, 2)
    with pytest.raises(InputError, match="undistorted"):
        cam.rays((4, 4))


@EXAMPLES
@given(
    st.floats(-1.5, 0.5),
    st.floats(0.2, 2.5),  # theta stays inside (-pi, pi): project() takes the azimuth from arctan2
    st.floats(-1.2, 0.2),
    st.floats(0.1, 1.2),
    st.integers(3, 30),
    st.integers(3, 30),
)
def test_spherical_rays_then_project_give_back_the_pixel_grid(t0, t_span, p0, p_span, w, h):
    theta = np.linspace(t0, t0 + t_span, w)
    phi = np.linspace(p0, min(p0 + p_span, 1.5), h)
    cam = camera_model(theta=theta, phi=phi)
    assert isinstance(cam, SphericalCamera)
    rays = cam.rays((h, w))
    assert np.allclose(np.linalg.norm(rays, axis=-1), 1.0)
    cols, rows = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    grid = np.stack([cols, rows], axis=-1)
    for r in (1.0, 4.5):
        assert np.allclose(cam.project(r * rays), grid, rtol=0, atol=1e-8)
    # on a regular grid the angle-to-pixel Jacobian is exact: projection_jacobian = d(col, row)/dP
    J = cam.projection_jacobian(rays)
    eps = 1e-6
    for k in range(3):
        d = np.zeros(3)
        d[k] = eps
        fd = (cam.project(rays + d) - cam.project(rays - d)) / (2 * eps)
        assert np.allclose(J[..., k], fd, rtol=1e-5, atol=1e-5)


def test_spherical_optical_axis_and_directions():
    cam = camera_model(theta=np.linspace(-0.5, 0.5, 5), phi=np.linspace(-0.5, 0.5, 5))
    rays = cam.rays((5, 5))
    assert np.allclose(rays[2, 2], [0.0, 0.0, 1.0])  # theta = phi = 0 is the optical axis
    assert rays[2, 4, 0] > 0 and rays[4, 2, 1] < 0  # theta positive to the right, phi positive up (-y)


def test_spherical_project_refuses_an_irregular_grid():
    t, p = np.meshgrid(np.array([0.0, 0.1, 0.3]), np.array([0.0, 0.1, 0.2]))
    with pytest.raises(InputError, match="regular"):
        SphericalCamera(t, p).project(np.array([[0.0, 0.0, 1.0]]))
