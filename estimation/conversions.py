"""The one place where numpy arrays become gtsam types and back.

Conventions: ``T_a_b`` is a 4x4 homogeneous transform that maps points from
frame b to frame a (``p_a = T_a_b @ p_b``). Metres and radians throughout.
The maths on numpy arrays (exp, log, inverse, errors) is in
:mod:`calgraph.estimation.geometry`.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "pose3_from_matrix",
    "matrix_from_pose3",
    "pose2_from_xytheta",
    "xytheta_from_pose2",
    "rot3_from_matrix",
]


def rot3_from_matrix(R: ArrayLike) -> Any:
    """gtsam.Rot3 from a (3, 3) rotation matrix."""
    return gtsam.Rot3(np.asarray(R, dtype=float))


def pose3_from_matrix(T: ArrayLike) -> Any:
    """gtsam.Pose3 from a (4, 4) transform (no validation; see :func:`~calgraph.estimation.geometry.as_transform`)."""
    return gtsam.Pose3(np.asarray(T, dtype=float))


def matrix_from_pose3(pose: Any) -> NDArray[np.float64]:
    """(4, 4) float64 array from a gtsam.Pose3."""
    return np.asarray(pose.matrix(), dtype=float)


def pose2_from_xytheta(xytheta: ArrayLike) -> Any:
    """gtsam.Pose2 from ``(x, y, theta)`` in metres and radians."""
    x, y, th = (float(v) for v in np.asarray(xytheta, dtype=float).reshape(3))
    return gtsam.Pose2(x, y, th)


def xytheta_from_pose2(pose: Any) -> NDArray[np.float64]:
    """``(x, y, theta)`` array from a gtsam.Pose2."""
    return np.array([pose.x(), pose.y(), pose.theta()], dtype=float)
