"""E*GRAPH: earliest-arrival paths among translating polygons (Alexopoulos & Griffin 1992, sec. IV).

Model
-----
Obstacles are polygons translating along piecewise-linear offset paths
(:class:`~calgraph.planning.problem.MovingObstacle`; constant velocity is one unbounded
piece). The robot is a point (obstacles grown by the robot radius) that moves
along straight legs at one of m discrete speeds ``v_1..v_m`` (the paper's
extension of the single speed ``v``), and, if allowed, waits in place. Time
starts at 0 at the start point; the cost is the arrival time at the goal.

Candidate nodes: where the robot meets an obstacle vertex
---------------------------------------------------------
From a state (point ``w``, time ``t``), the robot leaving at once with speed
``v`` meets the obstacle vertex ``p(s) = p0 + D_j + u (s - T_j)`` (piece ``j``
of its path, velocity ``u``) at time ``t + tau`` when ``|p(t + tau) - w| = v tau``.
With ``d = p(t) - w`` (the vertex's position at departure relative to the
robot, the piece's line extended to ``t``) this is

    (|u|^2 - v^2) tau^2 + 2 (d . u) tau + |d|^2 = 0,

and the candidate is its smallest root ``tau > 0`` inside the piece's time
window. If ``|u| < v`` the product of the roots ``|d|^2 / (|u|^2 - v^2)`` is
<= 0: exactly one root is positive (the robot always catches the vertex). If
``|u| > v`` there are two positive roots or none (the vertex must be heading
at the robot, ``d . u < 0``, and the discriminant ``(d . u)^2 - (|u|^2 - v^2)
|d|^2`` non-negative); the smaller is the first meeting. If ``|u| = v`` the
equation is linear: ``tau = -|d|^2 / (2 d . u)`` when ``d . u < 0``. Roots are
computed in the cancellation-free form ``q = -(b + sign(b) sqrt(disc))``,
``tau = q / a`` and ``c / q``. Only convex corners of obstacles are
candidates (the robot wraps around them); for static obstacles the exact
tangency test of :mod:`calgraph.planning.vstar` prunes further.

The goal (at each speed) is always a candidate; with waiting allowed, so is
staying at ``w`` for each of ``wait_durations_s`` (a discretisation: waiting is
continuous in the paper; without it earliest arrival at intermediate nodes is
not always best for the goal).

Collision check of a leg by relative motion
-------------------------------------------
A leg from ``(w, t0)`` to ``(x, t1)`` is tested against obstacle ``i`` in the
obstacle's own frame: there the robot moves along ``w + r (s - t0) - o_i(s)``,
which is a straight segment on each interval where ``o_i`` is linear. Legs are
split at every waypoint time, and each relative segment gets the static test
of :func:`calgraph.planning.geometry.segments_blocked` (grazing allowed, interiors
refused). This is exact up to the geometric tolerance.

Search
------
A* on arrival time with the admissible, consistent heuristic
``|goal - x| / max(v_i)``. States are (point, time); arrivals at the same
point within ``time_resolution_s`` are merged (the earlier one is kept). For
static obstacles and one speed the result equals V*GRAPH's length / v. The robot
waits only at free places (the start, static vertices, earlier waits), not while
touching a moving vertex. With
moving obstacles the candidate graph is the paper's and the search is optimal
within it; it is not claimed optimal over all continuous motions, which is
why the benchmark compares it with a fine space-time grid.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon

from calgraph.estimation.errors import InputError
from calgraph.planning.geometry import (
    ObstacleMap,
    boundary_wall,
    coincident,
    convex_corners,
    default_tol,
    edges_of_groups,
    frame_vertices,
    inflate,
    ring_topology,
    rings_of,
    segments_blocked,
    strictly_inside,
    tangency,
)
from calgraph.planning.problem import MovingObstacle, MovingProblem, PlanResult, check_endpoints

__all__ = ["first_meeting", "MovingScene", "plan_moving"]

FloatArray = NDArray[np.float64]


def first_meeting(d: ArrayLike, u: ArrayLike, v: float | ArrayLike, lo: ArrayLike = 0.0, hi: ArrayLike = np.inf):
    """Smallest root ``tau`` in ``(max(lo, 0), hi)`` of ``(|u|^2 - v^2) tau^2 + 2 (d . u) tau + |d|^2 = 0``.

    Parameters
    ----------
    d
        (..., 2) target position at departure minus the robot's departure point, metres.
    u
        (..., 2) target velocity, m/s.
    v
        Robot speed(s), m/s (broadcast).
    lo, hi
        Time window, seconds after departure (broadcast).

    Returns
    -------
    (...,) tau in seconds, ``inf`` where the robot cannot meet the target in the window.
    """
    d = np.asarray(d, dtype=float)
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    a = (u * u).sum(-1) - v * v
    b = (d * u).sum(-1)
    c = (d * d).sum(-1)
    scale = np.maximum((u * u).sum(-1), v * v)
    lo = np.maximum(np.asarray(lo, dtype=float), 0.0)
    hi = np.asarray(hi, dtype=float)
    eps = 1e-12 * np.maximum(1.0, np.sqrt(c) / np.maximum(v, 1e-300))
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = b * b - a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        q = -(b + np.where(b >= 0, sq, -sq))
        quad = np.abs(a) > 1e-12 * scale
        r1 = np.where(quad, q / a, np.where(b < 0, -c / (2 * b), np.inf))
        r2 = np.where(quad & (q != 0), c / q, np.inf)
        bad = quad & (disc < 0)
    out = np.full(np.broadcast(a, lo, hi).shape, np.inf)
    for r in (r1, r2):
        r = np.where(np.isfinite(r), r, np.inf)
        ok = ~bad & (r > eps) & (r >= lo - eps) & (r < hi)
        out = np.where(ok & (r < out), r, out)
    return out


@dataclass
class MovingScene:
    """Precomputed arrays for a moving problem (obstacles already grown by the robot radius).

    Edge arrays are in each obstacle's own frame (offset zero); pieces are
    padded to ``(n_obstacles, K)`` with ``T = inf`` after the last.
    """

    obstacles: list[MovingObstacle]
    V: FloatArray  # (N, 2) vertices, obstacle frame
    nxt: NDArray[np.intp]
    prv: NDArray[np.intp]
    obs: NDArray[np.intp]  # (N,) obstacle of each vertex / edge
    convex: NDArray[np.bool_]
    edge_ptr: NDArray[np.intp]  # (n_obs + 1,) edges of obstacle i: edge_ptr[i]:edge_ptr[i+1]
    lo: FloatArray  # (n_obs, 2) bounding box, obstacle frame
    hi: FloatArray
    T: FloatArray  # (n_obs, K) piece start times
    D: FloatArray  # (n_obs, K, 2) offsets at piece starts
    U: FloatArray  # (n_obs, K, 2) piece velocities
    breaks: FloatArray  # sorted unique waypoint times > 0
    static: NDArray[np.bool_]  # (n_obs,)
    tol: float

    @classmethod
    def build(cls, obstacles: Sequence[MovingObstacle], tol: float | None = None) -> MovingScene:
        rings, owner = [], []
        for i, o in enumerate(obstacles):
            for r in rings_of([o.polygon]):
                rings.append(r)
                owner.append(i)
        n = len(obstacles)
        V, nxt, prv, rid = ring_topology(rings)
        obs = np.asarray(owner)[rid] if rings else np.zeros(0, dtype=np.intp)
        edge_ptr = np.searchsorted(obs, np.arange(n + 1)).astype(np.intp)
        convex = convex_corners(V, nxt, prv)
        K = max([len(o.times) for o in obstacles], default=1)
        T = np.full((n, K), np.inf)
        D = np.zeros((n, K, 2))
        U = np.zeros((n, K, 2))
        lo = np.zeros((n, 2))
        hi = np.zeros((n, 2))
        for i, o in enumerate(obstacles):
            k = len(o.times)
            T[i, :k] = o.times
            D[i, :k] = o.offsets
            U[i, :k] = o.piece_velocities()
            D[i, k:] = o.offsets[-1]
            b = o.polygon.bounds
            lo[i] = b[:2]
            hi[i] = b[2:]
        finite = T[np.isfinite(T)]
        breaks = np.unique(finite[finite > 0])
        static = np.array([o.is_static for o in obstacles], dtype=bool)
        if tol is None:
            tol = default_tol(V)
        return cls(
            list(obstacles), V, nxt, prv, obs.astype(np.intp), convex, edge_ptr, lo, hi, T, D, U, breaks, static, tol
        )

    def offsets_at(self, s: ArrayLike) -> FloatArray:
        """(S, n_obs, 2) obstacle offsets at times ``s`` (S,)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        k = np.maximum((self.T[None, :, :] <= s[:, None, None]).sum(-1) - 1, 0)  # (S, n)
        i = np.arange(self.T.shape[0])[None, :]
        Tk = np.where(np.isfinite(self.T[i, k]), self.T[i, k], 0.0)
        dt = np.maximum(s[:, None] - Tk, 0.0)
        return self.D[i, k] + self.U[i, k] * dt[..., None]

    def legs_blocked(self, W: FloatArray, t0: FloatArray, X: FloatArray, t1: FloatArray) -> NDArray[np.bool_]:
        """(M,) True where the straight leg ``(W, t0) -> (X, t1)`` enters a moving obstacle's interior.

        ``W``, ``X`` (M, 2) metres, ``t0 < t1`` (M,) seconds; the robot moves at constant velocity.
        """
        M = len(W)
        out = np.zeros(M, dtype=bool)
        n = len(self.obstacles)
        if M == 0 or n == 0:
            return out
        # split legs at waypoint times: sample times per leg
        inner = (self.breaks[None, :] > t0[:, None]) & (self.breaks[None, :] < t1[:, None])
        leg_of, bidx = np.nonzero(inner)
        times = np.concatenate([t0, t1, self.breaks[bidx]])
        legs = np.concatenate([np.arange(M), np.arange(M), leg_of])
        order = np.lexsort((times, legs))
        times, legs = times[order], legs[order]
        r = (X - W) / (t1 - t0)[:, None]
        robot = W[legs] + r[legs] * (times - t0[legs])[:, None]
        rel = robot[:, None, :] - self.offsets_at(times)  # (S, n, 2)
        same = legs[1:] == legs[:-1]
        P = rel[:-1][same]  # (n_sub, n, 2)
        Q = rel[1:][same]
        sub_leg = legs[:-1][same]
        # bounding-box filter per (sub-segment, obstacle)
        lo = np.minimum(P, Q)
        hi = np.maximum(P, Q)
        hit = np.all(lo <= self.hi[None] + self.tol, axis=-1) & np.all(hi >= self.lo[None] - self.tol, axis=-1)
        si, oi = np.nonzero(hit)
        if len(si) == 0:
            return out
        counts, e = edges_of_groups(self.edge_ptr, oi)
        rep_s = np.repeat(si, counts)
        rep_o = np.repeat(oi, counts)
        Pe = P[rep_s, rep_o]
        Qe = Q[rep_s, rep_o]
        blocked = segments_blocked(Pe, Qe, self.V[e], self.V[self.nxt[e]], self.V[self.prv[e]], self.tol)
        out[np.unique(sub_leg[rep_s[blocked]])] = True
        return out

    def inside_at(self, point: ArrayLike, t: float) -> list[int]:
        """Obstacles whose interior holds ``point`` (2,) at time ``t``."""
        p = np.asarray(point, dtype=float)
        off = self.offsets_at([t])[0]
        out = []
        for i, o in enumerate(self.obstacles):
            x, y = p - off[i]
            if strictly_inside(o.polygon, x, y, self.tol):
                out.append(i)
        return out

    def meetings(self, w: FloatArray, t: float, speeds: FloatArray) -> tuple[NDArray[np.intp], FloatArray, FloatArray]:
        """Earliest meetings with every convex vertex at every speed: (vertex idx, tau, speed), finite only."""
        cv = np.flatnonzero(self.convex)
        o = self.obs[cv]
        best = np.full((len(cv), len(speeds)), np.inf)
        for j in range(self.T.shape[1]):
            Tj = self.T[o, j]
            Tn = self.T[o, j + 1] if j + 1 < self.T.shape[1] else np.full(len(cv), np.inf)
            valid = np.isfinite(Tj) & (Tn > t) & ~np.isfinite(best).all(axis=1)
            if not valid.any():
                continue
            vi = np.flatnonzero(valid)
            oj = o[vi]
            d = self.V[cv[vi]] + self.D[oj, j] + self.U[oj, j] * (t - Tj[vi])[:, None] - w
            u = self.U[oj, j]
            tau = first_meeting(
                d[:, None, :], u[:, None, :], speeds[None, :], (Tj[vi] - t)[:, None], (Tn[vi] - t)[:, None]
            )
            cur = best[vi]
            best[vi] = np.where(np.isfinite(cur), cur, tau)
        vi, si = np.nonzero(np.isfinite(best))
        return cv[vi], best[vi, si], speeds[si]

    def tangent_static(self, w: FloatArray, idx: NDArray[np.intp]) -> NDArray[np.bool_]:
        """Tangency (:func:`~calgraph.planning.geometry.tangency`) at static obstacles' vertices, True at moving."""
        v = self.V[idx] + self.D[self.obs[idx], 0]
        a = self.V[self.nxt[idx]] - self.V[idx]
        b = self.V[self.prv[idx]] - self.V[idx]
        ok = tangency(v - w, a, b, self.tol)
        return ok | ~self.static[self.obs[idx]]


def plan_moving(
    problem: MovingProblem,
    *,
    wait_durations_s: Sequence[float] | None = None,
    time_resolution_s: float = 0.1,
    max_expansions: int = 20000,
    horizon_s: float | None = None,
    join: str = "mitre",
    wait_at_vertices: bool = False,
) -> PlanResult:
    """E*GRAPH: earliest arrival at ``problem.goal`` among moving obstacles; path rows are ``[x, y, t]``.

    The boundary's wall is a static obstacle. Paths have no two equal rows; a start on the goal
    gives the one-row path.

    Parameters
    ----------
    wait_durations_s
        Waiting options at each state when ``problem.allow_wait`` (default
        ``[0.5, 1, 2, 4] x (straight-line time to the goal) / 20``).
    time_resolution_s
        Arrivals at one place (or at one moving vertex) closer in time than
        this are merged, the earlier kept (an approximation that bounds the
        number of states; ignored when every obstacle is static, where it is
        exact to merge all arrivals at a place).
    wait_at_vertices
        Also offer waiting at nodes that touch a moving vertex (off by
        default: rarely feasible, and it multiplies the states).
    max_expansions
        Search budget; exceeding it returns ``found=False`` with the reason.
    horizon_s
        Latest arrival considered (default 20 x straight-line time + 60 s).

    Raises
    ------
    InputError
        For a non-positive speed, a start or goal outside ``problem.boundary`` (or within the
        robot radius of it), or a start inside an obstacle at time 0 (or a goal inside a static
        obstacle).
    """
    speeds = np.array(sorted(set(problem.speeds)), dtype=float)
    if len(speeds) == 0 or not np.all(np.isfinite(speeds)) or np.any(speeds <= 0):
        raise InputError(f"robot speeds must be finite and > 0, got {list(problem.speeds)}", field="speed")
    for name, pt in (("start", problem.start), ("goal", problem.goal)):
        if pt.shape != (2,) or not np.all(np.isfinite(pt)):
            raise InputError(f"expected a finite [x, y], got {pt}", field=name)
    grown = []
    for o in problem.obstacles:
        polys = inflate([o.polygon], problem.robot_radius_m, join=join)
        poly: Polygon = polys[0]
        grown.append(MovingObstacle(poly, o.times, o.offsets, o.final_velocity))
    if problem.boundary is not None:
        # the boundary's wall is one more (static) obstacle, shrinking the room by the radius
        r = problem.robot_radius_m
        wall = boundary_wall(problem.boundary, [o.polygon for o in problem.obstacles], r)
        wall_map = ObstacleMap.from_polygons(inflate(wall, r, join=join), boundary=problem.boundary, radius_m=r)
        check_endpoints(wall_map, problem)
        grown.extend(MovingObstacle.constant(p) for p in wall_map.polygons)
    scene = MovingScene.build(grown)
    if problem.boundary is not None:  # the wall's frame corners are unreachable from inside: no candidates
        on_wall = scene.obs >= len(problem.obstacles)
        scene.convex &= ~(on_wall & frame_vertices(scene.V, problem.boundary, problem.robot_radius_m))
    src = problem.source or None
    if np.hypot(*(problem.goal - problem.start)) <= scene.tol:  # already there: the one-row path
        here = np.array([[*problem.start, 0.0]])
        return PlanResult(True, "estar", here, 0.0, 0, 0, arrival_time=0.0, speeds=np.zeros(0))
    inside = scene.inside_at(problem.start, 0.0)
    if inside:
        raise InputError(f"start lies inside obstacle(s) {inside} at time 0", path=src, field="start")
    static_goal = [i for i in scene.inside_at(problem.goal, 0.0) if scene.static[i]]
    if static_goal:
        raise InputError(f"goal lies inside static obstacle(s) {static_goal}", path=src, field="goal")
    vmax = float(speeds.max())
    start, goal = problem.start.astype(float), problem.goal.astype(float)
    direct_t = float(np.hypot(*(goal - start))) / vmax
    if horizon_s is None:
        horizon_s = 20.0 * direct_t + 60.0
    # after the last waypoint every obstacle moves at its final velocity; one that then stands
    # still on the goal closes it for good
    t_last = float(scene.breaks.max()) if len(scene.breaks) else 0.0
    goal_closed_by = [i for i in scene.inside_at(problem.goal, t_last) if not np.any(scene.obstacles[i].final_velocity)]
    if goal_closed_by:
        horizon_s = min(horizon_s, t_last)
    waits = np.zeros(0)
    if problem.allow_wait:
        base = max(direct_t / 20.0, 0.05)
        waits = np.asarray(wait_durations_s if wait_durations_s is not None else base * np.array([0.5, 1, 2, 4]))
        if np.any(~np.isfinite(waits)) or np.any(waits <= 0):
            raise InputError("wait durations must be finite and > 0", field="wait_durations_s")
    qx = max(scene.tol, 1e-9)

    xs: list[FloatArray] = [start]
    ts: list[float] = [0.0]
    par: list[int] = [-1]
    spd: list[float] = [0.0]
    is_goal: list[bool] = [False]
    tag: list[int] = [-1]  # moving-obstacle vertex the node touches, -1 for a free place
    best: dict[tuple[int, int, int, int], float] = {}

    # Among static obstacles an earlier arrival at a point dominates a later one (the same
    # continuation, shifted earlier, stays free), so states are keyed by place only.
    all_static = bool(np.all(scene.static))

    def key(p: FloatArray, t: float, vid: int) -> tuple[int, int, int, int]:
        bucket = 0 if all_static else round(t / time_resolution_s)
        if vid >= 0:  # on a moving vertex: identified by the vertex and the time
            return (vid, 0, 0, bucket)
        return (-1, round(p[0] / qx), round(p[1] / qx), bucket)

    heap: list[tuple[float, float, int]] = [(direct_t, 0.0, 0)]
    closed: set[tuple[int, int, int, int]] = set()
    expanded = 0
    tests = 0
    pruned_horizon = 0
    explored: list[tuple[int, int]] = []
    found = -1
    while heap:
        _, t, nid = heapq.heappop(heap)
        k = key(xs[nid], t, tag[nid])
        if k in closed:
            continue
        closed.add(k)
        if is_goal[nid]:
            found = nid
            break
        expanded += 1
        if expanded > max_expansions:
            break
        w = xs[nid]
        vidx, tau, vsp = scene.meetings(w, t, speeds)
        keep = scene.tangent_static(w, vidx) if len(vidx) else np.zeros(0, dtype=bool)
        vidx, tau, vsp = vidx[keep], tau[keep], vsp[keep]
        t_arr = t + tau
        X = (
            scene.V[vidx] + scene.offsets_at(t_arr)[np.arange(len(vidx)), scene.obs[vidx]]
            if len(vidx)
            else np.zeros((0, 2))
        )
        # a vertex met on the goal is the goal (reached by the same leg): the goal node stands
        # for it, so no path ends in a repeated point
        away = ~coincident(X, goal, scene.tol)
        vidx, tau, vsp, t_arr, X = vidx[away], tau[away], vsp[away], t_arr[away], X[away]
        dg = float(np.hypot(*(goal - w)))
        # goal at each speed, then waits (at free places only: a robot touching a moving
        # obstacle's vertex is pushed by it)
        wt = waits if (tag[nid] < 0 or wait_at_vertices) else waits[:0]
        vtag = np.where(scene.static[scene.obs[vidx]], -1, vidx)
        Xs = [X, np.repeat(goal[None], len(speeds), 0), np.repeat(w[None], len(wt), 0)]
        Ts = [t_arr, t + dg / speeds if dg > 0 else np.full(len(speeds), t + 1e-12), t + wt]
        Vs = [vsp, speeds, np.zeros(len(wt))]
        G = [np.zeros(len(vidx), bool), np.ones(len(speeds), bool), np.zeros(len(wt), bool)]
        Tg = [vtag, np.full(len(speeds), -1), np.full(len(wt), -1)]
        Xa, Ta, Va, Ga = np.vstack(Xs), np.concatenate(Ts), np.concatenate(Vs), np.concatenate(G)
        Tga = np.concatenate(Tg).astype(int)
        if dg == 0:  # already at the goal: arrive now
            Xa, Ta, Va, Ga, Tga = goal[None], np.array([t + 1e-12]), np.array([0.0]), np.array([True]), np.array([-1])
        ok = Ta <= horizon_s
        pruned_horizon += int((~ok).sum())
        cand = []
        for j in np.flatnonzero(ok):
            kj = key(Xa[j], float(Ta[j]), int(Tga[j]))
            if kj in closed or best.get(kj, np.inf) <= Ta[j]:
                continue
            cand.append(j)
        if not cand:
            continue
        c = np.asarray(cand)
        Wc = np.repeat(w[None], len(c), 0)
        tests += len(c)
        free = ~scene.legs_blocked(Wc, np.full(len(c), t), Xa[c], Ta[c])
        for j in c[free]:
            xj = Xa[j]
            tj = float(Ta[j])
            best[key(xj, tj, int(Tga[j]))] = tj
            tag.append(int(Tga[j]))
            xs.append(xj)
            ts.append(tj)
            par.append(nid)
            spd.append(float(Va[j]))
            is_goal.append(bool(Ga[j]))
            explored.append((nid, len(xs) - 1))
            h = float(np.hypot(*(goal - xj))) / vmax
            heapq.heappush(heap, (tj + h, tj, len(xs) - 1))
    ex = np.array([[xs[a], xs[b]] for a, b in explored]).reshape(-1, 2, 2)
    if found < 0:
        fast = [i for i, o in enumerate(scene.obstacles) if o.max_speed() > vmax]
        if expanded > max_expansions:
            reason = f"search budget of {max_expansions} expansions exhausted before reaching the goal"
        elif pruned_horizon:
            reason = f"no collision-free route arrives before the horizon of {horizon_s:.1f} s"
        else:
            reason = f"no collision-free motion remains after {expanded} states: the goal is unreachable"
        if goal_closed_by:
            reason += f"; obstacle(s) {goal_closed_by} stand on the goal from t = {t_last:.2f} s on"
        if fast:
            reason += f"; obstacles {fast} are faster than the robot ({vmax} m/s) and can run it down"
        return PlanResult(False, "estar", np.zeros((0, 3)), math.inf, expanded, tests, reason=reason, explored=ex)
    chain = [found]
    while par[chain[-1]] >= 0:
        chain.append(par[chain[-1]])
    chain = chain[::-1]
    path = np.array([[*xs[i], ts[i]] for i in chain])
    leg_speed = np.array([spd[i] for i in chain[1:]])
    # merge consecutive waits into one
    same = np.all(path[1:, :2] == path[:-1, :2], axis=1)
    drop = np.zeros(len(path), dtype=bool)
    drop[1:-1] = same[:-1] & same[1:]
    path = path[~drop]
    leg_speed = leg_speed[~drop[1:]]
    length = float(np.hypot(*np.diff(path[:, :2], axis=0).T).sum())
    return PlanResult(
        True,
        "estar",
        path,
        length,
        expanded,
        tests,
        arrival_time=float(path[-1, 2]),
        explored=ex,
        speeds=leg_speed,
    )
