"""Pose-graph optimisation with gtsam: build, initialise, solve (batch, iSAM2, robust, GNC).

The in-memory model is :class:`datasets.posegraph_io.PoseGraph` (numpy at the
API edge); this module turns it into a gtsam ``NonlinearFactorGraph`` and
``Values`` and back.

Objectives
----------
- ``weights="file"``: ``0.5 * sum_e r_e^T I_e r_e`` with gtsam's
  ``BetweenFactorPose2/3`` residual ``r_e = Log(Z_ij^-1 T_i^-1 T_j)``. The
  file's 3-D information is in g2o order (translation, rotation); gtsam's
  Pose3 tangent is (rotation, translation), so it is permuted
  ``P I P^T`` with ``P`` swapping the two 3-blocks.
- ``weights="sesync"``: exactly the SE-Sync objective (see
  :mod:`estimation.certify`) as gtsam ``FrobeniusBetweenFactorPose2/3``
  (residual ``vec(T_i Z_ij - T_j)`` of the homogeneous matrices) with a
  diagonal noise model putting weight ``2 kappa`` on rotation entries and
  ``2 tau`` on translation entries, so that ``graph.error == f_SE-Sync``
  (gtsam's 0.5 cancels the 2).

Gauge: the fixed ids (g2o ``FIX``), or the smallest id if none, get a
``PriorFactor`` at their initial pose (sigma 1e-6); it costs nothing at the
optimum because the objective is invariant to a global rigid motion.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from calgraph.datasets.posegraph_io import Edge, PoseGraph, pose_from_matrix, pose_matrix
from calgraph.estimation.certify import sesync_weights
from calgraph.estimation.errors import InputError, SolverError
from calgraph.estimation.robust import m_estimator
from calgraph.estimation.solve import OPTIMIZERS, IterationHook, SolveResult, optimize

__all__ = [
    "GtsamProblem",
    "PoseGraphSolution",
    "build_graph",
    "initial_estimate",
    "solve_posegraph",
    "values_to_poses",
    "poses_to_values",
    "odometry_edges",
    "ROBUST_KERNELS",
    "INITIALISATIONS",
    "WEIGHTS",
    "between_information_gtsam",
    "solve_and_certify",
    "translations_given_rotations",
]

FloatArray = NDArray[np.float64]
ROBUST_KERNELS = ("huber", "cauchy", "gemanmcclure", "gnc")
INITIALISATIONS = ("file", "odometry", "chordal", "shonan")
WEIGHTS = ("file", "sesync")
_PRIOR_SIGMA = 1e-6
_PERM3 = np.array([3, 4, 5, 0, 1, 2])


def between_information_gtsam(graph: PoseGraph, edge: Edge) -> FloatArray:
    """An edge's information in gtsam's tangent order (2-D unchanged; 3-D rotation first)."""
    if graph.dim == 2:
        return edge.information
    return edge.information[np.ix_(_PERM3, _PERM3)]


def _to_gtsam_pose(dim: int, p: FloatArray) -> Any:
    if dim == 2:
        return gtsam.Pose2(float(p[0]), float(p[1]), float(p[2]))
    q = np.asarray(p[3:], dtype=float)
    q = q / np.linalg.norm(q)  # gtsam's Rot3.Quaternion does not normalise
    return gtsam.Pose3(gtsam.Rot3.Quaternion(q[3], q[0], q[1], q[2]), np.asarray(p[:3], dtype=float))


def _gtsam_poses(dim: int, P: FloatArray) -> list[Any]:
    """gtsam Pose2/Pose3 of (n, 3) / (n, 7) model poses (quaternions normalised, vectorised)."""
    if dim == 2:
        return [gtsam.Pose2(x, y, th) for x, y, th in P.tolist()]
    q = P[:, 3:] / np.linalg.norm(P[:, 3:], axis=1, keepdims=True)
    Pose3, Rot3q = gtsam.Pose3, gtsam.Rot3.Quaternion
    t = P[:, :3]
    return [Pose3(Rot3q(w, x, y, z), t[k]) for k, (x, y, z, w) in enumerate(q.tolist())]


def poses_to_values(dim: int, poses: dict[int, FloatArray]) -> Any:
    """gtsam.Values with Pose2/Pose3 at integer keys from model poses."""
    v = gtsam.Values()
    keys = list(poses)
    if not keys:
        return v
    for k, pose in zip(keys, _gtsam_poses(dim, np.stack([poses[k] for k in keys])), strict=True):
        v.insert(int(k), pose)
    return v


def values_to_poses(dim: int, values: Any, ids: list[int]) -> dict[int, FloatArray]:
    """Model poses (2-D ``(x, y, theta)``, 3-D ``(x, y, z, qx, qy, qz, qw)``) of ``ids`` from gtsam.Values."""
    out: dict[int, FloatArray] = {}
    for k in ids:
        if dim == 2:
            p = values.atPose2(int(k))
            out[k] = np.array([p.x(), p.y(), p.theta()])
        else:
            P = values.atPose3(int(k))
            q = P.rotation().toQuaternion()
            out[k] = np.concatenate([P.translation(), [q.x(), q.y(), q.z(), q.w()]])
    return out


def odometry_edges(graph: PoseGraph) -> NDArray[np.bool_]:
    """(m,) True for edges between consecutive ids (odometry), False for loop closures."""
    return np.array([abs(e.j - e.i) == 1 for e in graph.edges], dtype=bool)


@dataclass
class GtsamProblem:
    """A pose graph as gtsam objects.

    ``graph`` holds the edge factors first (factor ``k`` is ``edges[k]``), then
    the gauge priors; ``edge_graph`` holds only the edge factors (its error is
    the reported cost).
    """

    graph: Any
    edge_graph: Any
    n_edges: int
    prior_keys: list[int]
    weights: str


def build_graph(
    graph: PoseGraph,
    initial: dict[int, FloatArray],
    *,
    weights: str = "file",
    robust: str | None = None,
    robust_param: float | None = None,
    anchors: list[int] | None = None,
) -> GtsamProblem:
    """gtsam factor graph of ``graph`` (module docstring for the two objectives).

    ``robust`` ("huber", "cauchy", "gemanmcclure") wraps every edge's noise
    model; otherwise an edge's own ``kernel`` (from the file) is used.
    ``anchors`` get gauge priors at their ``initial`` pose (default: the
    fixed ids, else the smallest id).
    """
    if weights not in WEIGHTS:
        raise InputError(f"unknown weights {weights!r}; expected one of {WEIGHTS}", field="--weights")
    d = graph.dim
    fg = gtsam.NonlinearFactorGraph()
    if weights == "sesync":
        tau, kappa = sesync_weights(graph)
        n = 3 if d == 2 else 4
        rot_mask = np.zeros((n, n), dtype=bool)
        rot_mask[:d, :d] = True
        tr_mask = np.zeros((n, n), dtype=bool)
        tr_mask[:d, d] = True
        rot_v = rot_mask.ravel(order="F")
        tr_v = tr_mask.ravel(order="F")
    # vectorised once: gtsam poses of the measurements and gtsam-ordered information matrices
    Zs = _gtsam_poses(d, np.stack([e.measurement for e in graph.edges]))
    if weights == "file":
        infos = np.stack([e.information for e in graph.edges])
        if d == 3:
            infos = infos[:, _PERM3][:, :, _PERM3]
    Between = gtsam.BetweenFactorPose2 if d == 2 else gtsam.BetweenFactorPose3
    Frobenius = gtsam.FrobeniusBetweenFactorPose2 if d == 2 else gtsam.FrobeniusBetweenFactorPose3
    Information = gtsam.noiseModel.Gaussian.Information
    for k, e in enumerate(graph.edges):
        Z = Zs[k]
        if weights == "file":
            base = Information(infos[k])
        else:
            prec = np.ones(n * n)
            prec[rot_v] = 2.0 * kappa[k]
            prec[tr_v] = 2.0 * tau[k]
            base = gtsam.noiseModel.Diagonal.Precisions(prec)
        kern = robust if robust not in (None, "gnc") else (e.kernel[0] if e.kernel else None)
        kparam = robust_param if robust not in (None, "gnc") else (e.kernel[1] if e.kernel else None)
        model = gtsam.noiseModel.Robust.Create(m_estimator(kern, kparam), base) if kern else base
        fg.add((Between if weights == "file" else Frobenius)(e.i, e.j, Z, model))
    edge_graph = gtsam.NonlinearFactorGraph(fg)
    if anchors is None:
        anchors = sorted(graph.fixed) if graph.fixed else [min(graph.vertex_ids())]
    prior_model = gtsam.noiseModel.Isotropic.Sigma(3 if d == 2 else 6, _PRIOR_SIGMA)
    for a in anchors:
        P = _to_gtsam_pose(d, initial[a])
        fg.add((gtsam.PriorFactorPose2 if d == 2 else gtsam.PriorFactorPose3)(a, P, prior_model))
    return GtsamProblem(fg, edge_graph, len(graph.edges), list(anchors), weights)


# --------------------------------------------------------------------------- initialisation


def _odometry_chain(graph: PoseGraph) -> dict[int, FloatArray]:
    """Compose measurements along a spanning tree that prefers odometry edges (0-1 BFS).

    The root (the first fixed id, else the smallest id) sits at its file pose
    or at the identity. Composition uses gtsam's Pose2/Pose3 (exact group products).
    """
    d = graph.dim
    adj: dict[int, list[tuple[int, int, bool]]] = {}
    for k, e in enumerate(graph.edges):
        odo = abs(e.j - e.i) == 1
        adj.setdefault(e.i, []).append((k, e.j, odo))
        adj.setdefault(e.j, []).append((k, e.i, odo))
    ids = graph.vertex_ids()
    root = min(graph.fixed) if graph.fixed else ids[0]
    dist = {root: 0}
    parent: dict[int, tuple[int, int]] = {}
    dq: deque[int] = deque([root])
    done: set[int] = set()
    order: list[int] = []
    while dq:
        u = dq.popleft()
        if u in done:
            continue
        done.add(u)
        order.append(u)
        for k, v, odo in adj.get(u, []):
            nd = dist[u] + (0 if odo else 1)
            if v not in done and nd < dist.get(v, 1 << 60):
                dist[v] = nd
                parent[v] = (k, u)
                if odo:
                    dq.appendleft(v)
                else:
                    dq.append(v)
    if len(order) != len(ids):
        missing = [v for v in ids if v not in done]
        raise InputError(f"vertices {missing[:5]} are not connected to vertex {root}", path=graph.source)
    Zs = _gtsam_poses(d, np.stack([e.measurement for e in graph.edges]))
    root_pose = (
        graph.poses[root] if root in graph.poses else (np.zeros(3) if d == 2 else np.array([0, 0, 0, 0, 0, 0, 1.0]))
    )
    T: dict[int, Any] = {root: _gtsam_poses(d, root_pose[None])[0]}
    for u in order[1:]:
        k, p = parent[u]
        Z = Zs[k]
        T[u] = T[p].compose(Z) if graph.edges[k].i == p else T[p].compose(Z.inverse())
    return {v: _model_pose(d, T[v]) for v in ids}


def _model_pose(dim: int, P: Any) -> FloatArray:
    """Model pose of a gtsam Pose2/Pose3."""
    if dim == 2:
        return np.array([P.x(), P.y(), P.theta()])
    q = P.rotation().toQuaternion()
    return np.concatenate([P.translation(), [q.x(), q.y(), q.z(), q.w()]])


def _chordal(graph: PoseGraph) -> dict[int, FloatArray]:
    """gtsam's chordal relaxation: ``InitializePose3`` (3-D) or LAGO (2-D); raises SolverError if gtsam throws."""
    d = graph.dim
    fg = gtsam.NonlinearFactorGraph()
    for e in graph.edges:
        info = between_information_gtsam(graph, e)
        # LAGO accepts only diagonal noise models: keep the diagonal there
        model = (
            gtsam.noiseModel.Diagonal.Precisions(np.diag(info).copy())
            if d == 2
            else gtsam.noiseModel.Gaussian.Information(info)
        )
        Z = _to_gtsam_pose(d, e.measurement)
        fg.add((gtsam.BetweenFactorPose2 if d == 2 else gtsam.BetweenFactorPose3)(e.i, e.j, Z, model))
    root = min(graph.fixed) if graph.fixed else min(graph.vertex_ids())
    root_pose = graph.poses.get(root, np.zeros(3) if d == 2 else np.array([0, 0, 0, 0, 0, 0, 1.0]))
    prior = gtsam.noiseModel.Isotropic.Sigma(3 if d == 2 else 6, _PRIOR_SIGMA)
    fg.add((gtsam.PriorFactorPose2 if d == 2 else gtsam.PriorFactorPose3)(root, _to_gtsam_pose(d, root_pose), prior))
    try:
        values = gtsam.lago.initialize(fg) if d == 2 else gtsam.InitializePose3.initialize(fg)
    except RuntimeError as exc:
        raise SolverError(f"chordal initialisation failed in gtsam: {str(exc).strip()[:200]}") from exc
    return values_to_poses(d, values, graph.vertex_ids())


def translations_given_rotations(graph: PoseGraph, rotations: dict[int, FloatArray]) -> dict[int, FloatArray]:
    """Model poses from fixed rotations ((d, d) each) and the translations minimising
    ``sum_e tau_e ||t_j - t_i - R_i t_ij||^2`` (linear least squares, SE-Sync weights; anchor at the origin
    or at its file position).
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from calgraph.estimation.certify import rotations_translations

    d = graph.dim
    ids = graph.vertex_ids()
    index = {v: k for k, v in enumerate(ids)}
    n, m = len(ids), len(graph.edges)
    tau, _ = sesync_weights(graph)
    i = np.array([index[e.i] for e in graph.edges])
    j = np.array([index[e.j] for e in graph.edges])
    _, tij = rotations_translations(d, np.stack([e.measurement for e in graph.edges]))
    R = np.stack([rotations[v] for v in ids])
    rhs = np.einsum("mab,mb->ma", R[i], tij) * np.sqrt(tau)[:, None]  # (m, d)
    w = np.sqrt(tau)
    A = sp.csr_matrix((np.concatenate([w, -w]), (np.tile(np.arange(m), 2), np.concatenate([j, i]))), shape=(m, n))
    root = min(graph.fixed) if graph.fixed else ids[0]
    keep = np.array([k for k in range(n) if k != index[root]])
    t_root = graph.poses[root][:d] if root in graph.poses else np.zeros(d)
    Ar = A[:, keep]
    b = rhs - np.asarray(A[:, [index[root]]].todense()) * t_root[None, :]
    N = (Ar.T @ Ar).tocsc()
    sol = spla.splu(N).solve(np.asarray(Ar.T @ b))
    t = np.zeros((n, d))
    t[keep] = sol
    t[index[root]] = t_root
    out = {}
    for k, v in enumerate(ids):
        M = np.eye(d + 1)
        M[:d, :d] = R[k]
        M[:d, d] = t[k]
        out[v] = pose_from_matrix(M)
    return out


def _shonan(graph: PoseGraph) -> dict[int, FloatArray]:
    """Shonan rotation averaging (Dellaert et al., ECCV 2020; certifiable) with SE-Sync rotation weights,
    then the translations by linear least squares. Raises SolverError if gtsam throws.
    """
    d = graph.dim
    _, kappa = sesync_weights(graph)
    facs = []
    for k, e in enumerate(graph.edges):
        model = gtsam.noiseModel.Isotropic.Precision(3 if d == 2 else 6, 2.0 * kappa[k])
        Z = _to_gtsam_pose(d, e.measurement)
        facs.append((gtsam.BetweenFactorPose2 if d == 2 else gtsam.BetweenFactorPose3)(e.i, e.j, Z, model))
    try:
        if d == 2:
            sh: Any = gtsam.ShonanAveraging2(
                facs, gtsam.ShonanAveragingParameters2(gtsam.LevenbergMarquardtParams.CeresDefaults())
            )
        else:
            sh = gtsam.ShonanAveraging3(
                facs, gtsam.ShonanAveragingParameters3(gtsam.LevenbergMarquardtParams.CeresDefaults())
            )
        rots, _ = sh.run(sh.initializeRandomly(), d, 10)
    except (RuntimeError, ValueError) as exc:
        raise SolverError(f"Shonan averaging failed in gtsam: {str(exc).strip()[:200]}") from exc
    R = {}
    for v in graph.vertex_ids():
        if d == 2:
            th = rots.atRot2(v).theta()
            R[v] = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        else:
            R[v] = rots.atRot3(v).matrix()
    # remove the global-rotation gauge: the root keeps its file orientation (or the identity)
    root = min(graph.fixed) if graph.fixed else graph.vertex_ids()[0]
    R_root = pose_matrix(graph.poses[root])[:d, :d] if root in graph.poses else np.eye(d)
    G = R_root @ R[root].T
    return translations_given_rotations(graph, {v: G @ Rv for v, Rv in R.items()})


def initial_estimate(graph: PoseGraph, method: str = "file") -> tuple[dict[int, FloatArray], str]:
    """Initial poses and the method actually used.

    ``"file"``: the file's vertices (falls back to ``"odometry"`` when the
    file has none); ``"odometry"``: composition along a spanning tree that
    prefers odometry edges; ``"chordal"``: gtsam's chordal relaxation
    (``InitializePose3`` in 3-D, LAGO in 2-D), falling back to odometry when
    gtsam throws (it does on some real graphs); ``"shonan"``: certifiable
    Shonan rotation averaging (gtsam ``ShonanAveraging2/3``) plus linear
    least-squares translations (also with the odometry fallback).
    """
    if method not in INITIALISATIONS:
        raise InputError(f"unknown initialisation {method!r}; expected one of {INITIALISATIONS}", field="--init")
    if method == "file":
        if graph.poses and all(v in graph.poses for v in graph.vertex_ids()):
            return {v: graph.poses[v] for v in graph.vertex_ids()}, "file"
        return _odometry_chain(graph), "odometry (file has no vertices)"
    if method == "chordal":
        try:
            return _chordal(graph), "chordal"
        except SolverError as exc:
            return _odometry_chain(graph), f"odometry (chordal failed: {exc})"
    if method == "shonan":
        try:
            return _shonan(graph), "shonan"
        except SolverError as exc:
            return _odometry_chain(graph), f"odometry (shonan failed: {exc})"
    return _odometry_chain(graph), "odometry"


# --------------------------------------------------------------------------- solving


@dataclass
class PoseGraphSolution:
    """The outcome of :func:`solve_posegraph`.

    ``poses``: optimised id -> model pose; ``initial``: the start; costs in
    gtsam's ``0.5 * sum`` convention over the edge factors (for
    ``weights="sesync"`` ``final_cost`` equals the SE-Sync cost);
    ``inliers``: (m,) per-edge flag (GNC weight > 0.5; all True otherwise).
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
    values: Any = field(default=None, repr=False)
    problem: GtsamProblem | None = field(default=None, repr=False)


def _isam2(problem: GtsamProblem, graph: PoseGraph, initial: Any, hook: IterationHook | None) -> SolveResult:
    """Stream the vertices in id order into iSAM2; each new vertex starts at its neighbour's estimate times the edge."""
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
                Z = _to_gtsam_pose(d, e.measurement)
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
        "lm", "gn", "dogleg" (batch, via :func:`estimation.solve.optimize`) or
        "isam2" (incremental, vertices streamed in id order).
    init
        "file", "odometry" or "chordal" (:func:`initial_estimate`); ignored if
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
    if optimizer not in (*OPTIMIZERS, "isam2"):
        raise InputError(
            f"unknown optimizer {optimizer!r}; expected one of {(*OPTIMIZERS, 'isam2')}", field="--optimizer"
        )
    if robust is not None and robust not in ROBUST_KERNELS:
        raise InputError(f"unknown robust kernel {robust!r}; expected one of {ROBUST_KERNELS}", field="--robust")
    if initial is None:
        initial, init_used = initial_estimate(graph, init)
    else:
        init_used = "given"
    ids = graph.vertex_ids()
    problem = build_graph(graph, initial, weights=weights, robust=robust, robust_param=robust_param)
    values0 = poses_to_values(graph.dim, {v: initial[v] for v in ids})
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
        initial={v: initial[v] for v in ids},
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
        values=res.values,
        problem=problem,
    )


def solve_and_certify(graph: PoseGraph, *, init: str = "chordal", **kwargs: Any) -> tuple[PoseGraphSolution, Any]:
    """Solve the SE-Sync problem (``weights="sesync"``) and certify it; if the certificate fails, retry once
    from the Shonan initialisation (certifiable rotation averaging), keeping the better certified answer.

    Returns ``(solution, certificate)`` (:class:`estimation.certify.Certificate`); the solution's
    ``init_method`` says which start won.
    """
    from calgraph.estimation.certify import certify

    sol = solve_posegraph(graph, init=init, weights="sesync", **kwargs)
    cert = certify(graph, sol.poses)
    if cert.certified is True or init == "shonan":
        return sol, cert
    retry = solve_posegraph(graph, init="shonan", weights="sesync", **kwargs)
    cert2 = certify(graph, retry.poses)
    if cert2.certified is True or retry.final_cost < sol.final_cost:
        retry.init_method = (
            f"{retry.init_method} (after {sol.init_method} gave an uncertified f = {sol.final_cost:.6g})"
        )
        return retry, cert2
    return sol, cert


def trajectory_positions(graph: PoseGraph, poses: dict[int, FloatArray]) -> FloatArray:
    """(n, 3) positions of the poses in id order (z = 0 in 2-D)."""
    ids = sorted(poses)
    P = np.stack([poses[v] for v in ids])
    if graph.dim == 2:
        return np.column_stack([P[:, :2], np.zeros(len(P))])
    return P[:, :3].copy()


OnIteration = Callable[[int, float, float], None]
