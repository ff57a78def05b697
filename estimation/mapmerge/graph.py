"""The factor graph of ``T_a_b`` and the common points (landmarks in A's frame), its solve and marginals."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import as_transform, transform_from_rt
from calgraph.estimation.mapmerge.config import ROBUST_KERNELS, FloatArray, IntArray
from calgraph.estimation.mapmerge.localmap import LocalMap
from calgraph.estimation.mapmerge.overlap import _lambda_max
from calgraph.estimation.robust import robust_noise
from calgraph.estimation.solve import SolveResult, optimize

__all__ = ["ROBUST_KERNELS", "TransformEstimate", "estimate_transform"]

#: the kernels of :mod:`calgraph.estimation.robust` this estimator accepts ("none": plain least squares)


@dataclass(frozen=True)
class TransformEstimate:
    """Factor-graph estimate of ``T_a_b`` and of the common points (landmarks, in A's frame).

    ``covariance`` is the marginal of ``T_a_b`` in gtsam's tangent space
    (Pose3: rotation rad then translation m, 6x6; Pose2: x, y m then theta rad, 3x3);
    ``sigma_rot_deg`` / ``sigma_trans_m`` are the 1-sigma of its largest rotation /
    translation axis. ``landmarks`` (M, 3), ``landmark_covariances`` (M, 3, 3).
    """

    T_a_b: FloatArray
    covariance: FloatArray
    sigma_rot_deg: float
    sigma_trans_m: float
    landmarks: FloatArray
    landmark_covariances: FloatArray
    solve: SolveResult
    planar: bool
    robust: str


def _noise(C: FloatArray, robust: str, k: float) -> Any:
    return robust_noise(gtsam.noiseModel.Gaussian.Covariance(np.ascontiguousarray(C)), robust, k)


def _pose_point_error(meas: FloatArray, planar: bool, this: Any, values: Any, H: Any) -> FloatArray:
    """Residual ``T_a_b^{-1} L - b`` of a map-B point (gtsam ``transformTo`` with its Jacobians)."""
    k0, k1 = this.keys()[0], this.keys()[1]
    if planar:
        pose, pt = values.atPose2(k0), values.atPoint2(k1)
        H1, H2 = np.zeros((2, 3), order="F"), np.zeros((2, 2), order="F")
    else:
        pose, pt = values.atPose3(k0), values.atPoint3(k1)
        H1, H2 = np.zeros((3, 6), order="F"), np.zeros((3, 3), order="F")
    e = pose.transformTo(pt, H1, H2) - meas
    if H is not None:
        H[0] = H1
        H[1] = H2
    return e


def _build_graph(
    map_a: LocalMap,
    map_b: LocalMap,
    matches: IntArray,
    planar: bool,
    robust: str,
    k: float,
    Ca: FloatArray,
    Cb: FloatArray,
) -> Any:
    X = gtsam.symbol_shorthand.X(0)
    L = gtsam.symbol_shorthand.L
    dim = 2 if planar else 3
    graph = gtsam.NonlinearFactorGraph()
    for n, (i, j) in enumerate(matches):
        pa = map_a.points[i, :dim].copy()
        pb = map_b.points[j, :dim].copy()
        if planar:
            graph.add(gtsam.PriorFactorPoint2(L(n), pa, _noise(Ca[i, :2, :2], robust, k)))
        else:
            graph.add(gtsam.PriorFactorPoint3(L(n), pa, _noise(Ca[i], robust, k)))
        graph.add(
            gtsam.CustomFactor(_noise(Cb[j, :dim, :dim], robust, k), [X, L(n)], partial(_pose_point_error, pb, planar))
        )
    return graph


def estimate_transform(
    map_a: LocalMap,
    map_b: LocalMap,
    matches: ArrayLike,
    T_init: ArrayLike,
    *,
    robust: str = "huber",
    robust_k: float = 3.0,
    planar: bool | None = None,
    method: str = "lm",
) -> TransformEstimate:
    """Least-squares ``T_a_b`` and landmarks from matched points, as a factor graph.

    For each match ``(i, j)`` a landmark ``L`` in A's frame has the factors
    ``a_i - L ~ N(0, C_a_i)`` and ``T_a_b^{-1} L - b_j ~ N(0, C_b_j)`` with the
    maps' full stereo covariances, each wrapped in a robust kernel (Huber or
    Cauchy with threshold ``robust_k`` on the whitened residual norm).

    Raises
    ------
    DegenerateError
        Fewer than 3 (planar: 2) matches, or collinear common points.
    """
    M = np.asarray(matches, dtype=np.int64).reshape(-1, 2)
    planar = bool(map_a.planar and map_b.planar) if planar is None else planar
    if robust not in ROBUST_KERNELS:
        raise InputError(f"expected one of {ROBUST_KERNELS}, got {robust!r}", field="robust")
    dim = 2 if planar else 3
    if len(M) < dim + (0 if planar else 0) or len(M) < 2:
        raise DegenerateError("the transform T_a_b", f"too few common points ({len(M)}; at least {dim} needed)")
    _check_not_collinear(map_a.points[M[:, 0], :dim])
    T0 = as_transform(T_init, field="T_init")
    Ca, Cb = map_a.covariances(), map_b.covariances()
    graph = _build_graph(map_a, map_b, M, planar, robust, robust_k, Ca, Cb)
    X = gtsam.symbol_shorthand.X(0)
    L = gtsam.symbol_shorthand.L
    init = gtsam.Values()
    if planar:
        init.insert(X, gtsam.Pose2(float(T0[0, 3]), float(T0[1, 3]), float(np.arctan2(T0[1, 0], T0[0, 0]))))
    else:
        init.insert(X, gtsam.Pose3(T0))
    for n, (i, _j) in enumerate(M):
        if planar:
            init.insert(L(n), map_a.points[i, :2].copy())
        else:
            init.insert(L(n), map_a.points[i].copy())
    res = optimize(graph, init, method=method)
    marg = gtsam.Marginals(graph, res.values)
    cov = np.asarray(marg.marginalCovariance(X))
    if planar:
        p = res.values.atPose2(X)
        T = transform_from_rt(
            np.array(
                [[np.cos(p.theta()), -np.sin(p.theta()), 0], [np.sin(p.theta()), np.cos(p.theta()), 0], [0, 0, 1.0]]
            ),
            [p.x(), p.y(), 0.0],
        )
        s_rot = float(np.rad2deg(np.sqrt(cov[2, 2])))
        s_tr = float(np.sqrt(_lambda_max(cov[:2, :2])))
        lms = np.array([np.append(res.values.atPoint2(L(n)), 0.0) for n in range(len(M))])
        lcov = np.zeros((len(M), 3, 3))
        for n in range(len(M)):
            lcov[n, :2, :2] = marg.marginalCovariance(L(n))
    else:
        T = np.asarray(res.values.atPose3(X).matrix())
        s_rot = float(np.rad2deg(np.sqrt(_lambda_max(cov[:3, :3]))))
        s_tr = float(np.sqrt(_lambda_max(cov[3:, 3:])))
        lms = np.array([res.values.atPoint3(L(n)) for n in range(len(M))])
        lcov = np.array([marg.marginalCovariance(L(n)) for n in range(len(M))])
    return TransformEstimate(T, cov, s_rot, s_tr, lms, lcov, res, planar, robust)


def _check_not_collinear(P: FloatArray) -> None:
    c = P - P.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    if len(s) < 2 or s[1] <= 1e-6 * max(s[0], 1e-12) or s[1] < 1e-6:
        raise DegenerateError("the rotation of T_a_b", "the common points are collinear (or coincide)")
