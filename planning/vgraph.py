"""VGRAPH baseline: the full visibility graph among obstacle vertices, then Dijkstra (or A*).

The visibility graph (Lozano-Perez & Wesley 1979; the VGRAPH of Alexopoulos &
Griffin 1992, section II) joins every pair of mutually visible vertices. It
contains a shortest path between any two free points once the start and goal
are joined to the vertices they see. Built once per map, in
O(N^2) segment tests (vectorised, see :mod:`planning.geometry`); a query adds
2N + 1 tests and one graph search.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.planning.geometry import ObstacleMap
from calgraph.planning.problem import PlanResult

__all__ = ["VisibilityGraph", "graph_search"]

FloatArray = NDArray[np.float64]


@dataclass
class VisibilityGraph:
    """The full visibility graph of an :class:`ObstacleMap`'s vertices.

    ``indptr``/``indices``/``weights``: CSR adjacency over the N vertices
    (weights are Euclidean lengths, metres); ``build_tests`` the number of
    segment tests the build ran.
    """

    omap: ObstacleMap
    indptr: NDArray[np.intp]
    indices: NDArray[np.intp]
    weights: FloatArray
    build_tests: int

    @classmethod
    def build(cls, omap: ObstacleMap, chunk: int = 20000) -> VisibilityGraph:
        """Test every vertex pair once (i < j)."""
        N = omap.n_vertices
        iu, ju = np.triu_indices(N, k=1)
        before = omap.n_tests
        keep = np.zeros(len(iu), dtype=bool)
        for s in range(0, len(iu), chunk):
            sl = slice(s, s + chunk)
            keep[sl] = ~omap.blocked(omap.V[iu[sl]], omap.V[ju[sl]])
        tests = omap.n_tests - before
        i = np.concatenate([iu[keep], ju[keep]])
        j = np.concatenate([ju[keep], iu[keep]])
        order = np.lexsort((j, i))
        i, j = i[order], j[order]
        w = np.hypot(*(omap.V[i] - omap.V[j]).T)
        indptr = np.searchsorted(i, np.arange(N + 1)).astype(np.intp)
        return cls(omap, indptr, j.astype(np.intp), w, tests)

    @property
    def n_edges(self) -> int:
        return len(self.indices) // 2

    def plan(self, start: ArrayLike, goal: ArrayLike, *, astar: bool = False) -> PlanResult:
        """Shortest path from ``start`` to ``goal`` (2,): Dijkstra, or A* with the Euclidean heuristic."""
        omap = self.omap
        s = np.asarray(start, dtype=float)
        g = np.asarray(goal, dtype=float)
        before = omap.n_tests
        N = omap.n_vertices
        pts = np.vstack([omap.V, s[None], g[None]])
        vis_s = np.flatnonzero(omap.visible(s, pts[np.r_[0:N, N + 1]]))
        vis_g = np.flatnonzero(omap.visible(g, omap.V))
        # start sees vertices (and maybe the goal); the goal is seen by vertices
        s_nbr = np.where(vis_s == N, N + 1, vis_s)
        extra: dict[int, list[tuple[int, float]]] = {N: [(int(k), float(np.hypot(*(pts[k] - s)))) for k in s_nbr]}
        goal_from = {int(k): float(np.hypot(*(pts[k] - g))) for k in vis_g}
        tests = omap.n_tests - before

        def neighbours(u: int) -> tuple[NDArray[np.intp], FloatArray]:
            if u == N:
                e = extra[N]
                return np.array([k for k, _ in e], dtype=np.intp), np.array([w for _, w in e])
            a, b = self.indptr[u], self.indptr[u + 1]
            idx, w = self.indices[a:b], self.weights[a:b]
            if u in goal_from:
                idx = np.append(idx, N + 1)
                w = np.append(w, goal_from[u])
            return idx, w

        res = graph_search(pts, N, N + 1, neighbours, astar=astar)
        res.algorithm = "astar" if astar else "vgraph"
        res.visibility_tests = tests
        return res


def graph_search(
    pts: FloatArray,
    start: int,
    goal: int,
    neighbours,
    *,
    astar: bool,
) -> PlanResult:
    """Dijkstra (``astar=False``) or A* with the Euclidean heuristic over nodes ``pts`` (M, 2).

    ``neighbours(u) -> (indices, weights)``. The heuristic is consistent, so
    every node is expanded at most once.
    """
    M = len(pts)
    gval = np.full(M, np.inf)
    parent = np.full(M, -1, dtype=np.intp)
    closed = np.zeros(M, dtype=bool)
    goal_pt = pts[goal]
    hval = np.hypot(*(pts - goal_pt).T) if astar else np.zeros(M)
    gval[start] = 0.0
    heap: list[tuple[float, float, int]] = [(hval[start], 0.0, start)]
    expanded = 0
    explored: list[tuple[int, int]] = []
    while heap:
        _, gu, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        expanded += 1
        if u == goal:
            break
        idx, w = neighbours(u)
        if len(idx) == 0:
            continue
        cand = gu + w
        better = (cand < gval[idx]) & ~closed[idx]
        for k, c in zip(idx[better].tolist(), cand[better].tolist(), strict=True):
            gval[k] = c
            parent[k] = u
            explored.append((u, k))
            heapq.heappush(heap, (c + hval[k], c, k))
    ex = np.array([[pts[a], pts[b]] for a, b in explored]).reshape(-1, 2, 2)
    if not closed[goal]:
        return PlanResult(False, "", np.zeros((0, 2)), float("inf"), expanded, 0, "goal not reachable", explored=ex)
    chain = [goal]
    while chain[-1] != start:
        chain.append(int(parent[chain[-1]]))
    path = pts[chain[::-1]]
    return PlanResult(True, "", path, float(gval[goal]), expanded, 0, explored=ex)
