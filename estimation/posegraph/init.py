"""Initial estimates of a pose graph: the file, odometry (spanning tree), chordal relaxation, Shonan averaging.

:func:`initial_estimate` picks the method and never crashes: when gtsam throws, chordal falls back to
Shonan, and Shonan to odometry (the method string says which and why);
:func:`translations_given_rotations` is the linear least-squares translation step (SE-Sync weights).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import InputError, SolverError
from calgraph.estimation.posegraph.certificate import sesync_weights
from calgraph.estimation.posegraph.graph import (
    PoseGraph,
    observation_model,
    pose_from_matrix,
    pose_matrix,
    smallest_eigenvalues,
)
from calgraph.estimation.posegraph.options import INITIALISATIONS

# gtsam (and the gtsam problem helpers of .build) are imported where used: SE-Sync's chordal
# initialisation and the translation solve need only numpy and scipy, so the Riemannian Newton path
# never loads gtsam

__all__ = [
    "INITIALISATIONS",
    "init_fallback_warning",
    "initial_estimate",
    "initial_landmarks",
    "translations_given_rotations",
]

FloatArray = NDArray[np.float64]
#: what gtsam's C++ exceptions become in Python (std::out_of_range from ``map::at`` is an IndexError)
_GTSAM_ERRORS = (RuntimeError, IndexError, ValueError, TypeError, OverflowError)


def _gtsam_failure(call: str, exc: BaseException) -> str:
    """One line naming the gtsam call and its exception, e.g. ``lago.initialize: IndexError: map::at``."""
    text = " ".join(str(exc).split())[:200]
    return f"gtsam {call} raised {type(exc).__name__}: {text}"


def _odometry_chain(graph: PoseGraph) -> dict[int, FloatArray]:
    """Compose measurements along a spanning tree that prefers odometry edges (0-1 BFS).

    The root (the first fixed id, else the smallest id) sits at its file pose
    or at the identity. Composition uses gtsam's Pose2/Pose3 (exact group products).
    """
    from calgraph.estimation.posegraph.build import gtsam_poses, model_pose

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
    Zs = gtsam_poses(d, np.stack([e.measurement for e in graph.edges]))
    root_pose = (
        graph.poses[root] if root in graph.poses else (np.zeros(3) if d == 2 else np.array([0, 0, 0, 0, 0, 0, 1.0]))
    )
    T: dict[int, Any] = {root: gtsam_poses(d, root_pose[None])[0]}
    for u in order[1:]:
        k, p = parent[u]
        Z = Zs[k]
        T[u] = T[p].compose(Z) if graph.edges[k].i == p else T[p].compose(Z.inverse())
    return {v: model_pose(d, T[v]) for v in ids}


def _chordal(graph: PoseGraph) -> dict[int, FloatArray]:
    """gtsam's chordal relaxation: ``InitializePose3`` (3-D) or LAGO (2-D); raises SolverError if gtsam throws.

    LAGO (``gtsam.lago.initialize`` with its default odometric path) needs an edge between every
    pair of consecutive ids: on non-contiguous ids or a break in the odometry it throws
    ``IndexError: map::at``.
    """
    import gtsam

    from calgraph.estimation.posegraph.build import PRIOR_SIGMA, between_information_gtsam, gtsam_pose, values_to_poses

    d = graph.dim
    fg = gtsam.NonlinearFactorGraph()
    pd = smallest_eigenvalues(np.stack([e.information for e in graph.edges]))[1]
    for k, e in enumerate(graph.edges):
        info = between_information_gtsam(graph, e)
        if d == 3 and not pd[k]:  # an indefinite file block (read for --weights sesync): its diagonal blocks
            info = info * np.kron(np.eye(2), np.ones((3, 3)))
        # LAGO accepts only diagonal noise models: keep the diagonal there
        model = (
            gtsam.noiseModel.Diagonal.Precisions(np.diag(info).copy())
            if d == 2
            else gtsam.noiseModel.Gaussian.Information(info)
        )
        Z = gtsam_pose(d, e.measurement)
        fg.add((gtsam.BetweenFactorPose2 if d == 2 else gtsam.BetweenFactorPose3)(e.i, e.j, Z, model))
    root = min(graph.fixed) if graph.fixed else min(graph.vertex_ids())
    root_pose = graph.poses.get(root, np.zeros(3) if d == 2 else np.array([0, 0, 0, 0, 0, 0, 1.0]))
    prior = gtsam.noiseModel.Isotropic.Sigma(3 if d == 2 else 6, PRIOR_SIGMA)
    fg.add((gtsam.PriorFactorPose2 if d == 2 else gtsam.PriorFactorPose3)(root, gtsam_pose(d, root_pose), prior))
    try:
        values = gtsam.lago.initialize(fg) if d == 2 else gtsam.InitializePose3.initialize(fg)
    except _GTSAM_ERRORS as exc:
        raise SolverError(_gtsam_failure("lago.initialize" if d == 2 else "InitializePose3.initialize", exc)) from exc
    return values_to_poses(d, values, graph.vertex_ids())


def _chordal_sesync(graph: PoseGraph) -> dict[int, FloatArray]:
    """SE-Sync's chordal initialisation: rotations minimising ``sum_e kappa_e ||R_j - R_i R_ij||_F^2`` without
    the orthogonality constraint (one sparse linear solve, the d rows independent), the root fixed at its
    file orientation (or the identity), each block projected to SO(d) (SVD); then the translations
    (:func:`translations_given_rotations`). Exact on a noise-free graph; the weights of the SE-Sync objective.
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from calgraph.estimation.posegraph.certificate import rotations_translations

    d = graph.dim
    ids = graph.vertex_ids()
    index = {v: k for k, v in enumerate(ids)}
    n, m = len(ids), len(graph.edges)
    _, kappa = sesync_weights(graph)
    i = np.array([index[e.i] for e in graph.edges])
    j = np.array([index[e.j] for e in graph.edges])
    Rij, _ = rotations_translations(d, np.stack([e.measurement for e in graph.edges]))
    w = np.sqrt(kappa)
    # A (m d x n d): row (e, b): +w at column (j, b), -w R_ij[c, b] at column (i, c)  (r_j - r_i R_ij = 0)
    rows, cols, vals = [], [], []
    for b in range(d):
        rows.append(np.arange(m) * d + b)
        cols.append(j * d + b)
        vals.append(w)
        for c in range(d):
            rows.append(np.arange(m) * d + b)
            cols.append(i * d + c)
            vals.append(-w * Rij[:, c, b])
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m * d, n * d))
    root = min(graph.fixed) if graph.fixed else ids[0]
    R_root = pose_matrix(graph.poses[root])[:d, :d] if root in graph.poses else np.eye(d)
    r = index[root]
    free = np.array([k for k in range(n * d) if not r * d <= k < (r + 1) * d])
    N = (A.T @ A).tocsc()
    rhs = -(N[free][:, r * d : (r + 1) * d] @ R_root.T)  # the d rows of the unknown R's, as columns
    lu = spla.splu(
        N[free][:, free].tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
    )
    Y = np.zeros((n * d, d))
    Y[free] = lu.solve(np.asarray(rhs))
    Y[r * d : (r + 1) * d] = R_root.T
    blocks = Y.reshape(n, d, d).transpose(0, 2, 1)  # R_k = (rows of R_k)
    U, _, Vt = np.linalg.svd(blocks)
    D = np.ones((n, d))
    D[:, -1] = np.sign(np.linalg.det(U @ Vt))
    R = np.einsum("kab,kb,kbc->kac", U, D, Vt)
    return translations_given_rotations(graph, {v: R[k] for k, v in enumerate(ids)})


def translations_given_rotations(
    graph: PoseGraph,
    rotations: dict[int, FloatArray],
    *,
    root: int | None = None,
    t_root: FloatArray | None = None,
) -> dict[int, FloatArray]:
    """Model poses from fixed rotations ((d, d) each) and the translations minimising
    ``sum_e tau_e ||t_j - t_i - R_i t_ij||^2`` (linear least squares, SE-Sync weights); the ``root``
    (default: the smallest fixed id, else the smallest id) at ``t_root`` (default: its file position,
    else the origin).
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from calgraph.estimation.posegraph.certificate import rotations_translations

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
    if root is None:
        root = min(graph.fixed) if graph.fixed else ids[0]
    keep = np.array([k for k in range(n) if k != index[root]])
    if t_root is None:
        t_root = graph.poses[root][:d] if root in graph.poses else np.zeros(d)
    Ar = A[:, keep]
    b = rhs - np.asarray(A[:, [index[root]]].todense()) * t_root[None, :]
    N = (Ar.T @ Ar).tocsc()
    lu = spla.splu(N, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    sol = lu.solve(np.asarray(Ar.T @ b))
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


def _random_rotations(d: int, n: int, seed: int = 0) -> Any:
    """gtsam Values of ``n`` uniformly random Rot2/Rot3 at keys 0..n-1, from an explicit seed.

    gtsam's ``initializeRandomly`` draws from one process-wide generator, so its start (and
    Shonan's answer) would depend on how many Shonan runs came before in the process.
    """
    import gtsam

    rng = np.random.default_rng(seed)
    v = gtsam.Values()
    if d == 2:
        for k, th in enumerate(rng.uniform(-np.pi, np.pi, n).tolist()):
            v.insert(k, gtsam.Rot2.fromAngle(th))
    else:
        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        for k, (w, x, y, z) in enumerate(q.tolist()):
            v.insert(k, gtsam.Rot3.Quaternion(w, x, y, z))
    return v


def _shonan(graph: PoseGraph) -> dict[int, FloatArray]:
    """Shonan rotation averaging (Dellaert et al., ECCV 2020; certifiable) with SE-Sync rotation weights,
    then the translations by linear least squares. Raises SolverError if gtsam throws.

    gtsam's Shonan needs keys 0..n-1, so the ids are renumbered in sorted order (any ids work).
    """
    import gtsam

    from calgraph.estimation.posegraph.build import gtsam_pose

    d = graph.dim
    _, kappa = sesync_weights(graph)
    ids = graph.vertex_ids()
    index = {v: k for k, v in enumerate(ids)}
    facs = []
    for k, e in enumerate(graph.edges):
        model = gtsam.noiseModel.Isotropic.Precision(3 if d == 2 else 6, 2.0 * kappa[k])
        Z = gtsam_pose(d, e.measurement)
        Between = gtsam.BetweenFactorPose2 if d == 2 else gtsam.BetweenFactorPose3
        facs.append(Between(index[e.i], index[e.j], Z, model))
    try:
        if d == 2:
            sh: Any = gtsam.ShonanAveraging2(
                facs, gtsam.ShonanAveragingParameters2(gtsam.LevenbergMarquardtParams.CeresDefaults())
            )
        else:
            sh = gtsam.ShonanAveraging3(
                facs, gtsam.ShonanAveragingParameters3(gtsam.LevenbergMarquardtParams.CeresDefaults())
            )
        rots, _ = sh.run(_random_rotations(d, len(ids)), d, 10)
    except _GTSAM_ERRORS as exc:
        raise SolverError(_gtsam_failure(f"ShonanAveraging{d}", exc)) from exc
    R = {}
    for v in ids:
        if d == 2:
            th = rots.atRot2(index[v]).theta()
            R[v] = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        else:
            R[v] = rots.atRot3(index[v]).matrix()
    # remove the global-rotation gauge: the root keeps its file orientation (or the identity)
    root = min(graph.fixed) if graph.fixed else graph.vertex_ids()[0]
    R_root = pose_matrix(graph.poses[root])[:d, :d] if root in graph.poses else np.eye(d)
    G = R_root @ R[root].T
    return translations_given_rotations(graph, {v: G @ Rv for v, Rv in R.items()})


def initial_estimate(
    graph: PoseGraph, method: str = "file", *, weights: str = "file"
) -> tuple[dict[int, FloatArray], str]:
    """Initial poses and the method actually used.

    ``"file"``: the file's vertices (falls back to ``"odometry"`` when the
    file has none); ``"odometry"``: composition along a spanning tree that
    prefers odometry edges; ``"chordal"``: gtsam's chordal relaxation
    (``InitializePose3`` in 3-D, LAGO in 2-D); ``"shonan"``: certifiable
    Shonan rotation averaging (gtsam ``ShonanAveraging2/3``) plus linear
    least-squares translations. With ``weights="sesync"``, ``"chordal"`` is SE-Sync's own chordal
    initialisation (the relaxation of the SE-Sync objective, one sparse solve, :func:`_chordal_sesync`).

    Never raises for a gtsam failure: chordal falls back to Shonan, Shonan to
    odometry; the method string then names the method used and why, e.g.
    ``"shonan (chordal failed: gtsam lago.initialize raised IndexError: map::at)"``.
    """
    if method not in INITIALISATIONS:
        raise InputError(f"unknown initialisation {method!r}; expected one of {INITIALISATIONS}", field="--init")
    if method == "file":
        if graph.poses and all(v in graph.poses for v in graph.vertex_ids()):
            return {v: graph.poses[v] for v in graph.vertex_ids()}, "file"
        return _odometry_chain(graph), "odometry (file has no vertices)"
    if method == "odometry":
        return _odometry_chain(graph), "odometry"
    if len(graph.edges) == len(graph.vertex_ids()) - 1:  # connected (validated) with n - 1 edges: a tree
        return _odometry_chain(
            graph
        ), f"odometry (the edges form a tree: composing them is exact, as {method} would be)"
    reasons: list[str] = []
    for m in ("chordal", "shonan")[("chordal", "shonan").index(method) :]:
        try:
            if m == "chordal" and weights == "sesync" and graph.pose_only:
                try:
                    poses = _chordal_sesync(graph)
                except (RuntimeError, np.linalg.LinAlgError) as exc:
                    raise SolverError(f"SE-Sync chordal relaxation failed: {exc}") from exc
            elif m == "chordal":
                poses = _chordal(graph)
            else:
                poses = _shonan(graph)
        except SolverError as exc:
            reasons.append(f"{m} failed: {exc}")
            continue
        return poses, f"{m} ({'; '.join(reasons)})" if reasons else m
    return _odometry_chain(graph), f"odometry ({'; '.join(reasons)})"


def init_fallback_warning(requested: str, used: str) -> str | None:
    """The one-line warning when :func:`initial_estimate` fell back from a failing ``requested`` method, else None."""
    if "failed:" not in used:
        return None
    return f"warning: --init {requested} fell back to {used}"


def initial_landmarks(
    graph: PoseGraph, poses: dict[int, FloatArray], *, use_file: bool = True
) -> dict[int, FloatArray]:
    """Initial landmark positions (world frame): the file's (``use_file``), else each landmark's first
    observation seen from its pose in ``poses`` (as gtsam's load2D initialises them)."""
    out: dict[int, FloatArray] = {}
    if use_file:
        out.update({k: np.asarray(v, dtype=float) for k, v in graph.landmarks.items()})
    d = graph.dim
    for o in graph.observations:
        if o.landmark in out:
            continue
        kind, z, _ = observation_model(o)
        local = np.array([z[1] * np.cos(z[0]), z[1] * np.sin(z[0])]) if kind == "bearing_range" else z
        T = pose_matrix(poses[o.pose])
        if o.offset is not None:
            T = T @ pose_matrix(graph.offsets[o.offset])
        out[o.landmark] = T[:d, :d] @ local + T[:d, d]
    return out
