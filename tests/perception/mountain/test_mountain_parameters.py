"""The parameter rule (perception.mountain.parameters): closed-form kernel integral, unit equivariance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calgraph.perception.mountain import (
    MountainClustering,
    suggest_parameters,
)
from calgraph.perception.mountain.parameters import _kernel_integral as kernel_integral


@pytest.mark.parametrize("s,p,q", [(1, 2, 1), (2, 2, 1), (3, 2, 1), (2, 2, 2), (3, 2, 2), (2, 1, 1), (3, 1, 1)])
def test_kernel_integral_closed_form_matches_quadrature(s, p, q):
    from scipy import integrate

    alpha = 1.7

    def f(*x):
        d = math.sqrt(sum(v * v for v in x)) if p == 2 else sum(abs(v) for v in x)
        return math.exp(-alpha * d**q)

    lim = 30.0 / alpha ** (1 / q)
    # the integrand is even in every coordinate: integrate one orthant
    val, _ = integrate.nquad(f, [[0, lim]] * s, opts={"epsabs": 1e-10, "limit": 200})
    assert kernel_integral(alpha, s, p, q) == pytest.approx(2**s * val, rel=1e-6)


def test_scale_rule_is_equivariant_to_the_data_unit():
    rng = np.random.default_rng(10)
    X = rng.random((500, 2))
    a, b = suggest_parameters(X), suggest_parameters(1000.0 * X)
    assert b.alpha == pytest.approx(a.alpha / 1000.0) and b.beta == pytest.approx(a.beta / 1000.0)
    assert b.delta == pytest.approx(a.delta)
    ca = MountainClustering(12).fit(X).cluster_centers_
    cb = MountainClustering(12).fit(1000.0 * X).cluster_centers_
    np.testing.assert_allclose(cb, 1000.0 * ca, rtol=1e-9)
