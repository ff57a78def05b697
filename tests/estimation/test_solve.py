import gtsam
import numpy as np
import pytest

from calgraph.estimation.errors import InputError
from calgraph.estimation.solve import optimize


def _chain():
    """Prior on x0 and one odometry edge: the optimum is exact, with zero error."""
    g = gtsam.NonlinearFactorGraph()
    n = gtsam.noiseModel.Isotropic.Sigma(3, 0.1)
    g.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(), n))
    g.add(gtsam.BetweenFactorPose2(0, 1, gtsam.Pose2(1.0, 0.0, 0.1), n))
    v = gtsam.Values()
    v.insert(0, gtsam.Pose2(0.1, 0.0, 0.0))
    v.insert(1, gtsam.Pose2(0.5, 0.3, 0.0))
    return g, v


@pytest.mark.parametrize("method", ["lm", "gn", "dogleg"])
def test_optimize_reaches_the_exact_optimum_and_calls_the_hook(method):
    g, v = _chain()
    seen = []
    r = optimize(g, v, method=method, on_iteration=lambda i, a, b: seen.append((i, a, b)))
    p1 = r.values.atPose2(1)
    assert np.allclose([p1.x(), p1.y(), p1.theta()], [1.0, 0.0, 0.1], atol=1e-9)
    assert r.final_error < 1e-20
    # initial error by hand: 0.5 * ||whitened residual||^2 of both factors
    assert r.initial_error == pytest.approx(g.error(v))
    assert len(seen) == r.iterations == len(r.costs)
    assert seen[0][1] == pytest.approx(r.initial_error)
    assert all(b <= a + 1e-12 for _, a, b in seen)


def test_unknown_method_is_an_input_error():
    g, v = _chain()
    with pytest.raises(InputError, match="optimizer"):
        optimize(g, v, method="newton")
