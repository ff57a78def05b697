"""Riemannian Newton on the SE-Sync objective: its derivatives, its convergence, the published optima."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from calgraph.datasets.gtsam_data import gtsam_data_dir, shared_posegraph_dir
from calgraph.datasets.posegraph_io import read_posegraph
from calgraph.estimation.posegraph import certify, sesync_cost, solve_posegraph
from calgraph.estimation.posegraph import newton as nw
from calgraph.estimation.posegraph.certificate import data_matrix, rotations_translations
from calgraph.estimation.posegraph.init import initial_estimate


def _grid():
    d = gtsam_data_dir()
    if d is None:
        pytest.skip("gtsam wheel has no Data/ folder")
    return read_posegraph(d / "pose3example-grid.txt")


@pytest.mark.parametrize("name, dim", [("pose3example-grid.txt", 3), ("pose2example.txt", 2)])
def test_gradient_and_hessian_equal_finite_differences_of_the_pulled_back_cost(name, dim):
    d0 = gtsam_data_dir()
    if d0 is None:
        pytest.skip("gtsam wheel has no Data/ folder")
    g = read_posegraph(d0 / name)
    rng = np.random.default_rng(3)
    init, _ = initial_estimate(g, "odometry")
    ids = sorted(init)
    n, d = len(ids), g.dim
    M = data_matrix(g, ids)
    R, t = rotations_translations(d, np.stack([init[v] for v in ids]))
    X = np.concatenate([t.T, np.concatenate(list(R), axis=1)], axis=1)
    X = nw._retract(X, rng.normal(0, 0.2, n * (d + (1 if d == 2 else 3))), n, d)  # a generic, non-stationary point
    f, XM, S = nw._cost_and_parts(M, X, n, d)
    Rk = X[:, n:].reshape(d, n, d).transpose(1, 0, 2)
    J = nw._tangent_map(Rk, n, d)
    grad = np.asarray(J.T @ (2.0 * XM).ravel())
    H = (2.0 * (J.T @ (sp.kron(sp.identity(d), S) @ J))).toarray()

    def pulled(xi: np.ndarray) -> float:
        return nw._cost_and_parts(M, nw._retract(X, xi, n, d), n, d)[0]

    m = len(grad)
    h = 1e-5
    for k in rng.choice(m, 6, replace=False):
        e = np.zeros(m)
        e[k] = h
        assert (pulled(e) - pulled(-e)) / (2 * h) == pytest.approx(grad[k], rel=1e-6, abs=1e-6 * abs(f))
        for j in rng.choice(m, 3, replace=False):
            u = np.zeros(m)
            u[j] = h
            fd = (pulled(e + u) - pulled(e - u) - pulled(-e + u) + pulled(-e - u)) / (4 * h * h)
            assert fd == pytest.approx(H[k, j], rel=1e-4, abs=1e-5 * abs(f))


def test_newton_converges_quadratically_to_the_gtsam_optimum():
    g = _grid()
    init, _ = initial_estimate(g, "chordal")
    r = nw.riemannian_newton(g, init)
    assert r.converged
    lm = solve_posegraph(g, weights="sesync", initial=init, optimizer="lm", max_iterations=500)
    assert r.costs[-1] == pytest.approx(lm.final_cost, rel=1e-9)
    assert r.costs[-1] == pytest.approx(sesync_cost(g, r.poses), rel=1e-12)
    err = np.array(r.costs[:-1]) - r.costs[-1]
    err = err[err > 1e-12 * r.costs[-1]]
    assert len(err) >= 3
    ratios = err[1:] / err[:-1]
    assert ratios[-1] < 0.05  # superlinear at the end (GN on this objective: about 0.5 per iteration)
    assert certify(g, r.poses).certified is True


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, published",
    [("CSAIL", 3.170e1), ("intel", 5.235e1), ("manhattan", 6.431e3), ("sphere2500", 1.687e3)],
)
def test_newton_reaches_the_published_optima_and_certifies(name, published):
    d = shared_posegraph_dir()
    if d is None:
        pytest.skip("shared datasets not found (set CALGRAPH_SHARED)")
    g = read_posegraph(d / f"{name}.g2o")
    sol = solve_posegraph(g, init="chordal", weights="sesync", optimizer="newton")
    assert f"{sol.final_cost:.4g}" == f"{published:.4g}"
    assert sol.iterations <= 12
    assert certify(g, sol.poses).certified is True
