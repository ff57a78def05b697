"""``calgraph plan``: shortest paths among polygons (V*GRAPH, VGRAPH, A*) and among moving obstacles (E*GRAPH).

The maths lives in :mod:`planning`; this module reads the problem, runs the
planner, and writes the recording through :func:`log_plan` (which the
end-to-end demo calls too).
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from calgraph import datasets
from calgraph.estimation.cli import JobContext
from calgraph.estimation.errors import InputError
from calgraph.estimation.recording import View
from calgraph.estimation.state import SharedState
from calgraph.planning.estar import plan_moving
from calgraph.planning.problem import (
    MovingObstacle,
    MovingProblem,
    PlanResult,
    StaticProblem,
    load_problem,
    problem_from_dict,
)
from calgraph.planning.vstar import plan_static

HELP = "plan a shortest path among polygons (vstar, vgraph, astar) or an earliest arrival among moving ones (estar)"
VIEWS = [View("2d", "planning")]

_ORANGE = np.array([[255, 140, 0]], dtype=np.uint8)
_GREY = np.array([[140, 140, 140]], dtype=np.uint8)
_BLUE = np.array([[70, 130, 230]], dtype=np.uint8)
_GREEN = np.array([[40, 200, 90]], dtype=np.uint8)
_LIGHT = np.array([[200, 200, 200]], dtype=np.uint8)


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--input", metavar="FILE.json", help="problem file (schema in planning/problem.py)")
    src.add_argument(
        "--dataset",
        default="planning_static",
        metavar="NAME",
        help="registered planning dataset (see: calgraph datasets --kind planning) (default planning_static)",
    )
    p.add_argument(
        "--algorithm",
        choices=["auto", "vstar", "vgraph", "astar", "estar"],
        default="auto",
        help="planner (default: vstar for static problems, estar for moving ones)",
    )
    p.add_argument("--join", choices=["mitre", "round"], default="mitre", help="corner style of the radius inflation")
    p.add_argument("--speed", type=float, default=1.0, help="robot speed m/s when estar runs a static problem")
    p.add_argument("--frames", type=int, default=120, help="animation frames for moving scenes (default 120)")


def _as_moving(problem: StaticProblem, speed: float) -> MovingProblem:
    obs = [MovingObstacle.constant(p) for p in problem.obstacles]
    return MovingProblem(obs, problem.start, problem.goal, (speed,), True, problem.robot_radius_m, problem.source)


def solve(
    problem: StaticProblem | MovingProblem, algorithm: str = "auto", *, join: str = "mitre", speed: float = 1.0
) -> PlanResult:
    """Run the chosen planner on a problem (the library entry point behind the CLI)."""
    if algorithm == "auto":
        algorithm = "estar" if isinstance(problem, MovingProblem) else "vstar"
    if isinstance(problem, MovingProblem):
        if algorithm != "estar":
            raise InputError(
                f"the problem has moving obstacles; algorithm {algorithm!r} plans among static ones only (use estar)",
                field="algorithm",
            )
        return plan_moving(problem, join=join)
    if algorithm == "estar":
        if not np.isfinite(speed) or speed <= 0:
            raise InputError(f"speed must be finite and > 0, got {speed}", field="speed")
        return plan_moving(_as_moving(problem, speed), join=join)
    return plan_static(problem, algorithm=algorithm, join=join)


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    if args.input:
        problem = load_problem(args.input)
    else:
        info = datasets.info(args.dataset)
        if info.kind != "planning":
            raise InputError(f"dataset {args.dataset!r} is of kind {info.kind!r}, not planning", field="dataset")
        problem = problem_from_dict(datasets.load(args.dataset, seed=ctx.seed), source=args.dataset)
    if args.frames < 2:
        raise InputError(f"frames must be >= 2, got {args.frames}", field="--frames")
    ctx.log(f"planning with {args.algorithm} among {len(problem.obstacles)} obstacles")
    result = solve(problem, args.algorithm, join=args.join, speed=args.speed)
    log_plan(ctx.state, problem, result, frames=args.frames)
    out = result.to_json()
    out.pop("obstacles_inflated", None)
    out["n_obstacles"] = len(problem.obstacles)
    out["moving"] = isinstance(problem, MovingProblem)
    return out


def _ring(coords: Any) -> np.ndarray:
    return np.asarray(coords, dtype=float)


def log_plan(
    state: SharedState,
    problem: StaticProblem | MovingProblem,
    result: PlanResult,
    prefix: str = "planning",
    *,
    frames: int = 120,
) -> None:
    """Write a plan into the shared state.

    Entities (2-D, metres): ``{prefix}/obstacles`` (closed strips; for moving
    problems at time 0), ``{prefix}/obstacles_inflated`` (grown by the robot
    radius, static problems with a radius), ``{prefix}/explored`` (segments
    the search found free), ``{prefix}/path``, ``{prefix}/start_goal``. For a
    moving problem with a path, ``{prefix}/scene/obstacles`` and
    ``{prefix}/scene/robot`` are animated on the ``time`` timeline over
    ``frames`` samples up to the arrival time.
    """
    if isinstance(problem, MovingProblem):
        rings = [o.polygon_at(0.0) for o in problem.obstacles]
    else:
        rings = [_ring(p.exterior.coords)[:-1] for p in problem.obstacles]
    if rings:
        state.strips(f"{prefix}/obstacles", rings, closed=True, colors=_GREY)
    inflated = result.extra.get("obstacles_inflated")
    if inflated and problem.robot_radius_m > 0:
        state.strips(f"{prefix}/obstacles_inflated", [_ring(r) for r in inflated], closed=True, colors=_LIGHT)
    if len(result.explored):
        state.strips(f"{prefix}/explored", list(result.explored), colors=_BLUE, radius_m=0.02)
    state.points(
        f"{prefix}/start_goal", np.vstack([problem.start, problem.goal]), colors=_GREEN, labels=["start", "goal"]
    )
    if result.found and len(result.path) >= 2:
        state.strips(f"{prefix}/path", [result.path[:, :2]], colors=_ORANGE, radius_m=0.08)
    summary = f"**{result.algorithm}**: " + (
        f"found, length {result.length:.3f} m"
        + (f", arrival {result.arrival_time:.3f} s" if result.arrival_time is not None else "")
        if result.found
        else f"no path ({result.reason})"
    )
    summary += f"; {result.expanded} expanded, {result.visibility_tests} visibility tests"
    state.text(f"{prefix}/summary", summary)
    if isinstance(problem, MovingProblem) and result.found and result.path.shape[1] == 3:
        path = result.path
        t_end = float(path[-1, 2])
        for t in np.linspace(0.0, t_end, frames):
            state.set_time(time_s=float(t))
            state.strips(f"{prefix}/scene/obstacles", [o.polygon_at(float(t)) for o in problem.obstacles], closed=True)
            xy = np.array([[np.interp(t, path[:, 2], path[:, 0]), np.interp(t, path[:, 2], path[:, 1])]])
            state.points(f"{prefix}/scene/robot", xy, colors=_ORANGE, radii_m=max(problem.robot_radius_m, 0.2))


def format_human(result: dict[str, Any]) -> str:
    if not result["found"]:
        return f"no path: {result.get('reason', '')} ({result['expanded']} expanded)"
    s = f"{result['algorithm']}: length {result['length']:.4f} m, {len(result['path'])} waypoints"
    if result.get("arrival_time") is not None:
        s += f", arrival {result['arrival_time']:.4f} s"
    s += f"; {result['expanded']} expanded, {result['visibility_tests']} visibility tests"
    if "recording" in result:
        s += f"\nrecording: {result['recording']}"
    return s
