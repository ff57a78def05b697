"""Seeded pose graphs shared by the pose-graph tests (imported as ``posegraph_sim``, like ``handeye_sim``)."""

from __future__ import annotations

import numpy as np

from calgraph.estimation.posegraph import PoseGraph, pose_from_matrix, pose_matrix


def se2(x: float, y: float, th: float) -> np.ndarray:
    return np.array([x, y, th])


def loop_graph(seed: int, n: int = 60, sigma_t: float = 0.02, sigma_r: float = 0.01) -> tuple[PoseGraph, dict]:
    """A 2-D robot driving a square-ish loop twice: odometry plus true loop closures, seeded noise."""
    rng = np.random.default_rng(seed)
    truth = {}
    T = np.eye(3)
    for v in range(n):
        truth[v] = pose_from_matrix(T)
        step = pose_matrix(se2(1.0, 0.0, (np.pi / 2) if (v % 10) == 9 else 0.0))
        T = T @ step
    info = np.diag([1 / sigma_t**2, 1 / sigma_t**2, 1 / sigma_r**2])
    g = PoseGraph(dim=2)

    def noisy(a: int, b: int) -> np.ndarray:
        Z = pose_from_matrix(np.linalg.inv(pose_matrix(truth[a])) @ pose_matrix(truth[b]))
        return Z + rng.normal(size=3) * [sigma_t, sigma_t, sigma_r]

    for v in range(n - 1):
        g.add_edge(v, v + 1, noisy(v, v + 1), info)
    for v in range(40, n):  # second lap revisits the first
        g.add_edge(v - 40, v, noisy(v - 40, v), info)
    return g, truth
