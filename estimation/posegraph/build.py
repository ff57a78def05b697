"""A pose graph as a gtsam problem: model poses <-> gtsam Pose2/Pose3 and Values, the factor graph.

The in-memory model is :class:`calgraph.estimation.posegraph.graph.PoseGraph`
(numpy at the API edge); this module turns it into a gtsam ``NonlinearFactorGraph``
and ``Values`` and back.

Objectives
----------
- ``weights="file"``: ``0.5 * sum_e r_e^T I_e r_e`` with gtsam's
  ``BetweenFactorPose2/3`` residual ``r_e = Log(Z_ij^-1 T_i^-1 T_j)``. The
  file's 3-D information is in g2o order (translation, rotation); gtsam's
  Pose3 tangent is (rotation, translation), so it is permuted
  ``P I P^T`` with ``P`` swapping the two 3-blocks.
- ``weights="sesync"``: exactly the SE-Sync objective (see
  :mod:`calgraph.estimation.posegraph.certificate`) as gtsam ``FrobeniusBetweenFactorPose2/3``
  (residual ``vec(T_i Z_ij - T_j)`` of the homogeneous matrices) with a
  diagonal noise model putting weight ``2 kappa`` on rotation entries and
  ``2 tau`` on translation entries, so that ``graph.error == f_SE-Sync``
  (gtsam's 0.5 cancels the 2).

Gauge: the fixed ids (g2o ``FIX``), or the smallest id if none (and the graph has
no pose prior), get a ``PriorFactor`` at their initial pose (sigma 1e-6); it costs
nothing at the optimum because the objective is invariant to a global rigid motion.

Landmarks (``weights="file"`` only) are gtsam Point2/Point3 variables at keys ``L(id)``
(:func:`~calgraph.estimation.posegraph.graph.landmark_key`). A position observation
(``EDGE_SE2_XY``, ``LANDMARK2``, ``LANDMARK``, ``EDGE_SE3_TRACKXYZ``) is the factor
``r = T_world_sensor^-1 l - z`` with the file's information (``T_world_sensor = T_world_i``,
times the ``PARAMS_SE3OFFSET`` of the line in 3-D), a bearing-range line (``BR``) gtsam's
``BearingRangeFactor2D`` with the line's sigmas; pose priors (``EDGE_SE3_PRIOR``,
``EDGE_PRIOR_SE2``) gtsam ``PriorFactor`` s (a prior on ``T_world_i T_offset`` is the prior
``Z T_offset^-1`` on ``T_world_i`` with the information moved through the offset's adjoint).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.posegraph.certificate import sesync_weights
from calgraph.estimation.posegraph.graph import (
    Edge,
    Observation,
    PoseGraph,
    Prior,
    check_information,
    check_pose_only,
    landmark_key,
    observation_model,
)
from calgraph.estimation.posegraph.options import WEIGHTS
from calgraph.estimation.robust import m_estimator

__all__ = [
    "GtsamProblem",
    "PRIOR_SIGMA",
    "WEIGHTS",
    "between_information_gtsam",
    "build_graph",
    "gtsam_pose",
    "gtsam_poses",
    "landmark_factor",
    "landmarks_to_values",
    "model_pose",
    "prior_factor",
    "values_to_landmarks",
    "poses_to_values",
    "values_to_poses",
]

FloatArray = NDArray[np.float64]
#: sigma of the gauge priors (m, rad)
PRIOR_SIGMA = 1e-6
_PERM3 = np.array([3, 4, 5, 0, 1, 2])


def between_information_gtsam(graph: PoseGraph, edge: Edge) -> FloatArray:
    """An edge's information in gtsam's tangent order (2-D unchanged; 3-D rotation first)."""
    if graph.dim == 2:
        return edge.information
    return edge.information[np.ix_(_PERM3, _PERM3)]


def gtsam_pose(dim: int, p: FloatArray) -> Any:
    """gtsam Pose2/Pose3 of a (3,) / (7,) model pose (the quaternion normalised)."""
    if dim == 2:
        return gtsam.Pose2(float(p[0]), float(p[1]), float(p[2]))
    q = np.asarray(p[3:], dtype=float)
    q = q / np.linalg.norm(q)  # gtsam's Rot3.Quaternion does not normalise
    return gtsam.Pose3(gtsam.Rot3.Quaternion(q[3], q[0], q[1], q[2]), np.asarray(p[:3], dtype=float))


def gtsam_poses(dim: int, P: FloatArray) -> list[Any]:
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
    for k, pose in zip(keys, gtsam_poses(dim, np.stack([poses[k] for k in keys])), strict=True):
        v.insert(int(k), pose)
    return v


def model_pose(dim: int, P: Any) -> FloatArray:
    """Model pose of a gtsam Pose2/Pose3: (3,) ``(x, y, theta)`` or (7,) ``(x, y, z, qx, qy, qz, qw)``."""
    if dim == 2:
        return np.array([P.x(), P.y(), P.theta()])
    q = P.rotation().toQuaternion()
    return np.concatenate([P.translation(), [q.x(), q.y(), q.z(), q.w()]])


def values_to_poses(dim: int, values: Any, ids: list[int]) -> dict[int, FloatArray]:
    """Model poses (2-D ``(x, y, theta)``, 3-D ``(x, y, z, qx, qy, qz, qw)``) of ``ids`` from gtsam.Values."""
    out: dict[int, FloatArray] = {}
    for k in ids:
        out[k] = model_pose(dim, values.atPose2(int(k)) if dim == 2 else values.atPose3(int(k)))
    return out


def landmarks_to_values(values: Any, landmarks: dict[int, FloatArray]) -> Any:
    """Insert landmark positions ((2,) / (3,)) at keys ``L(id)`` into ``values``; returns it."""
    for lid, x in landmarks.items():
        values.insert(landmark_key(lid), np.asarray(x, dtype=float))
    return values


def values_to_landmarks(dim: int, values: Any, ids: list[int]) -> dict[int, FloatArray]:
    """Landmark positions of ``ids`` from gtsam.Values (keys ``L(id)``)."""
    at = values.atPoint2 if dim == 2 else values.atPoint3
    return {k: np.asarray(at(landmark_key(k)), dtype=float).copy() for k in ids}


def _position_factor(dim: int, pose_key: int, point_key: int, z: FloatArray, model: Any, offset: Any) -> Any:
    """``r = (T_world_i T_offset)^-1 l - z`` as a gtsam CustomFactor (analytic Jacobians)."""
    z = np.asarray(z, dtype=float)
    R_off = None if offset is None else offset.rotation().matrix()
    t_off = None if offset is None else offset.translation()
    n = 3 if dim == 2 else 6

    def error(this: Any, values: Any, H: Any) -> FloatArray:
        T = values.atPose2(pose_key) if dim == 2 else values.atPose3(pose_key)
        lm = values.atPoint2(point_key) if dim == 2 else values.atPoint3(point_key)
        Hp = np.zeros((dim, n), order="F")
        Hl = np.zeros((dim, dim), order="F")
        q = T.transformTo(lm, Hp, Hl)
        if R_off is not None:
            q = R_off.T @ (q - t_off)
            Hp, Hl = R_off.T @ Hp, R_off.T @ Hl
        if H is not None:
            H[0] = Hp
            H[1] = Hl
        return np.asarray(q - z, dtype=float)

    return gtsam.CustomFactor(model, [pose_key, point_key], error)


def landmark_factor(graph: PoseGraph, obs: Observation, robust: str | None = None, param: float | None = None) -> Any:
    """The gtsam factor of one observation (module docstring); ``robust`` wraps its noise model."""
    kind, z, w = observation_model(obs)
    d = graph.dim
    if kind == "bearing_range":
        base = gtsam.noiseModel.Diagonal.Sigmas(w)
    else:
        base = gtsam.noiseModel.Gaussian.Information(w)
    model = gtsam.noiseModel.Robust.Create(m_estimator(robust, param), base) if robust else base
    lk = landmark_key(obs.landmark)
    if kind == "bearing_range":
        return gtsam.BearingRangeFactor2D(obs.pose, lk, gtsam.Rot2.fromAngle(float(z[0])), float(z[1]), model)
    offset = None
    if obs.offset is not None:
        T = gtsam_pose(3, graph.offsets[obs.offset])
        offset = None if T.equals(gtsam.Pose3(), 0.0) else T
    return _position_factor(d, obs.pose, lk, z, model, offset)


def prior_factor(graph: PoseGraph, prior: Prior) -> Any:
    """The gtsam ``PriorFactorPose2/3`` of a pose prior (module docstring)."""
    d = graph.dim
    Z = gtsam_pose(d, prior.measurement)
    info = prior.information if d == 2 else prior.information[np.ix_(_PERM3, _PERM3)]
    if d == 3 and prior.offset is not None:
        T_off = gtsam_pose(3, graph.offsets[prior.offset])
        Z = Z.compose(T_off.inverse())
        A_inv = np.linalg.inv(T_off.AdjointMap())
        info = A_inv.T @ info @ A_inv
    model = gtsam.noiseModel.Gaussian.Information(0.5 * (info + info.T))
    return (gtsam.PriorFactorPose2 if d == 2 else gtsam.PriorFactorPose3)(prior.pose, Z, model)


@dataclass
class GtsamProblem:
    """A pose graph as gtsam objects.

    ``graph`` holds the edge factors first (factor ``k`` is ``edges[k]``), then the
    observations' and the pose priors' factors, then the gauge priors; ``edge_graph``
    holds all but the gauge priors (its error is the reported cost).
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
    if weights == "sesync":
        check_pose_only(graph, "the SE-Sync objective (--weights sesync)")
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
    Zs = gtsam_poses(d, np.stack([e.measurement for e in graph.edges])) if graph.edges else []
    if weights == "file" and graph.edges:
        infos = np.stack([e.information for e in graph.edges])
        check_information(infos, [e.line for e in graph.edges], graph.source)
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
    kern_all = robust if robust not in (None, "gnc") else None
    for o in graph.observations:
        fg.add(landmark_factor(graph, o, kern_all, robust_param))
    for pr in graph.priors:
        fg.add(prior_factor(graph, pr))
    edge_graph = gtsam.NonlinearFactorGraph(fg)
    if anchors is None:
        if graph.fixed:
            anchors = sorted(graph.fixed)
        else:
            anchors = [] if graph.priors else [min(graph.vertex_ids())]
    prior_model = gtsam.noiseModel.Isotropic.Sigma(3 if d == 2 else 6, PRIOR_SIGMA)
    for a in anchors:
        P = gtsam_pose(d, initial[a])
        fg.add((gtsam.PriorFactorPose2 if d == 2 else gtsam.PriorFactorPose3)(a, P, prior_model))
    return GtsamProblem(fg, edge_graph, len(graph.edges), list(anchors), weights)
