"""Best-first graph search (Dijkstra, or A* with a consistent heuristic) over numbered nodes, and path tracing.

One loop for every planner that searches an explicit graph: the full
visibility graph (:mod:`calgraph.planning.vgraph`) and V*GRAPH's eager mode
(:mod:`calgraph.planning.vstar`). Nodes are ``0..M-1``; successors come from a
callback, so the graph can be generated lazily.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calgraph.planning.problem import PlanResult

__all__ = ["Neighbours", "SearchTree", "best_first_search", "explored_segments", "graph_search", "trace_path"]

FloatArray = NDArray[np.float64]

#: ``neighbours(u, parent_of_u) -> (indices, weights)``; ``parent_of_u`` is -1 for the start.
Neighbours = Callable[[int, int], tuple[NDArray[np.intp], FloatArray]]


@dataclass
class SearchTree:
    """What one search leaves behind, all indexed by node.

    ``gval`` (M,) cost from the start (``inf`` if never reached), ``parent``
    (M,) predecessor (-1 for none), ``closed`` (M,) expanded or finished;
    ``expanded`` the number of nodes expanded (the goal, when reached, is not
    counted), ``explored`` the (parent, child) pairs of every improvement, in order.
    """

    gval: FloatArray
    parent: NDArray[np.intp]
    closed: NDArray[np.bool_]
    expanded: int
    explored: list[tuple[int, int]]


def best_first_search(
    hval: FloatArray,
    start: int,
    goal: int,
    neighbours: Neighbours,
    *,
    gval: FloatArray | None = None,
    parent: NDArray[np.intp] | None = None,
    closed: NDArray[np.bool_] | None = None,
) -> SearchTree:
    """Best-first search on ``g + h`` from node ``start`` until node ``goal`` is taken off the open list.

    Parameters
    ----------
    hval
        (M,) heuristic per node (zeros: Dijkstra). It must be consistent, so
        every node is expanded at most once and the goal's cost is optimal.
    start, goal
        Node indices.
    neighbours
        ``neighbours(u, parent_of_u) -> (indices, weights)``, called once per expanded node.
    gval, parent, closed
        Optional (M,) arrays to work in (``inf``, ``-1``, ``False``); fresh ones by default.
    """
    M = len(hval)
    gval = np.full(M, np.inf) if gval is None else gval
    parent = np.full(M, -1, dtype=np.intp) if parent is None else parent
    closed = np.zeros(M, dtype=bool) if closed is None else closed
    gval[start] = 0.0
    heap: list[tuple[float, float, int]] = [(hval[start], 0.0, start)]
    expanded = 0
    explored: list[tuple[int, int]] = []
    while heap:
        _, gu, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        if u == goal:
            break
        expanded += 1
        idx, w = neighbours(u, int(parent[u]))
        if len(idx) == 0:
            continue
        cand = gu + w
        better = (cand < gval[idx]) & ~closed[idx]
        for k, c in zip(idx[better].tolist(), cand[better].tolist(), strict=True):
            gval[k] = c
            parent[k] = u
            explored.append((u, k))
            heapq.heappush(heap, (c + hval[k], c, k))
    return SearchTree(gval, parent, closed, expanded, explored)


def trace_path(parent: NDArray[np.intp] | Sequence[int], start: int, goal: int) -> list[int]:
    """Node indices from ``start`` to ``goal`` following ``parent`` links back from the goal."""
    chain = [goal]
    while chain[-1] != start:
        chain.append(int(parent[chain[-1]]))
    return chain[::-1]


def explored_segments(pts: FloatArray, explored: list[tuple[int, int]]) -> FloatArray:
    """(E, 2, 2) segments ``[pts[a], pts[b]]`` of the explored (parent, child) pairs, for display."""
    return np.array([[pts[a], pts[b]] for a, b in explored]).reshape(-1, 2, 2)


def graph_search(
    pts: FloatArray,
    start: int,
    goal: int,
    neighbours: Callable[[int], tuple[NDArray[np.intp], FloatArray]],
    *,
    astar: bool,
) -> PlanResult:
    """Dijkstra (``astar=False``) or A* with the Euclidean heuristic over nodes ``pts`` (M, 2).

    ``neighbours(u) -> (indices, weights)``. The heuristic is consistent, so
    every node is expanded at most once; ``expanded`` counts the goal too.
    """
    M = len(pts)
    goal_pt = pts[goal]
    hval = np.hypot(*(pts - goal_pt).T) if astar else np.zeros(M)
    tree = best_first_search(hval, start, goal, lambda u, _parent: neighbours(u))
    expanded = tree.expanded + int(tree.closed[goal])
    ex = explored_segments(pts, tree.explored)
    if not tree.closed[goal]:
        return PlanResult(False, "", np.zeros((0, 2)), float("inf"), expanded, 0, "goal not reachable", explored=ex)
    path = pts[trace_path(tree.parent, start, goal)]
    return PlanResult(True, "", path, float(tree.gval[goal]), expanded, 0, explored=ex)
