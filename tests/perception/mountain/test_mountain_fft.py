"""Approximate (binning + FFT) mountain function (perception.mountain.fft): within its reported bound."""

from __future__ import annotations

import numpy as np
import pytest

from calgraph.estimation.errors import InputError
from calgraph.perception.mountain import (
    MountainClustering,
    approx_mountain,
    grid_axes,
    grid_mountain,
)


@pytest.mark.parametrize("p,kernel", [(2, "distance"), (2, "squared"), (1, "distance"), (1, "squared")])
@pytest.mark.parametrize("refine", [1, 2, 5])
def test_approximate_mode_is_within_its_reported_bound(p, kernel, refine):
    rng = np.random.default_rng(4)
    X = np.vstack([rng.normal([0.3, 0.6], 0.05, (300, 2)), rng.random((100, 2))])
    axes = [np.linspace(0, 1, 12), np.linspace(-0.1, 1.0, 9)]  # some points lie outside the grid
    exact = grid_mountain(X, axes, 6.0, p=p, kernel=kernel)
    res = approx_mountain(X, axes, 6.0, p=p, kernel=kernel, refine=refine)
    err = np.abs(res.mountain - exact)
    assert np.all(err <= res.error_bound)
    assert err.max() / exact.max() <= res.relative_error_bound
    assert res.refine == refine


def test_approximate_mode_meets_the_tolerance_it_is_given():
    rng = np.random.default_rng(5)
    X = rng.normal(0.0, 1.0, (2000, 2))
    axes = grid_axes(X, 30)
    exact = grid_mountain(X, axes, 1.5)
    res = approx_mountain(X, axes, 1.5, tol=1e-3)
    assert res.relative_error_bound <= 1e-3
    assert np.abs(res.mountain - exact).max() / exact.max() <= res.relative_error_bound
    model = MountainClustering(30, alpha=1.5, beta=1.0, mode="approx", delta=None, max_centers=1).fit(X)
    assert model.relative_error_bound_ <= 1e-3


def test_approximate_mode_refuses_non_uniform_grids():
    with pytest.raises(InputError):
        MountainClustering(axes=[np.array([0, 0.1, 1.0]), np.linspace(0, 1, 4)], mode="approx").fit(np.eye(2))
