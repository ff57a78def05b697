import gtsam
import numpy as np
import pytest
from scipy.optimize import least_squares

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import umeyama


def test_exact_similarity_is_recovered():
    rng = np.random.default_rng(0)
    b = rng.normal(size=(30, 3))
    T = gtsam.Pose3.Expmap(rng.normal(size=6)).matrix()
    a = 2.5 * b @ T[:3, :3].T + T[:3, 3]
    al = umeyama(a, b, with_scale=True)
    assert al.scale == pytest.approx(2.5, rel=1e-12)
    assert np.allclose(al.R_a_b, T[:3, :3], atol=1e-12)
    assert np.allclose(al.apply(b), a, atol=1e-10)


def test_weighted_rigid_fit_matches_a_generic_least_squares_solver():
    rng = np.random.default_rng(1)
    b = rng.normal(size=(25, 3))
    T = gtsam.Pose3.Expmap(rng.normal(size=6))
    a = b @ T.rotation().matrix().T + T.translation() + 0.05 * rng.normal(size=b.shape)
    w = rng.uniform(0.1, 3.0, size=25)
    al = umeyama(a, b, weights=w)

    def resid(xi):
        P = gtsam.Pose3.Expmap(xi)
        return (np.sqrt(w)[:, None] * (a - (b @ P.rotation().matrix().T + P.translation()))).ravel()

    ref = least_squares(resid, gtsam.Pose3.Logmap(T), xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    assert np.allclose(al.T_a_b, gtsam.Pose3.Expmap(ref).matrix(), atol=1e-8)


def test_planar_points_give_a_rotation_about_z():
    rng = np.random.default_rng(2)
    b = rng.normal(size=(10, 2))
    th = 0.7
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    al = umeyama(b @ R.T + [1.0, -2.0], b)
    assert np.allclose(al.R_a_b[:2, :2], R) and np.allclose(al.t_a_b, [1.0, -2.0, 0.0])


def test_degenerate_and_bad_inputs_are_refused():
    line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
    with pytest.raises(DegenerateError, match="collinear"):
        umeyama(line + 1.0, line)
    with pytest.raises(DegenerateError, match="at least 3"):
        umeyama(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(InputError, match="NaN"):
        umeyama(np.full((4, 3), np.nan), np.zeros((4, 3)))
    with pytest.raises(InputError, match="equal shape"):
        umeyama(np.zeros((4, 3)), np.zeros((5, 3)))
