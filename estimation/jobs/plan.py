"""Shortest paths among polygons (V*GRAPH, VGRAPH, A*) and among moving obstacles (E*GRAPH): the ``calgraph plan`` job.

The maths lives in :mod:`calgraph.planning`; this module reads the problem, runs the
planner (:func:`solve`), and writes the recording through
:func:`calgraph.estimation.state.layout.log_plan` (which the end-to-end demo calls too).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from calgraph import datasets
from calgraph.estimation.errors import InputError
from calgraph.estimation.jobs import _check
from calgraph.estimation.jobs.context import LogFn, ProgressFn, RunContext
from calgraph.estimation.state.layout import log_plan
from calgraph.estimation.state.store import SharedState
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

__all__ = ["plan", "solve", "ALGORITHMS", "JOINS"]

#: choices of the options
ALGORITHMS = ("auto", "vstar", "vgraph", "astar", "estar")
JOINS = ("mitre", "round")


def _as_moving(problem: StaticProblem, speed: float) -> MovingProblem:
    obs = [MovingObstacle.constant(p) for p in problem.obstacles]
    return MovingProblem(
        obs, problem.start, problem.goal, (speed,), True, problem.robot_radius_m, problem.source, problem.boundary
    )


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


def plan(
    *,
    input: str | None = None,
    dataset: str = "planning_static",
    algorithm: str = "auto",
    join: str = "mitre",
    speed: float = 1.0,
    frames: int = 120,
    seed: int = 0,
    state: SharedState | None = None,
    log: LogFn | None = None,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Plan on a problem file (``input``) or a registered planning ``dataset`` and write it into ``state``.

    ``algorithm`` (auto: vstar for static problems, estar for moving ones), ``join`` (corner style of
    the radius inflation), ``speed`` (m/s, when estar runs a static problem), ``frames`` (animation
    samples of moving scenes). Returns the plan's JSON (path, length, expanded, ...) with
    ``n_obstacles`` and ``moving``.
    """
    _check.exclusive("--input", input is not None, "--dataset", dataset != "planning_static")
    _check.text(input, "--input", optional=True)
    _check.text(dataset, "--dataset")
    _check.choice(algorithm, ALGORITHMS, "--algorithm")
    _check.choice(join, JOINS, "--join")
    speed = _check.number(speed, "--speed")
    frames = _check.integer(frames, "--frames")
    seed = _check.integer(seed, "--seed")
    ctx = RunContext.make(seed, state, log, progress)
    if input:
        problem = load_problem(input)
    else:
        datasets.info(dataset, kind="planning", field="--dataset")
        problem = problem_from_dict(datasets.load(dataset, seed=ctx.seed), source=dataset)
    if frames < 2:
        raise InputError(f"frames must be >= 2, got {frames}", field="--frames")
    used = algorithm if algorithm != "auto" else ("estar" if isinstance(problem, MovingProblem) else "vstar")
    ctx.log(f"planning with {used} among {len(problem.obstacles)} obstacles")
    result = solve(problem, algorithm, join=join, speed=speed)
    log_plan(ctx.state, problem, result, frames=frames)
    out = result.to_json()
    out.pop("obstacles_inflated", None)
    out["n_obstacles"] = len(problem.obstacles)
    out["moving"] = isinstance(problem, MovingProblem)
    return out
