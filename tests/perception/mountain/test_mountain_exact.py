"""Exact mountain function (perception.mountain.exact) against the brute-force reference."""

from __future__ import annotations

import numpy as np
import pytest
from mountain_brute import brute_mountain

from calgraph.perception.mountain import (
    grid_axes,
    grid_mountain,
    grid_nodes,
    kernel_sums,
)


@pytest.mark.parametrize("p,kernel", [(2, "distance"), (2, "squared"), (1, "distance"), (1, "squared")])
def test_fast_exact_paths_equal_brute_force(p, kernel):
    rng = np.random.default_rng(1)
    X = rng.normal(0.5, 0.3, (120, 2))
    q = 1 if kernel == "distance" else 2
    axes = [np.linspace(-0.2, 1.1, 7), np.array([-0.3, 0.0, 0.1, 0.45, 0.5, 1.4])]  # uniform and non-uniform
    nodes = grid_nodes(axes)
    ref = np.array(brute_mountain(X.tolist(), nodes.tolist(), 2.5, p, q))
    grid = grid_mountain(X, axes, 2.5, p=p, kernel=kernel)
    assert grid.shape == (7, 6)
    np.testing.assert_allclose(grid.ravel(), ref, rtol=1e-12)
    np.testing.assert_allclose(kernel_sums(X, nodes, 2.5, p=p, kernel=kernel), ref, rtol=1e-12)


def test_fast_exact_paths_3d_separable_and_not():
    rng = np.random.default_rng(2)
    X = rng.random((60, 3))
    axes = grid_axes(X, [3, 4, 5])
    nodes = grid_nodes(axes)
    for p, kernel, q in [(1, "distance", 1), (2, "distance", 1), (2, "squared", 2)]:
        ref = np.array(brute_mountain(X.tolist(), nodes.tolist(), 3.0, p, q))
        np.testing.assert_allclose(grid_mountain(X, axes, 3.0, p=p, kernel=kernel).ravel(), ref, rtol=1e-12)


def test_gemm_distance_path_survives_cancellation_far_from_the_origin():
    """Points and candidates near 1e6 with some points exactly on candidates: ||x||^2 + ||c||^2 - 2x.c cancels."""
    rng = np.random.default_rng(3)
    C = 1e6 + rng.random((40, 2))
    X = np.vstack([1e6 + rng.random((200, 2)), C[:10], C[:5] + 1e-7])
    ref = np.array(brute_mountain(X.tolist(), C.tolist(), 4.0, 2, 1))
    np.testing.assert_allclose(kernel_sums(X, C, 4.0), ref, rtol=1e-12)
