"""V*GRAPH against the full visibility graph, brute force, hand-computed grazing paths, and the paper's readings."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

from calgraph.datasets.planning_synth import random_map, random_queries
from calgraph.estimation.errors import InputError
from calgraph.planning.geometry import ObstacleMap, as_polygon, inflate
from calgraph.planning.problem import StaticProblem, obstacle_map, problem_from_dict
from calgraph.planning.verify import static_path_collisions
from calgraph.planning.vgraph import VisibilityGraph
from calgraph.planning.vstar import VStarPlanner, plan_static


@pytest.mark.parametrize("nonconvex", [0.0, 1.0])
@pytest.mark.parametrize("seed", [0, 1])
def test_vstar_equals_dijkstra_on_random_maps(nonconvex, seed):
    d = random_map(25, seed, extent_m=50.0, nonconvex_fraction=nonconvex)
    d["robot_radius"] = 0.2
    prob = problem_from_dict(d)
    omap = obstacle_map(prob)
    vg = VisibilityGraph.build(omap)
    planners = [VStarPlanner(omap, cache=False), VStarPlanner(omap, lazy=False, cache=False), VStarPlanner(omap)]
    grown = inflate(prob.obstacles, 0.2)
    for s, g in random_queries(d, 8, seed + 10, margin_m=0.25):
        ref = vg.plan(s, g)
        assert ref.found
        astar = vg.plan(s, g, astar=True)
        assert astar.length == pytest.approx(ref.length, rel=1e-9)
        assert astar.expanded <= ref.expanded
        for p in planners:
            r = p.plan(s, g)
            assert r.found
            assert r.length == pytest.approx(ref.length, rel=1e-9)
            assert static_path_collisions(grown, r.path) == []
            assert np.allclose(r.path[0], s) and np.allclose(r.path[-1], g)
            assert np.hypot(*np.diff(r.path, axis=0).T).sum() == pytest.approx(r.length, rel=1e-12)


def _brute_force(polys, s, g):
    """Exhaustive branch-and-bound over simple vertex sequences; visibility by GEOS, not by planning.geometry."""
    union = shapely.unary_union(polys)
    V = np.vstack([np.asarray(p.exterior.coords)[:-1] for p in polys])
    pts = np.vstack([s, V, g])
    n = len(pts)
    vis = np.zeros((n, n), dtype=bool)
    for i in range(n):
        for j in range(i + 1, n):
            ok = not LineString([pts[i], pts[j]]).relate_pattern(union, "T********")
            vis[i, j] = vis[j, i] = ok
    D = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))
    best = [math.inf]
    used = np.zeros(n, dtype=bool)

    def dfs(u, length):
        if length + D[u, n - 1] >= best[0]:
            return
        if vis[u, n - 1]:
            best[0] = length + D[u, n - 1]
            return
        used[u] = True
        for x in np.flatnonzero(vis[u] & ~used)[:]:
            if x != n - 1:
                dfs(x, length + D[u, x])
        used[u] = False

    dfs(0, 0.0)
    return best[0]


@pytest.mark.parametrize("seed", range(4))
def test_vstar_equals_brute_force_on_tiny_maps(seed):
    d = random_map(4, seed, extent_m=12.0, nonconvex_fraction=0.5, fill=0.35)
    prob = problem_from_dict(d)
    omap = obstacle_map(prob)
    planner = VStarPlanner(omap, cache=False)
    for s, g in random_queries(d, 3, seed):
        r = planner.plan(s, g)
        assert r.length == pytest.approx(_brute_force(prob.obstacles, np.array(s), np.array(g)), rel=1e-9)


def test_path_through_two_touching_corners():
    a = as_polygon([[0, 0], [1, 0], [1, 1], [0, 1]])
    b = as_polygon([[1, 1], [2, 1], [2, 2], [1, 2]])
    prob = StaticProblem.make([a, b], [0.0, 2.0], [2.0, 0.0])
    for algo in ("vstar", "vgraph", "astar"):
        r = plan_static(prob, algorithm=algo)
        assert r.length == pytest.approx(2 * math.sqrt(2), rel=1e-12)  # straight through the shared corner


def test_path_along_an_edge_and_around_a_corner():
    sq = as_polygon([[0, 0], [2, 0], [2, 2], [0, 2]])
    prob = StaticProblem.make([sq], [-1.0, 0.0], [3.0, 0.0])
    assert plan_static(prob).length == pytest.approx(4.0, rel=1e-12)  # along the bottom edge
    prob = StaticProblem.make([sq], [-1.0, 1.0], [1.0, 3.0])
    assert plan_static(prob).length == pytest.approx(2 * math.sqrt(2), rel=1e-12)  # grazes the corner (0, 2)
    prob = StaticProblem.make([sq], [-1.0, 1.0], [1.0, 2.5])
    r = plan_static(prob)  # bends at the corner (0, 2)
    assert r.length == pytest.approx(math.sqrt(2) + math.sqrt(1.25), rel=1e-12)
    np.testing.assert_allclose(r.path, [[-1, 1], [0, 2], [1, 2.5]], atol=1e-12)


def test_literal_obtuse_reading_loses_the_optimal_path():
    """Theorem 2 read as 'obstacle angle > 90 deg' drops the acute tip of a spike."""
    spike = as_polygon([[0, 0], [6, -1], [10, -1], [10, 1], [6, 1]])
    prob = StaticProblem.make([spike], [3.0, -3.0], [3.0, 3.0])
    omap = obstacle_map(prob)
    exact = 2 * math.hypot(3.0, 3.0)  # bend at the tip (0, 0)
    good = VStarPlanner(omap, cache=False).plan(prob.start, prob.goal)
    assert good.length == pytest.approx(exact, rel=1e-12)
    bad = VStarPlanner(omap, cache=False, bend_rule="obtuse_literal").plan(prob.start, prob.goal)
    assert (not bad.found) or bad.length > exact + 1e-6


def test_angular_extremes_reading_loses_the_optimal_path():
    """Theorem 1 read as 'the two angular extremes of the obstacle' misses a lip vertex of a cavity."""
    c_shape = as_polygon([[0, 0], [4, 0], [4, 1], [1, 1], [1, 3], [3, 3], [3, 4], [0, 4]])
    prob = StaticProblem.make([c_shape], [-2.0, 2.0], [2.0, 2.0])
    omap = obstacle_map(prob)
    # over the top: start -> (0, 4) -> (3, 4) -> (3, 3) -> goal
    exact = math.hypot(2, 2) + 3 + 1 + math.hypot(1, 1)
    assert VisibilityGraph.build(omap).plan(prob.start, prob.goal).length == pytest.approx(exact, rel=1e-12)
    good = VStarPlanner(omap, cache=False).plan(prob.start, prob.goal)
    assert good.length == pytest.approx(exact, rel=1e-12)
    bad = VStarPlanner(omap, cache=False, candidate_rule="angular_extremes").plan(prob.start, prob.goal)
    assert (not bad.found) or bad.length > exact + 1e-6


def test_unreachable_goal_says_why():
    ring = shapely.Polygon([[0, 0], [10, 0], [10, 10], [0, 10]], [[[3, 3], [7, 3], [7, 7], [3, 7]]])
    prob = StaticProblem.make([ring], [5.0, 5.0], [20.0, 5.0])
    r = plan_static(prob)
    assert not r.found and "not reachable" in r.reason
    assert not plan_static(prob, algorithm="vgraph").found


def test_start_or_goal_inside_an_obstacle_is_an_input_error():
    sq = [[0, 0], [2, 0], [2, 2], [0, 2]]
    with pytest.raises(InputError, match=r"\[start\]"):
        plan_static(StaticProblem.make([sq], [1.0, 1.0], [5.0, 5.0]))
    # outside the polygon but inside its inflation
    with pytest.raises(InputError, match=r"\[goal\].*robot radius"):
        plan_static(StaticProblem.make([sq], [5.0, 5.0], [2.1, 1.0], robot_radius_m=0.5))


def test_expansions_and_tests_are_fewer_than_the_full_graph():
    d = random_map(40, 5, extent_m=60.0)
    prob = problem_from_dict(d)
    omap = obstacle_map(prob)
    vg = VisibilityGraph.build(omap)
    om2 = ObstacleMap.from_polygons(omap.polygons)
    for s, g in random_queries(d, 5, 1):
        ref = vg.plan(s, g)
        r = VStarPlanner(om2, cache=False).plan(s, g)
        assert r.visibility_tests < vg.build_tests
        assert r.expanded <= vg.plan(s, g, astar=True).expanded + 1
        assert r.length == pytest.approx(ref.length, rel=1e-9)
