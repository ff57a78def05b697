"""The one best-first search loop (planning.search) against brute force, and the shared geometry helpers."""

from __future__ import annotations

import itertools

import numpy as np

from calgraph.planning.geometry import convex_corners, ring_topology, tangency
from calgraph.planning.search import best_first_search, graph_search, trace_path


def _random_graph(seed: int, n: int = 9):
    rng = np.random.default_rng(seed)
    pts = rng.random((n, 2)) * 10.0
    adj = {u: [] for u in range(n)}
    for u, v in itertools.combinations(range(n), 2):
        if rng.random() < 0.4:
            w = float(np.hypot(*(pts[u] - pts[v])))
            adj[u].append((v, w))
            adj[v].append((u, w))
    return pts, adj


def _brute_shortest(adj, start, goal):
    best = np.inf
    n = len(adj)
    for k in range(n - 1):
        for mid in itertools.permutations([v for v in range(n) if v not in (start, goal)], k):
            path = [start, *mid, goal]
            cost = 0.0
            for a, b in itertools.pairwise(path):
                w = dict(adj[a]).get(b)
                if w is None:
                    break
                cost += w
            else:
                best = min(best, cost)
    return best


def test_dijkstra_and_astar_equal_brute_force_on_random_graphs():
    for seed in range(6):
        pts, adj = _random_graph(seed, n=7)

        def nbrs(u, adj=adj):
            e = adj[u]
            return np.array([v for v, _ in e], dtype=np.intp), np.array([w for _, w in e])

        ref = _brute_shortest(adj, 0, 6)
        for astar in (False, True):
            res = graph_search(pts, 0, 6, nbrs, astar=astar)
            if np.isfinite(ref):
                assert res.found
                assert abs(res.length - ref) <= 1e-9 * max(1.0, ref)
                assert res.path[0].tolist() == pts[0].tolist() and res.path[-1].tolist() == pts[6].tolist()
            else:
                assert not res.found


def test_best_first_search_passes_the_parent_and_does_not_count_the_goal():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    seen = []

    def nbrs(u, par):
        seen.append((u, par))
        return (np.array([u + 1], dtype=np.intp), np.array([1.0])) if u < 2 else (np.zeros(0, np.intp), np.zeros(0))

    tree = best_first_search(np.hypot(*(pts - pts[2]).T), 0, 2, nbrs)
    assert seen == [(0, -1), (1, 0)]
    assert tree.expanded == 2 and tree.closed[2] and tree.gval[2] == 2.0
    assert trace_path(tree.parent, 0, 2) == [0, 1, 2]


def test_ring_topology_and_convex_corners_of_an_l_shape():
    ring = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]])  # CCW
    V, nxt, prv, rid = ring_topology([ring, ring + 5.0])
    assert V.shape == (12, 2) and nxt[5] == 0 and prv[0] == 5 and nxt[11] == 6 and rid.tolist() == [0] * 6 + [1] * 6
    convex = convex_corners(V, nxt, prv)
    assert convex[:6].tolist() == [True, True, True, False, True, True]


def test_tangency_is_symmetric_in_the_line_direction_and_tolerant_on_the_line():
    a = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    b = np.array([[0.0, 1.0], [0.0, -1.0], [-1.0, 0.0]])
    d = np.array([[1.0, 1.0], [1.0, 0.2], [1.0, 0.0]])
    got = tangency(d, a, b, 1e-9)
    assert got.tolist() == [False, True, True]
    assert tangency(-d, a, b, 1e-9).tolist() == got.tolist()
