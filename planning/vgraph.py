"""VGRAPH baseline: the full visibility graph among obstacle vertices, then Dijkstra (or A*).

The visibility graph (Lozano-Perez & Wesley 1979; the VGRAPH of Alexopoulos &
Griffin 1992, section II) joins every pair of mutually visible vertices. It
contains a shortest path between any two free points once the start and goal
are joined to the vertices they see. Built once per map, in
O(N^2) segment tests (vectorised, see :mod:`calgraph.planning.geometry`); a query adds
2N + 1 tests and one graph search.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.planning.geometry import ObstacleMap, coincident
from calgraph.planning.problem import PlanResult
from calgraph.planning.search import graph_search

__all__ = ["VisibilityGraph"]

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
        """Test every pair of node vertices once (i < j); a boundary's frame corners are no nodes.

        Two vertices at one place (rings touching at a vertex) get no (zero-length) edge: paths
        never repeat a point.
        """
        N = omap.n_vertices
        nodes = omap.nodes
        a, b = np.triu_indices(len(nodes), k=1)
        iu, ju = nodes[a], nodes[b]
        apart = np.hypot(*(omap.V[iu] - omap.V[ju]).T) > omap.tol
        iu, ju = iu[apart], ju[apart]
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
        """Shortest path from ``start`` to ``goal`` (2,): Dijkstra, or A* with the Euclidean heuristic.

        The start and goal nodes stand for the vertices at their places (no zero-length edge,
        no repeated point); a start on the goal gives the one-point path.
        """
        omap = self.omap
        s = np.asarray(start, dtype=float)
        g = np.asarray(goal, dtype=float)
        name = "astar" if astar else "vgraph"
        if np.hypot(*(g - s)) <= omap.tol:
            return PlanResult(True, name, s[None].copy(), 0.0, 0, 0)
        before = omap.n_tests
        N = omap.n_vertices
        pts = np.vstack([omap.V, s[None], g[None]])
        nodes = omap.nodes
        nodes = nodes[~(coincident(omap.V[nodes], s, omap.tol) | coincident(omap.V[nodes], g, omap.tol))]
        targets = np.r_[nodes, N + 1]
        vis_s = targets[omap.visible(s, pts[targets])]
        vis_g = nodes[omap.visible(g, omap.V[nodes])]
        # start sees vertices (and maybe the goal); the goal is seen by vertices
        s_nbr = vis_s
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
        res.algorithm = name
        res.visibility_tests = tests
        return res
