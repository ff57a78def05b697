import numpy as np
import pytest

from calgraph.estimation.geometry import StereoParams, project_stereo, stereo_covariance_cam, triangulate_stereo

STEREO = StereoParams(baseline_m=0.12, focal_px=700.0, disparity_sigma_px=0.2)


@pytest.mark.parametrize("p_cam", [[0.3, -0.2, 2.0], [1.0, 0.5, 4.0], [-1.5, 0.8, 6.0]])
def test_covariance_matches_monte_carlo_of_triangulated_noisy_disparities(p_cam):
    rng = np.random.default_rng(1)
    p = np.array([p_cam], dtype=float)
    meas = project_stereo(p, STEREO)
    noisy = meas + rng.normal(0.0, STEREO.pixel_sigma_px, (200000, 3))
    tri = triangulate_stereo(noisy, STEREO)
    emp = np.cov(tri.T)
    C = stereo_covariance_cam(p, STEREO)[0]
    # first order is exact to O(sigma_d / d)^2; at these depths d >= 14 px, sigma_d = 0.2 px
    assert np.allclose(np.sqrt(np.diag(emp)), np.sqrt(np.diag(C)), rtol=0.03)
    assert np.abs(emp - C).max() <= 0.05 * np.abs(C).max()
    # depth sigma = Z^2 sigma_d / (f b)
    assert np.sqrt(C[2, 2]) == pytest.approx(float(STEREO.depth_sigma_m(p_cam[2])), rel=1e-12)
    # long axis along the viewing ray
    w, V = np.linalg.eigh(C)
    ray = p[0] / np.linalg.norm(p[0])
    assert abs(V[:, -1] @ ray) > 0.99
    assert w[-1] > 50 * w[-2]


def test_triangulation_inverts_projection():
    p = np.array([[0.4, -0.3, 3.0], [-2.0, 1.0, 7.5]])
    assert np.allclose(triangulate_stereo(project_stereo(p, STEREO), STEREO), p, atol=1e-12)
