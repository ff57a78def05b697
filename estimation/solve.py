"""One place to run a gtsam nonlinear optimiser and observe it through a hook.

The loop is gtsam's own; :func:`optimize` sets the iteration hook (as
gtsam's ``logging_optimizer`` does) so that a progress bar, the shared state
or a test can watch each iteration's cost without copying the loop.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gtsam

from calgraph.estimation.errors import InputError, SolverError

__all__ = ["SolveResult", "optimize", "OPTIMIZERS"]

OPTIMIZERS = ("lm", "gn", "dogleg")

#: Hook signature: (iteration, error_before, error_after), errors in gtsam's 0.5 * sum convention.
IterationHook = Callable[[int, float, float], None]


@dataclass
class SolveResult:
    """What an optimiser run produced.

    ``initial_error`` and ``final_error`` are ``graph.error`` (0.5 * sum of
    squared whitened residuals); ``costs`` holds the error after each
    iteration; ``time_s`` is the wall time of the optimise call.
    """

    values: Any
    iterations: int
    initial_error: float
    final_error: float
    costs: list[float] = field(default_factory=list)
    time_s: float = 0.0


def optimize(
    graph: Any,
    initial: Any,
    *,
    method: str = "lm",
    max_iterations: int = 100,
    relative_tolerance: float = 1e-10,
    absolute_tolerance: float = 1e-12,
    on_iteration: IterationHook | None = None,
    ordering: str | None = None,
) -> SolveResult:
    """Optimise ``graph`` from ``initial`` with Levenberg-Marquardt, Gauss-Newton or Dogleg.

    Parameters
    ----------
    graph, initial
        gtsam.NonlinearFactorGraph and gtsam.Values.
    method
        "lm", "gn" or "dogleg".
    max_iterations, relative_tolerance, absolute_tolerance
        Stopping rules, passed to gtsam.
    on_iteration
        Called after each iteration with ``(iteration, error_before, error_after)``.
    ordering
        "colamd" (default), "metis" or "natural".

    Raises
    ------
    SolverError
        gtsam threw (e.g. an indeterminant linear system) or the result is not finite.
    """
    if method == "lm":
        params: Any = gtsam.LevenbergMarquardtParams()
    elif method == "gn":
        params = gtsam.GaussNewtonParams()
    elif method == "dogleg":
        params = gtsam.DoglegParams()
    else:
        raise InputError(f"unknown optimizer {method!r}; expected one of {OPTIMIZERS}", field="--optimizer")
    params.setMaxIterations(int(max_iterations))
    params.setRelativeErrorTol(relative_tolerance)
    params.setAbsoluteErrorTol(absolute_tolerance)
    if ordering is not None:
        params.setOrderingType(ordering.upper() if ordering != "natural" else "NATURAL")
    costs: list[float] = []

    def hook(it: int, before: float, after: float) -> None:
        costs.append(float(after))
        if on_iteration is not None:
            on_iteration(int(it), float(before), float(after))

    params.iterationHook = hook
    t0 = time.perf_counter()
    try:
        if method == "lm":
            opt: Any = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
        elif method == "gn":
            opt = gtsam.GaussNewtonOptimizer(graph, initial, params)
        else:
            opt = gtsam.DoglegOptimizer(graph, initial, params)
        initial_error = float(opt.error())  # graph.error(initial), evaluated once by the optimiser
        values = opt.optimize()
    except RuntimeError as exc:
        raise SolverError(f"gtsam {method} failed: {str(exc).strip().splitlines()[0] if str(exc) else exc!r}") from exc
    elapsed = time.perf_counter() - t0
    final_error = float(opt.error())  # graph.error(values) of the returned values
    if final_error != final_error:  # NaN
        raise SolverError(f"gtsam {method} produced a non-finite cost")
    return SolveResult(
        values=values,
        iterations=int(opt.iterations()),
        initial_error=initial_error,
        final_error=final_error,
        costs=costs,
        time_s=elapsed,
    )
