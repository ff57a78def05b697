"""The outer boundary polygon (a room's walls) and repeated path points, against GEOS-built references.

References are independent of :mod:`calgraph.planning.geometry`: the free space is built with
shapely alone (the room eroded by the robot radius minus the grown holes), visibility is shapely's
``covers`` of each segment, and shortest paths come from scipy's Dijkstra on that dense graph.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.polygon import orient

from calgraph.datasets.planning_synth import random_map, random_queries, random_room
from calgraph.estimation.errors import InputError
from calgraph.planning import MovingObstacle, MovingProblem, StaticProblem, plan_moving, plan_static
from calgraph.planning.problem import load_problem, obstacle_map, problem_from_dict
from calgraph.planning.verify import moving_path_collisions
from calgraph.planning.vgraph import VisibilityGraph
from calgraph.planning.vstar import VStarPlanner

EXAMPLES = Path(__file__).resolve().parents[2] / "datasets" / "examples"
L_ROOM = [[0, 0], [10, 0], [10, 4], [4, 4], [4, 10], [0, 10]]
STATIC = ("vstar", "vgraph", "astar")


def _free_space(d: dict, r: float):
    """The free space by GEOS alone: the room eroded by ``r`` minus the holes grown by ``r`` (mitre joins)."""
    room = Polygon(d["boundary"]).buffer(-r, join_style="mitre", mitre_limit=5.0) if r else Polygon(d["boundary"])
    holes = [Polygon(o).buffer(r, join_style="mitre", mitre_limit=5.0) if r else Polygon(o) for o in d["obstacles"]]
    return room.difference(shapely.unary_union(holes)) if holes else room


def _dense_shortest(free, s, g) -> float:
    """Dijkstra (scipy) on the visibility graph of every vertex of ``free``, visibility by ``covers``."""
    geoms = list(free.geoms) if hasattr(free, "geoms") else [free]
    rings = [np.asarray(r.coords)[:-1] for p in geoms for r in [p.exterior, *p.interiors]]
    pts = np.vstack([np.asarray(s, float)[None], np.asarray(g, float)[None], *rings])
    shapely.prepare(free)
    n = len(pts)
    W = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            if free.covers(LineString([pts[i], pts[j]])):
                W[i, j] = W[j, i] = max(float(np.hypot(*(pts[i] - pts[j]))), 1e-300)
    return float(dijkstra(W, indices=0)[1])


def _room_queries(free, n: int, seed: int) -> list[tuple[list[float], list[float]]]:
    rng = np.random.default_rng([seed, 77])
    lo, hi = np.asarray(free.bounds[:2]), np.asarray(free.bounds[2:])
    out: list[tuple[list[float], list[float]]] = []
    while len(out) < n:
        a, b = rng.uniform(lo, hi, size=(2, 2))
        if free.buffer(-0.05).contains(Point(a)) and free.buffer(-0.05).contains(Point(b)):
            if np.hypot(*(a - b)) > 0.3 * float(np.max(hi - lo)):
                out.append((a.tolist(), b.tolist()))
    return out


def _no_repeats(path: np.ndarray) -> bool:
    return bool(np.all(np.any(np.diff(path, axis=0) != 0, axis=1)))


def _inside(free, path: np.ndarray, tol: float = 1e-7) -> bool:
    grown = free.buffer(tol)
    return all(grown.covers(LineString(path[k : k + 2, :2])) for k in range(len(path) - 1))


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("radius", [0.0, 0.2])
def test_room_paths_equal_dense_geos_dijkstra(seed: int, radius: float) -> None:
    d = random_room(5, seed, robot_radius_m=radius, gap_m=2 * radius + 0.2)
    prob = problem_from_dict(d)
    free = _free_space(d, radius)
    omap = obstacle_map(prob)
    vg = VisibilityGraph.build(omap)
    planners = [VStarPlanner(omap, cache=False), VStarPlanner(omap, lazy=False, cache=False), VStarPlanner(omap)]
    for s, g in [(d["start"], d["goal"]), *_room_queries(free, 3, seed)]:
        ref = _dense_shortest(free, s, g)
        assert math.isfinite(ref)
        results = [vg.plan(s, g), vg.plan(s, g, astar=True), *(p.plan(s, g) for p in planners)]
        for r in results:
            assert r.found
            assert r.length == pytest.approx(ref, rel=1e-9)
            assert _no_repeats(r.path)
            assert _inside(free, r.path)
    for algo in STATIC:
        r = plan_static(prob, algorithm=algo)
        assert r.length == pytest.approx(_dense_shortest(free, d["start"], d["goal"]), rel=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_room_with_holes_merged_into_the_wall(seed: int) -> None:
    # holes 0.3 m from the walls and a 0.4 m robot: grown holes merge with the shrunk walls
    d = random_room(6, seed, robot_radius_m=0.4, gap_m=0.3)
    prob = problem_from_dict(d)
    free = _free_space(d, 0.4)
    ref = _dense_shortest(free, d["start"], d["goal"])
    for algo in STATIC:
        r = plan_static(prob, algorithm=algo)
        if math.isfinite(ref):
            assert r.found and r.length == pytest.approx(ref, rel=1e-7)
            assert _no_repeats(r.path) and _inside(free, r.path)
        else:
            assert not r.found


def test_l_shaped_room_closed_form() -> None:
    # the straight line (8, 2) -> (2, 8) crosses (5, 5), outside the room
    assert not Polygon(L_ROOM).covers(LineString([(8, 2), (2, 8)]))
    for radius, corner in [(0.0, (4.0, 4.0)), (0.5, (3.5, 3.5))]:
        prob = StaticProblem.make([], [8, 2], [2, 8], radius, boundary=L_ROOM)
        want = 2 * math.hypot(8 - corner[0], corner[1] - 2)
        for algo in STATIC:
            r = plan_static(prob, algorithm=algo)
            assert r.found and r.length == pytest.approx(want, rel=1e-12)
            np.testing.assert_allclose(r.path, [[8, 2], corner, [2, 8]], atol=1e-12)
        moving = MovingProblem([], prob.start, prob.goal, (2.0,), True, radius, "", prob.boundary)
        e = plan_moving(moving)
        assert e.found and e.arrival_time == pytest.approx(want / 2.0, rel=1e-9)
        np.testing.assert_allclose(e.path[:, :2], [[8, 2], corner, [2, 8]], atol=1e-9)
    # without the boundary the line is free
    assert plan_static(StaticProblem.make([], [8, 2], [2, 8])).length == pytest.approx(6 * math.sqrt(2))


def test_reflex_boundary_vertices_are_the_bend_nodes() -> None:
    d = random_room(0, 3)
    room = orient(Polygon(d["boundary"]), sign=1.0)
    B = np.asarray(room.exterior.coords)[:-1]
    e, g = np.roll(B, -1, 0) - B, np.roll(B, 1, 0) - B
    reflex = B[(e[:, 0] * g[:, 1] - e[:, 1] * g[:, 0]) < 0]  # interior angle above 180 degrees (CCW room)
    assert 0 < len(reflex) < len(B)
    omap = obstacle_map(problem_from_dict(d))
    bend = omap.V[VStarPlanner(omap)._bend]
    assert sorted(map(tuple, bend.round(9))) == sorted(map(tuple, reflex.round(9)))
    assert omap.frame.sum() == 4 and not np.any(omap.convex[VStarPlanner(omap)._bend] == 0)


def test_endpoint_outside_the_boundary_names_the_field(tmp_path: Path) -> None:
    d = {"boundary": L_ROOM, "obstacles": [], "start": [8, 2], "goal": [2, 8], "robot_radius": 0.5}
    for key, pt, words in [
        ("start", [7, 7], "outside the boundary"),
        ("goal", [20, 1], "outside the boundary"),
        ("goal", [2, 9.8], "within the robot radius 0.5 m of the boundary"),
    ]:
        bad = {**d, key: pt}
        f = tmp_path / f"{key}.json"
        f.write_text(json.dumps(bad))
        for run in (lambda p: plan_static(p), lambda p: plan_moving(_moving_of(p))):
            with pytest.raises(InputError) as exc:
                run(load_problem(f))
            assert exc.value.field == key and words in str(exc.value) and exc.value.path == str(f)
    with pytest.raises(InputError) as exc:
        problem_from_dict({**d, "boundary": [[0, 0], [1, 1], [2, 2]]})
    assert exc.value.field == "boundary"
    with pytest.raises(InputError) as exc:
        StaticProblem.make([], [1, 1], [2, 2], boundary=[[0, 0], [4, 4], [4, 0], [0, 4]])
    assert exc.value.field == "boundary" and "not simple" in str(exc.value)


def _moving_of(p: StaticProblem) -> MovingProblem:
    obs = [MovingObstacle.constant(o) for o in p.obstacles]
    return MovingProblem(obs, p.start, p.goal, (1.0,), True, p.robot_radius_m, p.source, p.boundary)


def test_estar_in_a_room_with_a_moving_obstacle() -> None:
    # a block patrols the L-room's lower corridor, crossing the robot's way to the inner corner
    block = [[5.0, 0.2], [6.0, 0.2], [6.0, 1.2], [5.0, 1.2]]
    mover = MovingObstacle.from_waypoints(block, [[0, 0, 0], [2, 0, 2.5], [4, 0, 0], [6, 0, 2.5]])
    room = Polygon(L_ROOM)
    prob = MovingProblem([mover], np.array([8.0, 2.0]), np.array([2.0, 8.0]), (1.0,), True, 0.25, "", room)
    r = plan_moving(prob)
    assert r.found and _no_repeats(r.path)
    lower = 2 * math.hypot(8 - 3.75, 3.75 - 2)  # the room's shortest path around the shrunk corner
    assert r.arrival_time >= lower / 1.0 - 1e-9
    free = _free_space({"boundary": L_ROOM, "obstacles": []}, 0.25)
    assert _inside(free, r.path)
    grown_block = Polygon(block).buffer(0.25, join_style="mitre")
    grown = [MovingObstacle(grown_block, mover.times, mover.offsets, mover.final_velocity)]
    assert moving_path_collisions(grown, r.path, dt_s=1e-3) == []
    # without the block the room's shortest path at 1 m/s
    alone = plan_moving(MovingProblem([], prob.start, prob.goal, (1.0,), True, 0.25, "", room))
    assert alone.arrival_time == pytest.approx(lower, rel=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_no_repeated_points_when_endpoints_are_obstacle_vertices(seed: int) -> None:
    d = random_map(8, seed, extent_m=20.0, nonconvex_fraction=0.5)
    verts = [v for o in d["obstacles"] for v in o]
    rng = np.random.default_rng(seed)
    for k in range(4):
        a, b = rng.choice(len(verts), 2, replace=False)
        s, g = verts[a], verts[b]
        if k == 3:  # a vertex to a free point and back
            g = random_queries(d, 1, seed)[0][0]
        prob = problem_from_dict({**d, "start": s, "goal": g})
        lengths = []
        for algo in STATIC:
            r = plan_static(prob, algorithm=algo)
            assert r.found and _no_repeats(r.path), (algo, r.path)
            lengths.append(r.length)
        omap = obstacle_map(prob)
        for planner in (VStarPlanner(omap, lazy=False, cache=False), VStarPlanner(omap, lazy=False)):
            r = planner.plan(s, g)
            assert _no_repeats(r.path)
            lengths.append(r.length)
        e = plan_moving(_moving_of(prob))
        assert e.found and _no_repeats(e.path)
        lengths.append(e.arrival_time)
        assert lengths == pytest.approx([lengths[1]] * len(lengths), rel=1e-9)


def test_start_on_goal_is_the_one_point_path() -> None:
    prob = StaticProblem.make([[[1, 1], [2, 1], [2, 2], [1, 2]]], [2, 2], [2, 2])
    for algo in STATIC:
        r = plan_static(prob, algorithm=algo)
        assert r.found and r.length == 0.0 and r.path.tolist() == [[2.0, 2.0]]
    e = plan_moving(_moving_of(prob))
    assert e.found and e.arrival_time == 0.0 and e.path.tolist() == [[2.0, 2.0, 0.0]]


def test_shipped_room_example_plans_inside_its_boundary() -> None:
    prob = load_problem(EXAMPLES / "plan_room.json")
    assert isinstance(prob, StaticProblem) and prob.boundary is not None
    d = json.loads((EXAMPLES / "plan_room.json").read_text())
    free = _free_space(d, prob.robot_radius_m)
    ref = _dense_shortest(free, d["start"], d["goal"])
    for algo in STATIC:
        r = plan_static(prob, algorithm=algo)
        assert r.length == pytest.approx(ref, rel=1e-9) and _inside(free, r.path) and _no_repeats(r.path)
    # the boundary changes the answer: without it the path is shorter
    assert plan_static(StaticProblem(prob.obstacles, prob.start, prob.goal, prob.robot_radius_m)).length < ref - 0.1


def test_room_example_on_the_command_line_and_in_the_recording(cli, tmp_path: Path) -> None:
    from calgraph.estimation.state.rerun_sink import read_entity_rows

    lengths = {}
    for algo in (*STATIC, "estar"):
        rrd = tmp_path / f"{algo}.rrd"
        run = cli("plan", "--input", str(EXAMPLES / "plan_room.json"), "--algorithm", algo, "--out", str(rrd), "--json")
        assert run.code == 0, run.stderr
        assert run.json["found"] and _no_repeats(np.asarray(run.json["path"]))
        lengths[algo] = run.json["length"]
        rows = read_entity_rows(rrd)
        assert any(k.strip("/") == "planning/boundary" for k in rows), sorted(rows)
    assert lengths == pytest.approx(dict.fromkeys(lengths, lengths["vgraph"]), rel=1e-9)


def test_boundary_with_holes_in_the_api_is_a_room_with_those_holes() -> None:
    # a shapely boundary with a hole plans like the simple boundary with the hole as an obstacle
    hole = [[4, 4], [6, 4], [6, 6], [4, 6]]
    outer = [[0, 0], [10, 0], [10, 10], [0, 10]]
    a = StaticProblem.make([], [1, 1], [9, 9], 0.3, boundary=Polygon(outer, [hole]))
    b = StaticProblem.make([hole], [1, 1], [9, 9], 0.3, boundary=outer)
    free = _free_space({"boundary": outer, "obstacles": [hole]}, 0.3)
    ref = _dense_shortest(free, [1, 1], [9, 9])
    assert ref > math.hypot(8, 8) + 0.1
    for algo in STATIC:
        ra, rb = plan_static(a, algorithm=algo), plan_static(b, algorithm=algo)
        assert ra.length == pytest.approx(ref, rel=1e-9) and rb.length == pytest.approx(ref, rel=1e-9)
    e = plan_moving(_moving_of(a))
    assert e.arrival_time == pytest.approx(ref, rel=1e-9)
