"""Seeded synthetic planning problems: random polygon maps and moving-obstacle scenes.

Every generator returns a plain dict in the JSON schema of :mod:`calgraph.planning.problem`
(``{"obstacles": ..., "start": ..., "goal": ..., ...}``), so a dataset, a file and
a hand-written problem go through the same parser. Units: metres, seconds, m/s.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
from shapely import unary_union
from shapely.geometry import Point, Polygon

from calgraph.datasets.registry import DatasetInfo, register

__all__ = ["random_polygon", "random_map", "random_queries", "random_room", "random_moving_scene"]


def random_polygon(
    rng: np.random.Generator, center: np.ndarray, radius: float, *, convex: bool, n_vertices: int | None = None
) -> np.ndarray:
    """(K, 2) counter-clockwise simple polygon inside the disc (``center``, ``radius``).

    Convex: vertices on the circle at sorted random angles. Non-convex: a
    star-shaped polygon (radii drawn in [0.3, 1] x radius, alternating deep and
    shallow so at least one vertex is reflex).
    """
    k = int(n_vertices if n_vertices is not None else rng.integers(4, 8) if convex else rng.integers(6, 11))
    gaps = rng.uniform(0.5, 1.5, size=k)
    ang = np.cumsum(gaps) / gaps.sum() * 2 * np.pi + rng.uniform(0, 2 * np.pi)
    if convex:
        rad = np.full(k, radius)
    else:
        rad = radius * np.where(np.arange(k) % 2 == 0, rng.uniform(0.8, 1.0, k), rng.uniform(0.3, 0.6, k))
    pts = center + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    return pts


def random_map(
    n_obstacles: int = 50,
    seed: int = 0,
    *,
    extent_m: float = 100.0,
    fill: float = 0.25,
    nonconvex_fraction: float = 0.5,
    gap_m: float = 0.5,
) -> dict[str, Any]:
    """A square map ``[0, extent_m]^2`` with ``n_obstacles`` disjoint random polygons covering about ``fill``.

    Obstacles are separated by at least ``gap_m`` (their bounding discs are).
    Start and goal are opposite corners' neighbourhoods, free.
    """
    rng = np.random.default_rng([seed, 6001])
    r_mean = np.sqrt(fill * extent_m**2 / (n_obstacles * np.pi))
    placed: list[tuple[np.ndarray, float]] = []
    obstacles: list[list[list[float]]] = []
    tries = 0
    while len(obstacles) < n_obstacles and tries < 200 * n_obstacles:
        tries += 1
        r = r_mean * rng.uniform(0.6, 1.4)
        c = rng.uniform(r + gap_m, extent_m - r - gap_m, size=2)
        if any(np.hypot(*(c - c2)) < r + r2 + gap_m for c2, r2 in placed):
            continue
        placed.append((c, r))
        convex = rng.uniform() >= nonconvex_fraction
        obstacles.append(random_polygon(rng, c, r, convex=convex).round(6).tolist())
    d: dict[str, Any] = {"obstacles": obstacles, "robot_radius": 0.0}
    q = random_queries(d, 1, seed)[0]
    d["start"], d["goal"] = q
    return d


def random_queries(
    map_dict: dict[str, Any], n: int, seed: int, *, min_separation: float = 0.5, margin_m: float = 0.0
) -> list[tuple[list[float], list[float]]]:
    """``n`` (start, goal) pairs uniformly in the map's bounding box, outside every obstacle.

    ``min_separation`` is a fraction of the box diagonal (long queries);
    ``margin_m`` keeps points that far from obstacles (use >= the robot radius).
    """
    rng = np.random.default_rng([seed, 6002])
    polys = [Polygon(o) for o in map_dict["obstacles"]]
    allv = np.vstack([np.asarray(o) for o in map_dict["obstacles"]])
    lo, hi = allv.min(0), allv.max(0)
    diag = float(np.hypot(*(hi - lo)))

    def free_point() -> np.ndarray:
        while True:
            p = rng.uniform(lo, hi)
            pt = Point(p)
            if all(poly.distance(pt) > margin_m and not poly.contains(pt) for poly in polys):
                return p

    out: list[tuple[list[float], list[float]]] = []
    while len(out) < n:
        a, b = free_point(), free_point()
        if np.hypot(*(a - b)) >= min_separation * diag:
            out.append((a.round(6).tolist(), b.round(6).tolist()))
    return out


def random_room(
    n_holes: int = 5,
    seed: int = 0,
    *,
    extent_m: float = 20.0,
    n_boundary: int = 12,
    robot_radius_m: float = 0.0,
    gap_m: float = 0.3,
) -> dict[str, Any]:
    """A room: a star-shaped outer ``boundary`` (``n_boundary`` vertices, about half reflex) with
    ``n_holes`` disjoint random polygons inside it, and one start/goal pair.

    The boundary lies in the disc of radius ``extent_m / 2`` around ``(extent_m / 2, extent_m / 2)``;
    holes keep ``gap_m`` from it and from each other; start and goal lie inside the boundary,
    more than ``robot_radius_m + gap_m`` from it and from every hole.
    """
    rng = np.random.default_rng([seed, 6004])
    c = np.full(2, extent_m / 2)
    R = extent_m / 2
    boundary = random_polygon(rng, c, R, convex=False, n_vertices=n_boundary)
    room = Polygon(boundary)
    placed: list[Polygon] = []
    holes: list[list[list[float]]] = []
    tries = 0
    while len(holes) < n_holes and tries < 500 * max(n_holes, 1):
        tries += 1
        r = R * rng.uniform(0.08, 0.18)
        centre = rng.uniform(c - R, c + R)
        disc = Point(centre).buffer(r + gap_m)
        if not room.contains(disc) or any(disc.intersects(p) for p in placed):
            continue
        verts = random_polygon(rng, centre, r, convex=bool(rng.uniform() < 0.5)).round(6)
        placed.append(Polygon(verts))
        holes.append(verts.tolist())
    margin = robot_radius_m + gap_m
    free = room.buffer(-margin).difference(unary_union([p.buffer(margin) for p in placed]))

    def free_point() -> np.ndarray:
        lo, hi = np.asarray(room.bounds[:2]), np.asarray(room.bounds[2:])
        while True:
            q = rng.uniform(lo, hi).round(6)
            if free.contains(Point(q)):
                return q

    start, goal = free_point(), free_point()
    return {
        "boundary": boundary.round(6).tolist(),
        "obstacles": holes,
        "start": start.tolist(),
        "goal": goal.tolist(),
        "robot_radius": robot_radius_m,
    }


def random_moving_scene(
    n_obstacles: int = 20,
    seed: int = 0,
    *,
    extent_m: float = 60.0,
    speed: float = 1.0,
    max_obstacle_speed: float = 0.7,
    fill: float = 0.12,
    waypoint_fraction: float = 0.3,
) -> dict[str, Any]:
    """A moving scene: convex obstacles translating at up to ``max_obstacle_speed`` (< ``speed``).

    Start at the left edge, goal at the right edge; a fraction of obstacles
    follow piecewise-linear ``waypoints`` (3 legs), the rest constant
    velocities. Obstacles start clear of the start and goal.
    """
    rng = np.random.default_rng([seed, 6003])
    start = np.array([0.04 * extent_m, 0.5 * extent_m])
    goal = np.array([0.96 * extent_m, 0.5 * extent_m])
    r_mean = np.sqrt(fill * extent_m**2 / (n_obstacles * np.pi))
    obstacles: list[dict[str, Any]] = []
    placed: list[tuple[np.ndarray, float]] = []
    tries = 0
    while len(obstacles) < n_obstacles and tries < 500 * n_obstacles:
        tries += 1
        r = r_mean * rng.uniform(0.6, 1.4)
        c = rng.uniform([0.12 * extent_m, r], [0.88 * extent_m, extent_m - r])
        if any(np.hypot(*(c - c2)) < r + r2 + 0.5 for c2, r2 in placed):
            continue
        if min(np.hypot(*(c - start)), np.hypot(*(c - goal))) < r + 2.0:
            continue
        placed.append((c, r))
        verts = random_polygon(rng, c, r, convex=True).round(6).tolist()
        sp = rng.uniform(0.2, 1.0) * max_obstacle_speed
        ang = rng.uniform(0, 2 * np.pi)
        if rng.uniform() < waypoint_fraction:
            t = np.cumsum(rng.uniform(5, 20, size=3))
            wps = [[0.0, 0.0, 0.0]]
            off = np.zeros(2)
            prev_t = 0.0
            for tk in t:
                ang += rng.uniform(-2, 2)
                off = off + sp * (tk - prev_t) * np.array([np.cos(ang), np.sin(ang)])
                wps.append([round(float(tk), 6), round(float(off[0]), 6), round(float(off[1]), 6)])
                prev_t = tk
            obstacles.append({"vertices": verts, "waypoints": wps})
        else:
            obstacles.append({"vertices": verts, "velocity": [round(sp * np.cos(ang), 6), round(sp * np.sin(ang), 6)]})
    return {
        "obstacles": obstacles,
        "start": start.tolist(),
        "goal": goal.tolist(),
        "speed": speed,
        "allow_wait": True,
        "robot_radius": 0.0,
    }


def _size_static(n: int) -> str:
    return f"{n} polygons (half non-convex), 100 m x 100 m"


register(
    DatasetInfo(
        name="planning_static",
        kind="planning",
        description="seeded random polygon map (convex and non-convex), one start/goal query",
        units_frames="metres, world frame; planning problem JSON (docs/formats.md#planning-problem-json)",
        source="synthetic, seeded (datasets/planning_synth.py)",
        loader=partial(random_map, 50),
        size_fn=partial(_size_static, 50),
    )
)
register(
    DatasetInfo(
        name="planning_moving",
        kind="planning",
        description="seeded scene of 20 translating convex polygons (constant velocity and waypoints)",
        units_frames="metres, seconds, m/s; planning problem JSON (docs/formats.md#planning-problem-json)",
        source="synthetic, seeded (datasets/planning_synth.py)",
        loader=partial(random_moving_scene, 20),
        size_fn=lambda: "20 moving polygons, 60 m x 60 m, robot 1 m/s",
    )
)
