"""The loop closure's drift covariance (Monte Carlo) against first-order propagation along the odometry chain."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from calgraph.datasets.demo_world import DemoConfig, make_demo_world
from calgraph.estimation.demo import AreaMap, closure_drift_covariance, odometry_chain_covariance
from calgraph.estimation.geometry import compose_planar, relative_planar
from calgraph.estimation.mapmerge import LocalMap

J = np.array([[0.0, -1.0], [1.0, 0.0]])


def _rot(a: float) -> np.ndarray:
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def _ad(p: np.ndarray) -> np.ndarray:
    """Planar adjoint of the pose p = (x, y, theta) on (u_x, u_y, phi): P Exp(xi) P^-1 = Exp(Ad xi)."""
    A = np.eye(3)
    A[:2, :2] = _rot(p[2])
    A[:2, 2] = -J @ p[:2]
    return A


def _chain_cov(incs: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """First-order covariance of the left perturbation of the chain's end pose (increments with additive noise)."""
    P = np.zeros(3)
    S = np.zeros((3, 3))
    for d in incs:
        P = compose_planar(P, d)
        G = np.eye(3)
        G[:2, :2] = _rot(d[2]).T  # additive noise on (x, y) of the increment, in the increment's end frame
        A = _ad(P) @ G
        S += A @ np.diag(sigma**2) @ A.T
    return S


def _area(name: str, pts: np.ndarray, views: np.ndarray) -> AreaMap:
    lm = LocalMap(
        points=np.c_[pts, np.zeros(len(pts))],
        point_view=views,
        view_points=np.tile(np.eye(4), (6, 1, 1)),
        fov_deg=np.array([60.0, 45.0]),
        range_m=np.array([0.3, 4.5]),
    )
    return AreaMap(
        name,
        np.arange(6),
        np.tile(np.eye(4), (6, 1, 1)),
        np.zeros((0, 3)),
        np.zeros(0, int),
        np.eye(4),
        np.zeros(0),
        [],
        local_map=lm,
    )


def test_drift_of_one_view_matches_first_order_propagation():
    world = make_demo_world(DemoConfig.small(seed=3))
    rng = np.random.default_rng(0)
    pa = rng.uniform([2.0, 1.0], [4.0, 4.0], size=(5, 2))
    theta = 0.3
    T0 = np.eye(3)
    T0[:2, :2], T0[:2, 2] = _rot(theta), [0.4, -0.2]
    pb = (np.linalg.inv(T0) @ np.c_[pa, np.ones(5)].T).T[:, :2]
    v = 4  # every A centre seen from A's view 4; every B centre from B's first view (no drift since B's origin)
    a = _area("A", pa, np.full(5, v))
    b = _area("B", pb, np.zeros(5, dtype=int))
    merge = SimpleNamespace(matches=np.c_[np.arange(5), np.arange(5)])
    C = closure_drift_covariance(world, [a, b], merge, n_samples=3000, seed=1)  # type: ignore[arg-type]
    k = int(world.views_a[v])
    Sv = _chain_cov(world.base_odom[:k], world.odom_sigma)
    # the refit moves with the view: xi = M delta, M = [[R^T, R^T J t], [0, 1]] (right perturbation of T_a_b)
    M = np.eye(3)
    M[:2, :2] = _rot(theta).T
    M[:2, 2] = _rot(theta).T @ J @ T0[:2, 2]
    expect = M @ Sv @ M.T
    sd = np.sqrt(np.diag(expect))
    assert np.allclose(np.sqrt(np.diag(C)), sd, rtol=0.08)
    assert np.allclose(C / np.outer(sd, sd), expect / np.outer(sd, sd), atol=0.08)  # correlations too


def test_no_matches_no_drift():
    world = make_demo_world(DemoConfig.small(seed=3))
    a = _area("A", np.zeros((0, 2)), np.zeros(0, dtype=int))
    assert np.all(closure_drift_covariance(world, [a, a], SimpleNamespace(matches=np.zeros((0, 2), int))) == 0)  # type: ignore[arg-type]


def test_odometry_chain_covariance_matches_sampled_chains():
    world = make_demo_world(DemoConfig.small(seed=5))
    j = int(world.views_b[0])
    C = odometry_chain_covariance(world, 0, j)
    rng = np.random.default_rng(7)
    nominal = np.zeros(3)
    for d in world.base_odom[:j]:
        nominal = compose_planar(nominal, d)
    xi = []
    for _ in range(3000):
        p = np.zeros(3)
        for d in world.base_odom[:j]:
            p = compose_planar(p, d + rng.normal(0.0, 1.0, 3) * world.odom_sigma)
        xi.append(relative_planar(nominal, p))  # right perturbation at the nominal end pose
    S = np.cov(np.array(xi).T)
    sd = np.sqrt(np.diag(S))
    assert np.allclose(np.sqrt(np.diag(C)), sd, rtol=0.08)
    assert np.allclose(C / np.outer(sd, sd), S / np.outer(sd, sd), atol=0.08)
