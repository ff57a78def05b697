"""The CasADi Lie maps agree with gtsam's to machine precision, including near the identity."""

import casadi as ca
import gtsam
import numpy as np
import pytest

from calgraph.estimation.casadi_lie import perturbed_pose, pose3_log, so3_exp, so3_log, solve_least_squares


def dm(x):
    return np.array(ca.DM(x))


@pytest.mark.parametrize("scale", [0.0, 1e-7, 1e-3, 0.5, 2.5])
def test_so3_maps_match_gtsam(scale):
    rng = np.random.default_rng(1)
    for _ in range(10):
        w = rng.normal(size=3)
        w = scale * w / np.linalg.norm(w)
        R = dm(so3_exp(ca.DM(w)))
        assert np.allclose(R, gtsam.Rot3.Expmap(w).matrix(), atol=1e-12)
        assert np.allclose(dm(so3_log(ca.DM(R))).ravel(), gtsam.Rot3.Logmap(gtsam.Rot3(R)), atol=1e-10)


def test_pose3_log_and_retraction_match_gtsam():
    rng = np.random.default_rng(2)
    for _ in range(20):
        T = gtsam.Pose3.Expmap(rng.normal(size=6))
        got = dm(pose3_log(ca.DM(T.rotation().matrix()), ca.DM(T.translation()))).ravel()
        assert np.allclose(got, gtsam.Pose3.Logmap(T), atol=1e-9)
        T0 = gtsam.Pose3.Expmap(rng.normal(size=6))
        d = 0.5 * rng.normal(size=6)
        R, t = perturbed_pose(T0.matrix(), ca.DM(d))
        assert np.allclose(dm(R), T0.retract(d).rotation().matrix(), atol=1e-10)
        assert np.allclose(dm(t).ravel(), T0.retract(d).translation(), atol=1e-10)


def test_gradient_is_finite_at_the_identity():
    x = ca.MX.sym("x", 3)
    f = ca.Function("f", [x], [ca.jacobian(so3_log(so3_exp(x)), x)])
    J = dm(f(ca.DM.zeros(3)))
    assert np.allclose(J, np.eye(3), atol=1e-9)


def test_least_squares_finds_rosenbrock_minimum():
    r = solve_least_squares(lambda x: ca.vertcat(x[0] - 1, 10 * (x[1] - x[0] ** 2)), 2)
    assert np.allclose(r.x, [1.0, 1.0], atol=1e-8)
    assert r.cost < 1e-16


@pytest.mark.parametrize(("kernel", "k"), [("huber", 1.345), ("cauchy", 2.3849)])
def test_robust_cost_equals_gtsams_m_estimator_loss(kernel, k):
    from calgraph.estimation.robust import casadi_cost as robust_cost

    make = gtsam.noiseModel.mEstimator.Huber if kernel == "huber" else gtsam.noiseModel.mEstimator.Cauchy
    m = make.Create(k)
    for e in [0.0, 0.3, 1.0, 1.345, 2.0, 7.5]:
        assert float(ca.DM(robust_cost(ca.DM(e * e), kernel, k))) == pytest.approx(m.loss(e), rel=1e-12, abs=1e-15)
    assert float(ca.DM(robust_cost(ca.DM(4.0), None, k))) == 2.0


def test_minimize_reports_a_failed_solve():
    from calgraph.estimation.casadi_lie import minimize
    from calgraph.estimation.errors import SolverError

    x = ca.SX.sym("x", 1)
    with pytest.raises(SolverError, match="unbounded test"):
        minimize(x, -x[0] * x[0], np.array([1.0]), name="unbounded test", max_iterations=5)
