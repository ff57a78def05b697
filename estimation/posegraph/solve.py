"""Solve a pose graph with gtsam: batch LM/GN/Dogleg, iSAM2, robust kernels, GNC, and SE-Sync certification.

The objectives and the gauge are in :mod:`calgraph.estimation.posegraph.build`; the batch
optimiser loop is the shared :func:`calgraph.estimation.solve.optimize`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import InputError, SolverError
from calgraph.estimation.posegraph.graph import PoseGraph, check_pose_only, odometry_edges
from calgraph.estimation.posegraph.init import initial_estimate, initial_landmarks
from calgraph.estimation.posegraph.options import OPTIMIZERS as _JOB_OPTIMIZERS
from calgraph.estimation.posegraph.options import ROBUST_KERNELS

if TYPE_CHECKING:
    from calgraph.estimation.posegraph.build import GtsamProblem
    from calgraph.estimation.solve import SolveResult

# gtsam, the gtsam problem (.build) and the shared optimiser loop (calgraph.estimation.solve) are imported
# where used: the Riemannian Newton path (the SE-Sync objective, numpy and scipy) needs none of them

__all__ = [
    "PoseGraphSolution",
    "ROBUST_KERNELS",
    "SOLVERS",
    "polish_and_certify",
    "solve_and_certify",
    "solve_posegraph",
]

FloatArray = NDArray[np.float64]
#: every optimizer: gtsam's batch ones (``calgraph.estimation.solve.OPTIMIZERS``), iSAM2, and Riemannian
#: Newton (SE-Sync objective only)
SOLVERS = _JOB_OPTIMIZERS
#: hook ``(iteration, error_before, error_after)`` (:data:`calgraph.estimation.solve.IterationHook`)
IterationHook = Callable[[int, float, float], None]


@dataclass
class PoseGraphSolution:
    """The outcome of :func:`solve_posegraph`.

    ``poses``: optimised id -> model pose; ``initial``: the start; costs in
    gtsam's ``0.5 * sum`` convention over the edge factors (for
    ``weights="sesync"`` ``final_cost`` equals the SE-Sync cost);
    ``inliers``: (m,) per-edge flag (GNC weight > 0.5; all True otherwise);
    ``landmarks`` / ``initial_landmarks``: optimised / initial landmark positions (world frame);
    ``values`` / ``problem``: the gtsam Values and problem (None after ``optimizer="newton"``, which
    needs no gtsam: :meth:`gtsam_problem` builds them).
    """

    poses: dict[int, FloatArray]
    initial: dict[int, FloatArray]
    init_method: str
    optimizer: str
    weights: str
    robust: str | None
    initial_cost: float
    final_cost: float
    iterations: int
    costs: list[float]
    time_s: float
    inliers: NDArray[np.bool_]
    gnc_weights: FloatArray | None = None
    landmarks: dict[int, FloatArray] = field(default_factory=dict)
    initial_landmarks: dict[int, FloatArray] = field(default_factory=dict)
    values: Any = field(default=None, repr=False)
    problem: GtsamProblem | None = field(default=None, repr=False)

    def gtsam_problem(self, graph: PoseGraph) -> tuple[Any, GtsamProblem]:
        """``(values, problem)``: the solution as gtsam Values and its gtsam problem (gauge priors at the
        start), e.g. for :func:`~calgraph.estimation.posegraph.metrics.marginal_covariances`. The gtsam
        solvers fill ``values`` and ``problem``; after ``optimizer="newton"`` (which needs no gtsam) they
        are built here, once, from ``graph``."""
        if self.values is None or self.problem is None:
            from calgraph.estimation.posegraph.build import build_graph, landmarks_to_values, poses_to_values

            self.problem = build_graph(graph, self.initial, weights=self.weights, robust=self.robust)
            self.values = landmarks_to_values(poses_to_values(graph.dim, self.poses), self.landmarks)
        return self.values, self.problem


def _isam2(problem: GtsamProblem, graph: PoseGraph, initial: Any, hook: IterationHook | None) -> SolveResult:
    """Stream the vertices in id order into iSAM2; each new vertex starts at its neighbour's estimate times the edge."""
    import gtsam

    from calgraph.estimation.posegraph.build import gtsam_pose
    from calgraph.estimation.solve import SolveResult

    d = graph.dim
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(0.01)
    params.relinearizeSkip = 1
    isam = gtsam.ISAM2(params)
    order = sorted(graph.vertex_ids())
    rank = {v: k for k, v in enumerate(order)}
    by_last: dict[int, list[int]] = {}
    for k, e in enumerate(graph.edges):
        by_last.setdefault(max(rank[e.i], rank[e.j]), []).append(k)
    prior_at = {problem.prior_keys[p]: problem.n_edges + p for p in range(len(problem.prior_keys))}
    t0 = time.perf_counter()
    costs: list[float] = []
    initial_error = float(problem.graph.error(initial))
    every = max(1, len(order) // 100)
    estimate = gtsam.Values()
    for step, v in enumerate(order):
        new_f = gtsam.NonlinearFactorGraph()
        new_v = gtsam.Values()
        for k in by_last.get(step, []):
            new_f.add(problem.graph.at(k))
        if v in prior_at:
            new_f.add(problem.graph.at(prior_at[v]))
        guess = None
        for k in by_last.get(step, []):
            e = graph.edges[k]
            other = e.i if e.j == v else e.j
            if other != v and estimate.exists(other):
                Z = gtsam_pose(d, e.measurement)
                P = estimate.atPose2(other) if d == 2 else estimate.atPose3(other)
                guess = P.compose(Z) if e.i == other else P.compose(Z.inverse())
                break
        if guess is None:
            guess = initial.atPose2(v) if d == 2 else initial.atPose3(v)
        new_v.insert(v, guess)
        try:
            isam.update(new_f, new_v)
        except RuntimeError as exc:
            raise SolverError(f"iSAM2 update at vertex {v} failed: {str(exc).strip()[:200]}") from exc
        estimate = isam.calculateEstimate()
        if step % every == 0 or step == len(order) - 1:
            c = float(problem.edge_graph.error(estimate)) if step == len(order) - 1 else float("nan")
            if step != len(order) - 1:
                sub = gtsam.NonlinearFactorGraph()
                for s in range(step + 1):
                    for k in by_last.get(s, []):
                        sub.add(problem.graph.at(k))
                c = float(sub.error(estimate))
            costs.append(c)
            if hook is not None:
                hook(len(costs), costs[-2] if len(costs) > 1 else initial_error, c)
    for _ in range(3):  # a few extra relinearisation passes
        isam.update()
    estimate = isam.calculateEstimate()
    final = float(problem.graph.error(estimate))
    costs.append(final)
    return SolveResult(estimate, len(order), initial_error, final, costs, time.perf_counter() - t0)


def _gnc(
    problem: GtsamProblem, graph: PoseGraph, initial: Any, hook: IterationHook | None, probability: float = 0.9999
) -> tuple[SolveResult, FloatArray]:
    """Graduated non-convexity (Yang et al., RA-L 2020) with truncated least squares, then a consensus refit.

    Odometry edges and gauge priors are known inliers. GNC's TLS threshold is
    the ``probability`` quantile of the chi-square residual (gtsam's
    ``setInlierCostThresholdsAtProbability``). Afterwards least squares is
    re-solved on the kept edges; a rejected edge whose residual at that
    solution passes the same chi-square test is restored, a kept loop closure
    that fails it is dropped, and the kept set is re-solved (up to 10 rounds),
    so the answer is the least-squares optimum of a chi-square-consistent edge set.
    """
    import gtsam

    from calgraph.estimation.solve import SolveResult, optimize

    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(20)
    params = gtsam.GncLMParams(lm)
    params.setLambdaStep(2.0)
    params.setRelativeCostTol(1e-5)
    odo = odometry_edges(graph)
    known = [int(k) for k in np.flatnonzero(odo)] + list(range(problem.n_edges, problem.graph.size()))
    params.setKnownInliers(known)
    t0 = time.perf_counter()
    initial_error = float(problem.graph.error(initial))
    try:
        opt = gtsam.GncLMOptimizer(problem.graph, initial, params)
        opt.setInlierCostThresholdsAtProbability(probability)
        values = opt.optimize()
    except RuntimeError as exc:
        raise SolverError(f"GNC failed: {str(exc).strip()[:200]}") from exc
    w = np.asarray(opt.getWeights(), dtype=float)[: problem.n_edges]
    if hook is not None:
        hook(1, initial_error, float(problem.graph.error(values)))
    dof = 3 if graph.dim == 2 else 6
    from scipy.stats import chi2

    threshold = 0.5 * float(chi2.ppf(probability, dof))  # gtsam error = 0.5 * chi-square
    keep = w > 0.5
    iterations = 1
    for _ in range(10):
        sub = gtsam.NonlinearFactorGraph()
        for k in range(problem.graph.size()):
            if k >= problem.n_edges or keep[k]:
                sub.add(problem.graph.at(k))
        res = optimize(sub, values, method="lm")
        values = res.values
        iterations += res.iterations
        if hook is not None:
            hook(iterations, res.initial_error, res.final_error)
        err = np.array([problem.graph.at(k).error(values) for k in range(problem.n_edges)])
        restore = np.flatnonzero(~keep & (err <= threshold))
        drop = np.flatnonzero(keep & ~odo & (err > threshold))
        if len(restore) == 0 and len(drop) == 0:
            break
        keep[restore] = True
        keep[drop] = False
    out_w = np.where(keep, np.maximum(w, 1.0), np.minimum(w, 0.0))
    final = float(problem.graph.error(values))
    return SolveResult(values, iterations, initial_error, final, [final], time.perf_counter() - t0), out_w


def solve_posegraph(
    graph: PoseGraph,
    *,
    optimizer: str = "lm",
    init: str = "file",
    weights: str = "file",
    robust: str | None = None,
    robust_param: float | None = None,
    initial: dict[int, FloatArray] | None = None,
    max_iterations: int = 100,
    on_iteration: IterationHook | None = None,
) -> PoseGraphSolution:
    """Optimise a pose graph with gtsam.

    Parameters
    ----------
    graph
        The pose graph (file or in memory).
    optimizer
        "lm", "gn", "dogleg" (batch, via :func:`calgraph.estimation.solve.optimize`),
        "isam2" (incremental, vertices streamed in id order) or "newton" (Riemannian Newton on the
        SE-Sync objective, :mod:`calgraph.estimation.posegraph.newton`: quadratic convergence where
        gtsam's GN/LM on that objective converge linearly; ``weights="sesync"`` only).
    init
        "file", "odometry", "chordal" or "shonan" (:func:`initial_estimate`); ignored if
        ``initial`` is given.
    weights
        "file" (the files' full information) or "sesync" (SE-Sync's isotropic
        chordal objective, module docstring).
    robust
        None, "huber", "cauchy", "gemanmcclure" (M-estimators on every edge)
        or "gnc" (graduated non-convexity with TLS; odometry edges are known
        inliers; ``inliers`` flags the loop closures kept).
    on_iteration
        Hook ``(iteration, error_before, error_after)``.

    Raises
    ------
    InputError
        Unknown option or inconsistent graph.
    SolverError
        gtsam failed.
    """
    if optimizer not in SOLVERS:
        raise InputError(f"unknown optimizer {optimizer!r}; expected one of {SOLVERS}", field="--optimizer")
    if optimizer == "newton" and (weights != "sesync" or robust is not None):
        raise InputError(
            "newton (Riemannian Newton) minimises the SE-Sync objective: use it with --weights sesync and no --robust",
            field="--optimizer",
        )
    if robust is not None and robust not in ROBUST_KERNELS:
        raise InputError(f"unknown robust kernel {robust!r}; expected one of {ROBUST_KERNELS}", field="--robust")
    if not graph.pose_only and (robust == "gnc" or optimizer == "isam2"):
        what = "GNC" if robust == "gnc" else "iSAM2"
        raise InputError(
            f"{what} here streams or weighs relative-pose edges only; a graph with landmarks or priors is solved "
            "with lm, gn or dogleg (robust kernels allowed)",
            field="--robust" if robust == "gnc" else "--optimizer",
        )
    if not (graph.edges or graph.observations or graph.priors):
        raise InputError("nothing to optimise: the graph has no edges, observations or priors", path=graph.source)
    if optimizer == "newton":
        check_pose_only(graph, "the SE-Sync objective (--weights sesync)")
    if initial is None:
        initial, init_used = initial_estimate(graph, init, weights=weights)
    else:
        init_used = "given"
    ids = graph.vertex_ids()
    start = {v: initial[v] for v in ids}
    if optimizer == "newton":
        return _newton(graph, start, init_used, max_iterations, on_iteration)
    from calgraph.estimation.posegraph.build import (
        build_graph,
        landmarks_to_values,
        poses_to_values,
        values_to_landmarks,
        values_to_poses,
    )
    from calgraph.estimation.solve import optimize

    lm0 = initial_landmarks(graph, initial, use_file=init_used == "file" or init_used == "given")
    problem = build_graph(graph, initial, weights=weights, robust=robust, robust_param=robust_param)
    values0 = landmarks_to_values(poses_to_values(graph.dim, start), lm0)
    initial_cost = float(problem.edge_graph.error(values0))
    gnc_w = None
    if robust == "gnc":
        res, gnc_w = _gnc(problem, graph, values0, on_iteration, probability=robust_param or 0.9999)
        inliers = gnc_w > 0.5
    elif optimizer == "isam2":
        res = _isam2(problem, graph, values0, on_iteration)
        inliers = np.ones(len(graph.edges), dtype=bool)
    else:
        res = optimize(
            problem.graph, values0, method=optimizer, max_iterations=max_iterations, on_iteration=on_iteration
        )
        inliers = np.ones(len(graph.edges), dtype=bool)
    final_cost = float(problem.edge_graph.error(res.values))
    if not np.isfinite(final_cost):
        raise SolverError("optimisation produced a non-finite cost")
    return PoseGraphSolution(
        poses=values_to_poses(graph.dim, res.values, ids),
        initial=start,
        init_method=init_used,
        optimizer=optimizer,
        weights=weights,
        robust=robust,
        initial_cost=initial_cost,
        final_cost=final_cost,
        iterations=res.iterations,
        costs=res.costs,
        time_s=res.time_s,
        inliers=inliers,
        gnc_weights=gnc_w,
        landmarks=values_to_landmarks(graph.dim, res.values, sorted(lm0)),
        initial_landmarks=lm0,
        values=res.values,
        problem=problem,
    )


def _newton(
    graph: PoseGraph,
    start: dict[int, FloatArray],
    init_used: str,
    max_iterations: int,
    on_iteration: IterationHook | None,
) -> PoseGraphSolution:
    """Riemannian Newton on the SE-Sync objective (numpy and scipy, no gtsam): costs are the SE-Sync ``f``,
    which equals the gtsam Frobenius problem's ``0.5 * sum`` error; ``values``/``problem`` are built on
    demand (:meth:`PoseGraphSolution.gtsam_problem`)."""
    from calgraph.estimation.posegraph.newton import riemannian_newton

    nr = riemannian_newton(graph, start, max_iterations=max_iterations)
    if on_iteration is not None:
        for k in range(1, len(nr.costs)):
            on_iteration(k, nr.costs[k - 1], nr.costs[k])
    if not np.isfinite(nr.costs[-1]):
        raise SolverError("optimisation produced a non-finite cost")
    return PoseGraphSolution(
        poses=nr.poses,
        initial=start,
        init_method=init_used,
        optimizer="newton",
        weights="sesync",
        robust=None,
        initial_cost=nr.costs[0],
        final_cost=nr.costs[-1],
        iterations=nr.iterations,
        costs=nr.costs[1:],
        time_s=nr.time_s,
        inliers=np.ones(len(graph.edges), dtype=bool),
    )


def polish_and_certify(
    graph: PoseGraph, sol: PoseGraphSolution, cert: Any, *, max_iterations: int = 100
) -> tuple[PoseGraphSolution, Any]:
    """Riemannian Newton steps from an SE-Sync solution whose certificate failed only for want of
    stationarity (no eigenvalue of ``S`` below ``-delta``: e.g. LM/GN stopped at their cost tolerance,
    still ``1e-6`` of the scale away from a critical point), then the certificate again.

    Returns ``(sol, cert)`` unchanged when there is nothing to polish (certified, a negative eigenvalue,
    not the SE-Sync objective, or Newton's own answer); else the polished solution, which keeps the
    start (``init_method``, ``initial``, ``initial_cost``) and counts both runs' iterations and costs,
    its ``optimizer`` e.g. ``"lm+newton"``.
    """
    from calgraph.estimation.posegraph.certificate import certify

    if (
        cert.certified is True
        or cert.negative_eigenvalues != 0
        or sol.weights != "sesync"
        or sol.robust is not None
        or sol.optimizer.endswith("newton")
    ):
        return sol, cert
    polished = solve_posegraph(
        graph, initial=sol.poses, weights="sesync", optimizer="newton", max_iterations=max_iterations
    )
    polished.init_method = sol.init_method
    polished.initial = sol.initial
    polished.initial_cost = sol.initial_cost
    polished.optimizer = f"{sol.optimizer}+newton"
    polished.iterations += sol.iterations
    polished.costs = [*sol.costs, *polished.costs]
    polished.time_s += sol.time_s
    return polished, certify(graph, polished.poses)


def solve_and_certify(graph: PoseGraph, *, init: str = "chordal", **kwargs: Any) -> tuple[PoseGraphSolution, Any]:
    """Solve the SE-Sync problem (``weights="sesync"``, Riemannian Newton unless ``optimizer`` says otherwise)
    and certify it (after :func:`polish_and_certify` if another optimiser stopped short of a critical
    point); if the certificate fails, retry once from the Shonan initialisation (certifiable rotation
    averaging), keeping the better certified answer.

    Returns ``(solution, certificate)`` (:class:`calgraph.estimation.posegraph.certificate.Certificate`); the solution's
    ``init_method`` says which start won.
    """
    from calgraph.estimation.posegraph.certificate import certify

    kwargs.setdefault("optimizer", "newton")
    limit = int(kwargs.get("max_iterations", 100))
    sol = solve_posegraph(graph, init=init, weights="sesync", **kwargs)
    sol, cert = polish_and_certify(graph, sol, certify(graph, sol.poses), max_iterations=limit)
    if cert.certified is True or init == "shonan":
        return sol, cert
    retry = solve_posegraph(graph, init="shonan", weights="sesync", **kwargs)
    retry, cert2 = polish_and_certify(graph, retry, certify(graph, retry.poses), max_iterations=limit)
    if cert2.certified is True or retry.final_cost < sol.final_cost:
        retry.init_method = (
            f"{retry.init_method} (after {sol.init_method} gave an uncertified f = {sol.final_cost:.6g})"
        )
        return retry, cert2
    return sol, cert
