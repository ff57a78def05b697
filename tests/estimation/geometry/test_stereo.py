"""Rectified stereo of calgraph.estimation.geometry.stereo: round trips, the covariance against a
finite-difference Jacobian of the triangulation and against a seeded Monte Carlo."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calgraph.estimation.geometry import StereoParams, project_stereo, stereo_covariance_cam, triangulate_stereo

EXAMPLES = settings(max_examples=30, deadline=None)

stereo_st = st.builds(
    StereoParams,
    baseline_m=st.floats(0.05, 0.6),
    focal_px=st.floats(200.0, 1500.0),
    disparity_sigma_px=st.floats(0.05, 1.0),
)


def _points(seed: int, n: int = 25) -> np.ndarray:
    """(n, 3) camera-frame points 0.5 .. 30 m in front, inside a 90 degree field of view."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(0.5, 30.0, size=n)
    return np.column_stack([rng.uniform(-1, 1, size=(n, 2)) * z[:, None], z])


def _triangulation_jacobian(meas: np.ndarray, stereo: StereoParams) -> np.ndarray:
    """(N, 3, 3) central-difference ``d point / d (u_left, u_right, v)``."""
    J = np.zeros((len(meas), 3, 3))
    h = 1e-4
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        J[:, :, k] = (triangulate_stereo(meas + d, stereo) - triangulate_stereo(meas - d, stereo)) / (2 * h)
    return J


@EXAMPLES
@given(stereo_st, st.integers(0, 2**32 - 1))
def test_project_and_triangulate_are_inverse(stereo, seed):
    P = _points(seed)
    m = project_stereo(P, stereo)
    assert np.allclose(triangulate_stereo(m, stereo), P, rtol=1e-12, atol=1e-12)
    assert np.allclose(project_stereo(triangulate_stereo(m, stereo), stereo), m, rtol=1e-12, atol=1e-9)
    # disparity f b / Z, same row in both images
    assert np.allclose(m[:, 0] - m[:, 1], stereo.focal_px * stereo.baseline_m / P[:, 2], rtol=1e-12)


@EXAMPLES
@given(stereo_st, st.integers(0, 2**32 - 1))
def test_covariance_is_first_order_propagation_through_triangulation(stereo, seed):
    P = _points(seed)
    C = stereo_covariance_cam(P, stereo)
    J = _triangulation_jacobian(project_stereo(P, stereo), stereo)
    ref = stereo.pixel_sigma_px**2 * np.einsum("nij,nkj->nik", J, J)
    scale = np.abs(ref).max(axis=(1, 2), keepdims=True)
    assert np.all(np.abs(C - ref) <= 1e-6 * scale)
    assert np.allclose(C, C.transpose(0, 2, 1), rtol=0, atol=1e-15 * scale.max())
    assert np.all(np.linalg.eigvalsh(C) > 0)
    assert np.allclose(np.sqrt(C[:, 2, 2]), stereo.depth_sigma_m(P[:, 2]), rtol=1e-12)
    assert np.isclose(stereo.pixel_sigma_px, stereo.disparity_sigma_px / np.sqrt(2.0))


def test_covariance_matches_a_monte_carlo_at_small_noise():
    rng = np.random.default_rng(2024)
    stereo = StereoParams(baseline_m=0.12, focal_px=700.0, disparity_sigma_px=0.05)
    P = np.array([[0.3, -0.2, 2.0], [-1.5, 0.4, 6.0], [2.0, 1.0, 9.0]])
    n = 100_000
    for p, C in zip(P, stereo_covariance_cam(P, stereo), strict=True):
        m = project_stereo(p[None], stereo) + rng.normal(scale=stereo.pixel_sigma_px, size=(n, 3))
        X = triangulate_stereo(m, stereo)
        C_mc = np.cov(X.T)
        # sampling error of a covariance from n draws: about sqrt(2 / n) = 0.45 % of its scale
        assert np.abs(C_mc - C).max() <= 0.03 * np.abs(C).max()
        assert np.sqrt(C_mc[2, 2]) == pytest.approx(stereo.depth_sigma_m(p[2]), rel=0.03)
        # the uncertainty is long along the viewing ray
        e = np.linalg.eigh(C)[1][:, -1]
        assert abs(e @ p) / np.linalg.norm(p) > 0.9
