"""V*GRAPH: A* over a lazily generated, pruned visibility graph (Alexopoulos & Griffin 1992, sec. III).

The search is A* on path length with the Euclidean distance to the goal as
heuristic (admissible and consistent, so a node is expanded at most once and
the first time the goal is taken off the open list its length is optimal).
Successors are generated only when a node is expanded, and only among the
vertices a shortest path can bend at; each survivor costs one segment
visibility test.

Which vertices a shortest path can bend at
------------------------------------------
A shortest path among polygons is a taut string: a polyline whose interior
vertices are obstacle vertices where it wraps around the obstacle. Two
necessary conditions prune the candidates from the current node ``w``:

1. **Reflex (free-space) vertices** -- the paper's Theorem 2. The paper says the
   path bends only at "obtuse" vertices. Read literally (the obstacle's
   interior angle exceeds 90 degrees) this is *wrong*: it drops acute convex
   corners, e.g. the tip of a thin spike, which optimal paths do bend at
   (``tests/planning/test_vstar.py::test_literal_obtuse_reading_loses_the_optimal_path``).
   The correct statement is that the angle on the *free-space* side exceeds
   180 degrees: the vertex is a reflex vertex of the free space, i.e. a convex
   corner of the obstacle. Only those are kept (``ObstacleMap.convex``).
2. **Tangency** -- the paper's Theorem 1 says only the extreme vertices of a
   ``w``-visible sequence of an obstacle's vertices need to be considered.
   Reading "extreme" as the two angular extremes of the obstacle seen from
   ``w`` is wrong for non-convex obstacles: a path into a cavity bends at a
   lip vertex that is no angular extreme of the whole obstacle
   (``test_angular_extremes_reading_loses_the_optimal_path``). The exact form
   is a local tangency test: the path can bend at ``v`` only if both ring
   neighbours of ``v`` lie on the same side of the line through ``w`` and
   ``v`` (a neighbour on the line counts for either side). Otherwise the line
   of approach separates the neighbours, and the path can be shortened at
   ``v``. The same holds at the departure end: a segment leaving a vertex
   ``w`` must also be tangent at ``w`` (a "bitangent" of the two
   obstacles), otherwise it would cut into the obstacle at ``w`` or the path
   could be shortened there.

The goal is always a candidate. Pruned candidates are never visibility-tested,
which is where the speed comes from; the result equals the full visibility
graph's shortest path (checked on every benchmark query).

Lazy edge evaluation
--------------------
By default (``lazy=True``) a successor enters the open list at its optimistic
cost ``g + |w v|`` without a visibility test; the test runs when A* takes the
entry off the list, and a blocked entry is dropped. The true cost of an edge is
its length if visible and infinite otherwise, so with a consistent heuristic
the first verified entry of a node carries its optimal cost: the result is the
same as testing every successor when it is generated (``lazy=False``, the
paper's scheme), with far fewer tests. Tests are batched: the entry taken off
the list is tested together with the next open entries (``batch``).

Per-map work
------------
:class:`VStarPlanner` keeps the :class:`~calgraph.planning.geometry.ObstacleMap` (edge
arrays, convex-corner flags, STRtree). With ``cache=True`` vertex-to-vertex
visibility results, which do not depend on the query, are kept across
queries on the same map.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.planning.geometry import ObstacleMap, coincident
from calgraph.planning.problem import PlanResult, StaticProblem
from calgraph.planning.search import best_first_search, explored_segments, trace_path

__all__ = ["VStarPlanner", "plan_static"]

FloatArray = NDArray[np.float64]


@dataclass
class VStarPlanner:
    """V*GRAPH on one map; call :meth:`plan` per query.

    Parameters
    ----------
    omap
        The inflated, merged obstacles (see :func:`calgraph.planning.problem.obstacle_map`).
    cache
        Memoise visibility results between vertices across queries (they do
        not depend on the query).
    lazy
        Test a successor's visibility only when A* takes it off the open
        list (default), instead of when its predecessor is expanded.
    batch
        With ``lazy``, the edge of the entry taken off the open list is tested
        in one vectorised batch with those of the next ``batch - 1`` open
        entries (speculative, results kept for the query; the order of
        expansion and so the result are unchanged).
    bend_rule
        ``"reflex"`` (correct) or ``"obtuse_literal"`` (the paper's Theorem 2
        read literally: obstacle interior angle > 90 degrees; for tests only).
    candidate_rule
        ``"tangent"`` (correct) or ``"angular_extremes"`` (Theorem 1 read as
        the two angular extremes of each obstacle seen from the node; for
        tests only).
    """

    omap: ObstacleMap
    cache: bool = True
    bend_rule: str = "reflex"
    candidate_rule: str = "tangent"
    lazy: bool = True
    batch: int = 24
    _memo: dict[tuple[int, int], bool] = field(default_factory=dict, repr=False)
    _succ: dict[int, tuple[NDArray[np.intp], FloatArray]] = field(default_factory=dict, repr=False)
    _bend: NDArray[np.intp] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        om = self.omap
        if self.bend_rule == "reflex":
            keep = om.convex.copy()
        elif self.bend_rule == "obtuse_literal":
            e = om.V[om.nxt] - om.V
            g = om.V[om.prv] - om.V
            ang = np.arctan2(e[:, 0] * g[:, 1] - e[:, 1] * g[:, 0], (e * g).sum(1)) % (2 * np.pi)
            keep = (ang > np.pi / 2) & (ang < np.pi)
        else:
            raise ValueError(f"unknown bend_rule {self.bend_rule!r}")
        if self.candidate_rule not in ("tangent", "angular_extremes"):
            raise ValueError(f"unknown candidate_rule {self.candidate_rule!r}")
        if len(om.frame) == len(keep):
            keep &= ~om.frame  # a boundary wall's frame corners are unreachable from inside
        self._bend = np.flatnonzero(keep)

    def _candidates(self, p: FloatArray, u: int | None) -> NDArray[np.intp]:
        om = self.omap
        # no zero-length edge: a vertex at the node's own place (``u`` itself, a vertex of
        # another ring touching it there, or the vertex the start lies on) is no successor
        V = om.V[self._bend]
        cand = self._bend[np.hypot(V[:, 0] - p[0], V[:, 1] - p[1]) > om.tol]
        if self.candidate_rule == "tangent":
            cand = cand[om.tangent(p, cand)]
        else:
            cand = self._angular_extremes(p, cand)
        if u is not None and len(cand):
            cand = cand[om.tangent_from(u, om.V[cand])]
        return cand

    def _angular_extremes(self, p: FloatArray, cand: NDArray[np.intp]) -> NDArray[np.intp]:
        om = self.omap
        out: list[int] = []
        for r in np.unique(om.ring[cand]):
            members = cand[om.ring[cand] == r]
            ring_all = np.flatnonzero(om.ring == r)
            c = om.V[ring_all].mean(axis=0) - p
            d = om.V[members] - p
            ang = np.arctan2(c[0] * d[:, 1] - c[1] * d[:, 0], d @ c)
            out.extend({int(members[np.argmin(ang)]), int(members[np.argmax(ang)])})
        return np.array(sorted(out), dtype=np.intp)

    def _turn_ok(self, u: int, w: FloatArray, targets: FloatArray) -> NDArray[np.bool_]:
        """Taut-string condition at vertex ``u`` reached from ``w``: the path turns towards the obstacle.

        The ring neighbours of ``u`` lie on one side of the line ``w -> u``
        (tangency); a shortest path continuing to ``x`` must turn to that side
        (or go straight on), otherwise the corner at ``u`` can be cut.
        """
        om = self.omap
        p = om.V[u]
        din = p - w
        L = float(np.hypot(*din))
        if L == 0:
            return np.ones(len(targets), dtype=bool)
        din = din / L
        sides = [float(din[0] * n[1] - din[1] * n[0]) for n in (om.V[om.nxt[u]] - p, om.V[om.prv[u]] - p)]
        sigma = next((np.sign(x) for x in sides if abs(x) > om.tol), 0.0)
        if sigma == 0:
            return np.ones(len(targets), dtype=bool)
        d = targets - p
        turn = (din[0] * d[:, 1] - din[1] * d[:, 0]) * sigma
        return turn >= -om.tol * np.maximum(np.hypot(*d.T), 1.0)

    def _successors(
        self, u: int | None, p: FloatArray, w: FloatArray | None = None
    ) -> tuple[NDArray[np.intp], FloatArray]:
        if u is not None and self.cache and u in self._succ:
            return self._succ[u]
        om = self.omap
        cand = self._candidates(p, u)
        if u is not None and w is not None and not self.cache and len(cand):
            cand = cand[self._turn_ok(u, w, om.V[cand])]
        if len(cand):
            cand = cand[om.visible(p, om.V[cand])]
        w = np.hypot(*(om.V[cand] - p).T) if len(cand) else np.zeros(0)
        if u is not None and self.cache:
            self._succ[u] = (cand, w)
        return cand, w

    def plan(self, start: ArrayLike, goal: ArrayLike) -> PlanResult:
        """Shortest path among the map's obstacles from ``start`` to ``goal`` (2,) metres.

        The path has no repeated points: a start on the goal gives the one-point path.
        """
        s = np.asarray(start, dtype=float)
        if np.hypot(*(np.asarray(goal, dtype=float) - s)) <= self.omap.tol:
            return PlanResult(True, "vstar", s[None].copy(), 0.0, 0, 0)
        return self._plan_lazy(start, goal) if self.lazy else self._plan_eager(start, goal)

    def _edges_free(self, pairs: list[tuple[int, int]], pts: FloatArray, N: int) -> list[bool]:
        """Visibility of node pairs in one vectorised batch (memoised for vertex pairs when ``cache``)."""
        out: list[bool | None] = [None] * len(pairs)
        need = []
        for i, (a, b) in enumerate(pairs):
            if self.cache and a < N and b < N:
                hit = self._memo.get((a, b) if a < b else (b, a))
                if hit is not None:
                    out[i] = hit
                    continue
            need.append(i)
        if need:
            A = np.array([pairs[i][0] for i in need])
            B = np.array([pairs[i][1] for i in need])
            free = ~self.omap.blocked(pts[A], pts[B])
            for i, ok in zip(need, free.tolist(), strict=True):
                out[i] = ok
                a, b = pairs[i]
                if self.cache and a < N and b < N:
                    self._memo[(a, b) if a < b else (b, a)] = ok
        return [bool(x) for x in out]

    def _search_arrays(
        self, start: ArrayLike, goal: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.intp], NDArray[np.bool_]]:
        """Node coordinates (obstacle vertices, then start and goal), the Euclidean heuristic to the
        goal, and fresh cost, parent and closed arrays for one A* query."""
        N = self.omap.n_vertices
        pts = np.vstack([self.omap.V, np.asarray(start, dtype=float)[None], np.asarray(goal, dtype=float)[None]])
        hval = np.hypot(*(pts - pts[N + 1]).T)
        gval = np.full(N + 2, np.inf)
        parent = np.full(N + 2, -1, dtype=np.intp)
        # The start and goal nodes stand for the vertices at their places: closing those
        # vertices keeps every path free of repeated points (a start or goal on an obstacle
        # vertex is common) and loses nothing, since the start node may leave towards anything
        # the vertex may, and the goal node is reachable from wherever the vertex is.
        closed = np.zeros(N + 2, dtype=bool)
        closed[:N] = coincident(self.omap.V, pts[N], self.omap.tol) | coincident(self.omap.V, pts[N + 1], self.omap.tol)
        return pts, hval, gval, parent, closed

    def _plan_lazy(self, start: ArrayLike, goal: ArrayLike) -> PlanResult:
        """A* with lazy edge evaluation: a successor enters the open list at its optimistic (Euclidean)
        cost, and its visibility is tested only when it is taken off the list. Exact: an edge's true
        cost is its length if visible and infinite otherwise, and the heuristic is consistent, so the
        first verified entry of a node has its optimal cost."""
        om = self.omap
        N = om.n_vertices
        S, G = N, N + 1
        pts, hval, gval, parent, closed = self._search_arrays(start, goal)
        tests0 = om.n_tests
        heap: list[tuple[float, float, int, int]] = [(float(hval[S]), 0.0, S, -1)]
        expanded = 0
        explored: list[tuple[int, int]] = []
        known: dict[tuple[int, int], bool] = {}
        while heap:
            fu, gu, u, par = heapq.heappop(heap)
            if closed[u]:
                continue
            if par >= 0 and (par, u) not in known:
                # test this edge together with the next few unverified open entries (one batch)
                batch = [(fu, gu, u, par)]
                while heap and len(batch) < self.batch:
                    e = heapq.heappop(heap)
                    if not closed[e[2]]:
                        batch.append(e)
                todo = [(e[3], e[2]) for e in batch if (e[3], e[2]) not in known]
                for pair, ok in zip(todo, self._edges_free(todo, pts, N), strict=True):
                    known[pair] = ok
                for e in batch[1:]:
                    heapq.heappush(heap, e)
            if par >= 0 and not known[(par, u)]:
                continue
            closed[u] = True
            gval[u] = gu
            parent[u] = par
            if par >= 0:
                explored.append((par, u))
            if u == G:
                break
            expanded += 1
            p = pts[u]
            if u == S:
                idx = self._candidates(p, None)
            else:
                idx = self._candidates(p, u)
                idx = idx[self._turn_ok(u, pts[par], om.V[idx])] if len(idx) else idx
            idx = idx[~closed[idx]]
            if u == S or self._turn_ok(u, pts[par], pts[G][None])[0]:
                idx = np.append(idx, G)
            if len(idx) == 0:
                continue
            c = gu + np.hypot(*(pts[idx] - p).T)
            f = c + hval[idx]
            for fk, ck, k in zip(f.tolist(), c.tolist(), idx.tolist(), strict=True):
                heapq.heappush(heap, (fk, ck, k, u))
        return self._result(pts, closed, gval, parent, S, G, expanded, om.n_tests - tests0, explored)

    def _plan_eager(self, start: ArrayLike, goal: ArrayLike) -> PlanResult:
        """A* testing every candidate successor's visibility when its predecessor is expanded."""
        om = self.omap
        N = om.n_vertices
        S, G = N, N + 1
        pts, hval, gval, parent, closed = self._search_arrays(start, goal)
        tests0 = om.n_tests

        def neighbours(u: int, par: int) -> tuple[NDArray[np.intp], FloatArray]:
            p = pts[u]
            prev = pts[par] if u != S else None
            idx, w = self._successors(None if u == S else u, p, prev)
            if prev is not None and self.cache and len(idx):
                keep = self._turn_ok(u, prev, pts[idx])
                idx, w = idx[keep], w[keep]
            # the goal: one extra test from every expanded node
            goal_pt = pts[G][None]
            if (prev is None or self._turn_ok(u, prev, goal_pt)[0]) and not om.blocked(p[None], goal_pt)[0]:
                idx = np.append(idx, G)
                w = np.append(w, hval[u])
            return idx, w

        tree = best_first_search(hval, S, G, neighbours, gval=gval, parent=parent, closed=closed)
        return self._result(pts, closed, gval, parent, S, G, tree.expanded, om.n_tests - tests0, tree.explored)

    @staticmethod
    def _result(pts, closed, gval, parent, S, G, expanded, tests, explored) -> PlanResult:
        ex = explored_segments(pts, explored)
        if not closed[G]:
            return PlanResult(
                False,
                "vstar",
                np.zeros((0, 2)),
                float("inf"),
                expanded,
                tests,
                reason="the goal is not reachable from the start: every visible route is closed off by obstacles",
                explored=ex,
            )
        return PlanResult(True, "vstar", pts[trace_path(parent, S, G)], float(gval[G]), expanded, tests, explored=ex)


def plan_static(problem: StaticProblem, *, algorithm: str = "vstar", join: str = "mitre") -> PlanResult:
    """Plan a :class:`~calgraph.planning.problem.StaticProblem`: ``"vstar"``, ``"vgraph"`` (Dijkstra) or ``"astar"``.

    This is the one-call API: it inflates and merges the obstacles, checks
    start and goal, and runs the chosen planner.
    """
    from calgraph.planning.problem import obstacle_map
    from calgraph.planning.vgraph import VisibilityGraph

    omap = obstacle_map(problem, join=join)
    if algorithm == "vstar":
        res = VStarPlanner(omap, cache=False).plan(problem.start, problem.goal)
    elif algorithm in ("vgraph", "astar"):
        vg = VisibilityGraph.build(omap)
        res = vg.plan(problem.start, problem.goal, astar=algorithm == "astar")
        res.visibility_tests += vg.build_tests
    else:
        from calgraph.estimation.errors import InputError

        raise InputError(f"unknown static algorithm {algorithm!r}; expected vstar, vgraph or astar", field="algorithm")
    wall = omap.wall()
    res.extra["obstacles_inflated"] = [
        np.asarray(ring.coords)[:-1].tolist()
        for p in omap.polygons
        for ring in (list(p.interiors) if wall is not None and p is wall else [p.exterior])
    ]  # the wall's rings are the shrunk boundary (its frame box is not drawn)
    return res
