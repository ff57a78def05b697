"""Planning problems and results: the data model, and the JSON format anyone can write.

Static problem (metres, world frame)::

    {"obstacles": [[[x, y], ...], ...], "start": [x, y], "goal": [x, y], "robot_radius": r,
     "boundary": [[x, y], ...]}

``"boundary"`` (optional, static and moving problems): the outer boundary polygon, a simple
polygon's vertices in either orientation (a room's walls; the free space is inside it, the
obstacles are its holes, as in extremitypathfinder's environments). It is shrunk by the robot
radius as the obstacles are grown; start and goal must lie inside it (an error names the field),
and paths stay inside it. Obstacles may cross it or lie outside it (that part is wall anyway).

Moving problem: each obstacle is an object ``{"vertices": [[x, y], ...], "velocity": [vx, vy]}``
(vertices at time 0, constant velocity in m/s) or ``{"vertices": ..., "waypoints": [[t, dx, dy], ...]}``
(piecewise-linear translation: the offset ``(dx, dy)`` at time ``t`` s, linear in between, held
before the first and after the last waypoint); a plain vertex list is a static obstacle. Plus
``"speed": v`` (m/s), optional ``"speeds": [v1, ...]`` (the robot may use any of these discrete
speeds on each straight leg) and ``"allow_wait": bool`` (default true).

Every field is validated, and a key the format does not know (or one given at the wrong level, such
as ``"velocity"`` at the top level) is an error naming its path; errors are
:class:`~calgraph.estimation.errors.InputError` naming the file and the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import MAX_ABS_VALUE, check_keys, load_json, number_array
from calgraph.estimation.schemas import validate_json
from calgraph.planning.geometry import ObstacleMap, as_polygon, as_polygons, boundary_wall, inflate, strictly_inside

__all__ = [
    "StaticProblem",
    "MovingObstacle",
    "MovingProblem",
    "PlanResult",
    "problem_from_dict",
    "load_problem",
    "obstacle_map",
]

FloatArray = NDArray[np.float64]

#: the keys of each level of the format, in the documented order
_STATIC_KEYS = ("obstacles", "start", "goal", "robot_radius", "boundary", "name", "description")
_MOVING_KEYS = (*_STATIC_KEYS, "speed", "speeds", "allow_wait")
_OBSTACLE_KEYS = ("vertices", "velocity", "waypoints")


def _point(x: Any, field: str, path: str | None) -> FloatArray:
    if not isinstance(x, (np.ndarray, tuple)):  # a parsed JSON value: numbers only, none over MAX_ABS_VALUE
        number_array(x, path=path, field=field)
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"expected [x, y], got {x!r}", path=path, field=field) from None
    if a.shape != (2,):
        raise InputError(f"expected [x, y], got shape {a.shape}", path=path, field=field)
    if not np.all(np.isfinite(a)):
        raise InputError(f"coordinates must be finite, got {a.tolist()}", path=path, field=field)
    return a


def _coords(x: Any, field: str, path: str | None) -> Any:
    """``x`` unchanged once it is checked to be a list of points of numbers (finite, under MAX_ABS_VALUE)."""
    number_array(x, ndim=2, path=path, field=field)
    return x


def _positive(x: Any, field: str, path: str | None, *, allow_zero: bool = False) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise InputError(f"expected a number, got {x!r}", path=path, field=field)
    v = float(x) if abs(x) <= MAX_ABS_VALUE else math.inf  # also integers too large for a float
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        want = ">= 0" if allow_zero else "> 0"
        raise InputError(f"expected a finite number {want}, got {x!r}", path=path, field=field)
    return v


@dataclass
class StaticProblem:
    """Shortest path for a disc robot among static polygons.

    ``obstacles`` are validated, oriented polygons (not yet inflated),
    ``start``/``goal`` (2,) metres, ``robot_radius_m`` >= 0, ``boundary`` the
    optional outer boundary polygon (free space inside it; not yet shrunk).
    """

    obstacles: list[Polygon]
    start: FloatArray
    goal: FloatArray
    robot_radius_m: float = 0.0
    source: str = ""
    boundary: Polygon | None = None

    @classmethod
    def make(
        cls,
        obstacles: Any,
        start: ArrayLike,
        goal: ArrayLike,
        robot_radius_m: float = 0.0,
        source: str = "",
        boundary: Any = None,
    ) -> StaticProblem:
        """From shapely geometries or vertex lists (validated); ``boundary`` a shapely Polygon or vertex list."""
        return cls(
            as_polygons(obstacles),
            _point(start, "start", None),
            _point(goal, "goal", None),
            _positive(robot_radius_m, "robot_radius", None, allow_zero=True),
            source,
            None if boundary is None else as_polygon(boundary, field="boundary"),
        )


@dataclass
class MovingObstacle:
    """A polygon translating along a piecewise-linear offset path.

    ``polygon`` holds the vertices at offset zero; at time ``t`` (s) the
    obstacle is ``polygon + offset(t)``. ``times`` (K,) strictly increasing,
    starting at 0; ``offsets`` (K, 2) metres at those times; after the last
    time the obstacle moves with ``final_velocity`` (2,) m/s (zero for
    waypoint paths, the constant velocity for constant-velocity obstacles).
    """

    polygon: Polygon
    times: FloatArray
    offsets: FloatArray
    final_velocity: FloatArray

    @classmethod
    def constant(cls, polygon: Any, velocity: ArrayLike = (0.0, 0.0)) -> MovingObstacle:
        """An obstacle with a constant velocity (m/s) from time 0."""
        return cls(as_polygon(polygon), np.zeros(1), np.zeros((1, 2)), _point(velocity, "velocity", None))

    @classmethod
    def from_waypoints(cls, polygon: Any, waypoints: ArrayLike, *, field: str = "waypoints", path: str | None = None):
        """From ``[[t, dx, dy], ...]`` (times strictly increasing, >= 0)."""
        try:
            w = np.asarray(waypoints, dtype=float)
        except (TypeError, ValueError):
            raise InputError("expected [[t, dx, dy], ...]", path=path, field=field) from None
        if w.ndim != 2 or w.shape[1] != 3 or len(w) < 1:
            raise InputError(f"expected [[t, dx, dy], ...], got shape {w.shape}", path=path, field=field)
        if not np.all(np.isfinite(w)):
            raise InputError("waypoints must be finite", path=path, field=field)
        if w[0, 0] < 0 or np.any(np.diff(w[:, 0]) <= 0):
            raise InputError("waypoint times must be >= 0 and strictly increasing", path=path, field=field)
        if w[0, 0] > 0:
            w = np.vstack([[0.0, w[0, 1], w[0, 2]], w])
        return cls(as_polygon(polygon, path=path), w[:, 0].copy(), w[:, 1:].copy(), np.zeros(2))

    @property
    def is_static(self) -> bool:
        return bool(np.all(self.offsets == self.offsets[0]) and np.all(self.final_velocity == 0))

    def piece_velocities(self) -> FloatArray:
        """(K, 2) velocity on piece k = [times[k], times[k+1]) (the last piece is unbounded)."""
        v = np.diff(self.offsets, axis=0) / np.diff(self.times)[:, None]
        return np.vstack([v, self.final_velocity[None, :]])

    def offset(self, t: ArrayLike) -> FloatArray:
        """Offset (..., 2) at times ``t`` (...,) seconds."""
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 1)
        vel = self.piece_velocities()
        dt = np.maximum(t - self.times[k], 0.0)
        return self.offsets[k] + vel[k] * dt[..., None]

    def polygon_at(self, t: float) -> FloatArray:
        """(K, 2) exterior vertices at time ``t`` (counter-clockwise)."""
        return np.asarray(self.polygon.exterior.coords, dtype=float)[:-1] + self.offset(t)

    def max_speed(self) -> float:
        return float(np.hypot(*self.piece_velocities().T).max())


@dataclass
class MovingProblem:
    """Earliest arrival for a disc robot among translating polygons (times in s, speeds in m/s).

    ``boundary``: the optional static outer boundary polygon (free space inside it).
    """

    obstacles: list[MovingObstacle]
    start: FloatArray
    goal: FloatArray
    speeds: tuple[float, ...] = (1.0,)
    allow_wait: bool = True
    robot_radius_m: float = 0.0
    source: str = ""
    boundary: Polygon | None = None

    @property
    def speed(self) -> float:
        """The robot's largest speed, m/s."""
        return max(self.speeds)


@dataclass
class PlanResult:
    """What a planner returns.

    ``path`` is (K, 2) metres (static) or (K, 3) ``[x, y, t]`` (moving; t in s);
    ``length`` metres; ``arrival_time`` s (moving only); ``expanded`` nodes
    taken off the open list; ``visibility_tests`` segment-vs-obstacles tests
    run (one per candidate segment); ``explored`` (E, 2, 2) segments the
    search found collision-free; ``reason`` says why no path was found.
    """

    found: bool
    algorithm: str
    path: FloatArray
    length: float
    expanded: int
    visibility_tests: int
    reason: str = ""
    arrival_time: float | None = None
    explored: FloatArray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    speeds: FloatArray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "found": self.found,
            "algorithm": self.algorithm,
            "path": self.path.tolist(),
            "length": self.length if self.found else None,
            "expanded": self.expanded,
            "visibility_tests": self.visibility_tests,
        }
        if self.arrival_time is not None or self.path.shape[-1] == 3:
            out["arrival_time"] = self.arrival_time
        if self.speeds is not None:
            out["leg_speeds"] = self.speeds.tolist()
        if not self.found:
            out["reason"] = self.reason
        out.update(self.extra)
        return out


def problem_from_dict(d: Any, *, path: str | None = None, source: str = "") -> StaticProblem | MovingProblem:
    """Parse the JSON schema of the module docstring; strict (unknown keys are errors)."""
    validate_json(d, "planning_problem", path)
    if not isinstance(d, dict):
        raise InputError("expected a JSON object at top level", path=path)
    # A speed key makes the problem a moving one, so the top level accepts the moving keys.
    check_keys(
        d,
        _MOVING_KEYS,
        path=path,
        belongs=dict.fromkeys(_OBSTACLE_KEYS, 'inside a moving obstacle object (obstacles[i]: {"vertices": ...})'),
    )
    obstacles = d.get("obstacles")
    if not isinstance(obstacles, list):
        raise InputError("expected a list of obstacles", path=path, field="obstacles")
    moving = any(isinstance(o, dict) for o in obstacles) or any(k in d for k in ("speed", "speeds", "allow_wait"))
    for key in ("start", "goal"):
        if key not in d:
            raise InputError("missing", path=path, field=key)
    start = _point(d["start"], "start", path)
    goal = _point(d["goal"], "goal", path)
    radius = _positive(d.get("robot_radius", 0.0), "robot_radius", path, allow_zero=True)
    src = source or (str(path) if path else "")
    boundary = (
        None
        if d.get("boundary") is None
        else as_polygon(_coords(d["boundary"], "boundary", path), field="boundary", path=path)
    )
    if not moving:
        polys = [
            as_polygon(_coords(o, f"obstacles[{i}]", path), field=f"obstacles[{i}]", path=path)
            for i, o in enumerate(obstacles)
        ]
        return StaticProblem(polys, start, goal, radius, src, boundary)
    movers = []
    for i, o in enumerate(obstacles):
        f = f"obstacles[{i}]"
        if not isinstance(o, dict):
            movers.append(MovingObstacle.constant(as_polygon(_coords(o, f, path), field=f, path=path)))
            continue
        check_keys(o, _OBSTACLE_KEYS, where=f, path=path, belongs=dict.fromkeys(_MOVING_KEYS, "at the top level"))
        if "vertices" not in o:
            raise InputError("missing", path=path, field=f"{f}.vertices")
        poly = as_polygon(_coords(o["vertices"], f"{f}.vertices", path), field=f"{f}.vertices", path=path)
        if "velocity" in o and "waypoints" in o:
            raise InputError("give either velocity or waypoints, not both", path=path, field=f)
        if "waypoints" in o:
            wp = _coords(o["waypoints"], f"{f}.waypoints", path)
            movers.append(MovingObstacle.from_waypoints(poly, wp, field=f"{f}.waypoints", path=path))
        else:
            vel = _point(o.get("velocity", [0.0, 0.0]), f"{f}.velocity", path)
            movers.append(MovingObstacle(poly, np.zeros(1), np.zeros((1, 2)), vel))
    if "speeds" in d:
        sp = d["speeds"]
        if not isinstance(sp, list) or not sp:
            raise InputError("expected a non-empty list of speeds", path=path, field="speeds")
        speeds = tuple(_positive(s, f"speeds[{k}]", path) for k, s in enumerate(sp))
        if "speed" in d:
            speeds = tuple(sorted(set(speeds) | {_positive(d["speed"], "speed", path)}))
    elif "speed" in d:
        speeds = (_positive(d["speed"], "speed", path),)
    else:
        raise InputError("a moving problem needs the robot's speed (m/s)", path=path, field="speed")
    wait = d.get("allow_wait", True)
    if not isinstance(wait, bool):
        raise InputError(f"expected true or false, got {wait!r}", path=path, field="allow_wait")
    return MovingProblem(movers, start, goal, speeds, wait, radius, src, boundary)


def load_problem(path: str | Path) -> StaticProblem | MovingProblem:
    """Read a problem from a JSON file (see the module docstring for the schema).

    Unreadable files (missing, a directory, binary bytes, a name too long) and invalid JSON are
    :class:`InputError` naming the file (and the line).
    """
    p = Path(path)
    d = load_json(p, what="planning problem")
    return problem_from_dict(d, path=str(p))


def obstacle_map(problem: StaticProblem, *, join: str = "mitre", quad_segs: int = 8) -> ObstacleMap:
    """Inflate the problem's obstacles by the robot radius, merge, index; check start and goal are free.

    With a boundary, its wall (:func:`~calgraph.planning.geometry.boundary_wall`) is inflated
    and merged with the obstacles. Raises :class:`InputError` (field ``start`` or ``goal``)
    when either lies outside the boundary or in the interior of an inflated obstacle or wall.
    """
    polys = list(problem.obstacles)
    r = problem.robot_radius_m
    if problem.boundary is not None:
        polys.extend(boundary_wall(problem.boundary, problem.obstacles, r))
    omap = ObstacleMap.from_polygons(
        inflate(polys, r, join=join, quad_segs=quad_segs), boundary=problem.boundary, radius_m=r
    )
    check_endpoints(omap, problem)
    return omap


def check_endpoints(omap: ObstacleMap, problem: StaticProblem | MovingProblem) -> None:
    """Raise :class:`InputError` (field ``start``/``goal``) for an endpoint outside the boundary or inside
    an obstacle of ``omap`` (the static, inflated map; for a moving problem only its boundary wall)."""
    for name, pt in (("start", problem.start), ("goal", problem.goal)):
        if omap.outside_boundary(pt):
            raise InputError(
                f"{pt.tolist()} lies outside the boundary polygon (free space is inside it)",
                path=problem.source or None,
                field=name,
            )
        if omap.inside(pt):
            wall = omap.wall()
            if wall is not None and strictly_inside(wall, float(pt[0]), float(pt[1]), omap.tol):
                what = f"within the robot radius {problem.robot_radius_m} m of the boundary"
                raise InputError(f"{pt.tolist()} lies {what}", path=problem.source or None, field=name)
            grown = f" (grown by the robot radius {problem.robot_radius_m} m)" if problem.robot_radius_m else ""
            raise InputError(f"{pt.tolist()} lies inside an obstacle{grown}", path=problem.source or None, field=name)
