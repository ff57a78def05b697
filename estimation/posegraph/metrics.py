"""Trajectory error metrics (ATE, RPE) and marginal covariances for pose graphs.

ATE/RPE follow Sturm et al., "A benchmark for the evaluation of RGB-D SLAM
systems", IROS 2012 (Sec. VI): ATE is the RMSE of position differences after
aligning the estimate to the ground truth (Umeyama 1991, rigid or with scale);
RPE compares relative motions ``(Q_i^-1 Q_{i+delta})^-1 (P_i^-1 P_{i+delta})``
and needs no alignment.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import rotation_angle, umeyama
from calgraph.estimation.posegraph.graph import pose_matrix

__all__ = ["TrajectoryError", "as_transforms", "ate", "rpe", "marginal_covariances"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TrajectoryError:
    """Error statistics (metres, or radians for rotations): RMSE, mean, median, max, and the alignment used."""

    rmse: float
    mean: float
    median: float
    max: float
    rot_rmse_rad: float
    T_gt_est: FloatArray
    scale: float

    @property
    def rot_rmse_deg(self) -> float:
        return float(np.degrees(self.rot_rmse_rad))


def as_transforms(poses: ArrayLike | dict[int, Any]) -> FloatArray:
    """(n, 4, 4) SE(3) transforms from model poses (n, 3) / (n, 7), a dict id -> pose (id order) or (n, 4, 4)."""
    if isinstance(poses, dict):
        poses = np.stack([np.asarray(poses[k], dtype=float) for k in sorted(poses)])
    P = np.asarray(poses, dtype=float)
    if P.ndim == 3 and P.shape[1:] == (4, 4):
        return P.copy()
    if P.ndim != 2 or P.shape[1] not in (3, 7):
        raise InputError(f"expected poses (n, 3), (n, 7) or (n, 4, 4), got {P.shape}", field="poses")
    out = np.tile(np.eye(4), (len(P), 1, 1))
    for k, p in enumerate(P):
        M = pose_matrix(p)
        if P.shape[1] == 3:
            out[k, :2, :2] = M[:2, :2]
            out[k, :2, 3] = M[:2, 2]
        else:
            out[k] = M
    return out


def _stats(err: FloatArray, rot: FloatArray, T: FloatArray, s: float) -> TrajectoryError:
    return TrajectoryError(
        float(np.sqrt(np.mean(err**2))),
        float(np.mean(err)),
        float(np.median(err)),
        float(np.max(err)),
        float(np.sqrt(np.mean(rot**2))),
        T,
        s,
    )


def ate(
    estimate: ArrayLike | dict[int, Any], ground_truth: ArrayLike | dict[int, Any], *, align: str = "se3"
) -> TrajectoryError:
    """Absolute trajectory error of ``estimate`` against ``ground_truth`` (same length, corresponding poses).

    ``align``: "se3" (rigid Umeyama), "sim3" (with scale, for monocular
    estimates) or "none". The rotation RMSE is of ``angle(R_gt^T R_align R_est)``.
    """
    E, G = as_transforms(estimate), as_transforms(ground_truth)
    if E.shape != G.shape:
        raise InputError(f"estimate has {len(E)} poses, ground truth {len(G)}", field="ground_truth")
    if align == "none":
        T, s = np.eye(4), 1.0
    elif align in ("se3", "sim3"):
        planar = np.allclose(E[:, 2, 3], 0) and np.allclose(G[:, 2, 3], 0)
        sl = slice(0, 2) if planar else slice(0, 3)
        a = umeyama(G[:, sl, 3], E[:, sl, 3], with_scale=align == "sim3")
        T, s = a.T_a_b, a.scale
    else:
        raise InputError(f"unknown alignment {align!r}; expected se3, sim3 or none", field="align")
    p = s * (E[:, :3, 3] @ T[:3, :3].T) + T[:3, 3]
    err = np.linalg.norm(p - G[:, :3, 3], axis=1)
    rot = np.array([rotation_angle(g[:3, :3].T @ T[:3, :3] @ e[:3, :3]) for g, e in zip(G, E, strict=True)])
    return _stats(err, rot, T, s)


def rpe(
    estimate: ArrayLike | dict[int, Any], ground_truth: ArrayLike | dict[int, Any], *, delta: int = 1
) -> TrajectoryError:
    """Relative pose error over ``delta`` steps: translation (m) and rotation (rad) statistics."""
    E, G = as_transforms(estimate), as_transforms(ground_truth)
    if E.shape != G.shape or len(E) <= delta:
        raise InputError(f"need equally long trajectories longer than delta={delta}", field="ground_truth")
    inv = np.linalg.inv
    rel = [inv(inv(G[i]) @ G[i + delta]) @ (inv(E[i]) @ E[i + delta]) for i in range(len(E) - delta)]
    err = np.array([np.linalg.norm(r[:3, 3]) for r in rel])
    rot = np.array([rotation_angle(r[:3, :3]) for r in rel])
    return _stats(err, rot, np.eye(4), 1.0)


def marginal_covariances(graph: Any, values: Any, keys: list[int]) -> dict[int, FloatArray]:
    """Marginal covariances of the poses ``keys`` at ``values`` (gtsam.Marginals, Cholesky).

    In gtsam's tangent order: Pose2 ``(x, y, theta)``; Pose3 ``(rx, ry, rz, x, y, z)``
    (rotation first, body frame). The graph must be gauge-fixed (have a prior).
    """
    m = gtsam.Marginals(graph, values)
    return {k: np.asarray(m.marginalCovariance(int(k)), dtype=float) for k in keys}
