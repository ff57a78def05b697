"""Independent checks of planned paths, by GEOS (shapely) and dense sampling, not by the planners' predicates.

Used by the tests and the benchmark to certify that paths are collision-free.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import ArrayLike
from shapely.geometry import LineString, Polygon

from calgraph.planning.problem import MovingObstacle

__all__ = ["static_path_collisions", "moving_path_collisions"]


def static_path_collisions(polygons: Sequence[Polygon], path: ArrayLike, depth_m: float = 1e-6) -> list[int]:
    """Indices of path legs that enter some polygon deeper than ``depth_m`` (GEOS on shrunk polygons)."""
    P = np.asarray(path, dtype=float)[:, :2]
    shrunk = [p.buffer(-depth_m) for p in polygons]
    shrunk = [s for s in shrunk if not s.is_empty]
    bad = []
    for k in range(len(P) - 1):
        if np.all(P[k] == P[k + 1]):
            continue
        seg = LineString([P[k], P[k + 1]])
        if any(seg.intersects(s) for s in shrunk):
            bad.append(k)
    return bad


def moving_path_collisions(
    obstacles: Sequence[MovingObstacle], path_xyt: ArrayLike, *, dt_s: float = 1e-3, depth_m: float = 1e-6
) -> list[tuple[float, int]]:
    """Dense time sampling: ``(time, obstacle)`` pairs where the robot is inside an obstacle by more than ``depth_m``.

    ``path_xyt`` (K, 3) rows ``[x, y, t]``, the robot moving linearly between
    rows (waiting where x, y repeat). Samples every ``dt_s`` seconds and at
    every row time; obstacles are offset with their own
    :meth:`MovingObstacle.offset` and tested with GEOS point-in-polygon
    against polygons shrunk by ``depth_m`` (so grazing contact is allowed).
    """
    P = np.asarray(path_xyt, dtype=float)
    if len(P) == 0:
        return []
    t0, t_end = P[0, 2], P[-1, 2]
    ts = np.unique(np.concatenate([np.arange(t0, t_end, dt_s), P[:, 2], [t_end]]))
    x = np.interp(ts, P[:, 2], P[:, 0])
    y = np.interp(ts, P[:, 2], P[:, 1])
    hits: list[tuple[float, int]] = []
    for i, o in enumerate(obstacles):
        shrunk = o.polygon.buffer(-depth_m)
        if shrunk.is_empty:
            continue
        off = o.offset(ts)
        inside = shapely.contains_xy(shrunk, x - off[:, 0], y - off[:, 1])
        hits.extend((float(ts[k]), i) for k in np.flatnonzero(inside))
    return sorted(hits)
