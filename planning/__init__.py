"""calgraph planning: V*GRAPH and E*GRAPH shortest paths among static and moving polygons.

- ``problem``: problem types, the JSON format, inflated obstacle maps.
- ``geometry``: validated polygons, inflation, ring topology, the visibility and tangency tests.
- ``search``: the one best-first (Dijkstra / A*) loop and path tracing.
- ``vgraph``: the full visibility graph (VGRAPH) and its graph search.
- ``vstar``: V*GRAPH, A* over the lazily generated, pruned visibility graph.
- ``estar``: E*GRAPH, earliest arrival among translating polygons.
- ``verify``: collision checks of planned paths.

Pure maths (no state, no Rerun). The one-call API::

    from calgraph.planning import StaticProblem, plan_static
    prob = StaticProblem.make(obstacles, start, goal, robot_radius_m=0.2)  # shapely or vertex lists
    room = StaticProblem.make(holes, start, goal, 0.2, boundary=walls)  # free space inside ``walls``
    result = plan_static(prob, algorithm="vstar")      # or "vgraph" (Dijkstra), "astar"
    result.path, result.length, result.expanded, result.visibility_tests

    from calgraph.planning import MovingObstacle, MovingProblem, plan_moving
    obs = [MovingObstacle.constant(vertices, velocity=(0.3, 0.0)),
           MovingObstacle.from_waypoints(vertices, [[0, 0, 0], [10, 2, -1]])]
    result = plan_moving(MovingProblem(obs, start, goal, speeds=(1.0,), allow_wait=True))  # boundary=Polygon(walls)
    result.path  # (K, 3) rows [x, y, t]; result.arrival_time, result.reason when not found

    from calgraph.planning import load_problem, problem_from_dict  # the JSON format (planning/problem.py)

Paths never repeat a point (a start or goal on an obstacle vertex included; a start on the
goal is the one-point path). An outer ``boundary`` (JSON ``"boundary"``) keeps paths inside it.

For many queries on one map build the index once: ``omap = obstacle_map(prob)``,
then ``VStarPlanner(omap).plan(start, goal)``. Recording: ``calgraph.estimation.state.layout.log_plan``.
"""

from calgraph.planning.estar import plan_moving
from calgraph.planning.problem import (
    MovingObstacle,
    MovingProblem,
    PlanResult,
    StaticProblem,
    load_problem,
    obstacle_map,
    problem_from_dict,
)
from calgraph.planning.vstar import VStarPlanner, plan_static

__all__ = [
    "MovingObstacle",
    "MovingProblem",
    "PlanResult",
    "StaticProblem",
    "VStarPlanner",
    "load_problem",
    "obstacle_map",
    "plan_moving",
    "plan_static",
    "problem_from_dict",
]
