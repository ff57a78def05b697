"""The one place where numpy arrays become gtsam types and back.

Conventions: ``T_a_b`` is a 4x4 homogeneous transform that maps points from
frame b to frame a (``p_a = T_a_b @ p_b``). Metres and radians throughout.
Quaternions at the API edges are ``(w, x, y, z)`` unless a name says
``xyzw``. Six-vector pose errors are ordered rotation first, then
translation, as in gtsam's ``Pose3`` tangent space.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError

__all__ = [
    "as_transform",
    "as_rotation",
    "pose3_from_matrix",
    "matrix_from_pose3",
    "pose2_from_xytheta",
    "xytheta_from_pose2",
    "rot3_from_matrix",
    "quat_wxyz_from_matrix",
    "matrix_from_quat_wxyz",
    "transform_from_rt",
    "invert_transform",
    "rotation_angle",
    "twist_from_transform",
    "transform_from_twist",
]

_ORTHO_TOL = 1e-6


def as_rotation(R: ArrayLike, *, field: str = "rotation", tol: float = _ORTHO_TOL) -> NDArray[np.float64]:
    """Validate a 3x3 rotation matrix.

    Parameters
    ----------
    R
        (3, 3) array.
    field
        Name used in the error message.
    tol
        Allowed deviation of ``R.T @ R`` from identity and of ``det(R)`` from 1.

    Returns
    -------
    (3, 3) float64 array, re-orthonormalised by SVD (the change is below ``tol``).

    Raises
    ------
    InputError
        Wrong shape, non-finite entries, not orthonormal, or a reflection.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise InputError(f"expected a 3x3 rotation, got shape {R.shape}", field=field)
    if not np.all(np.isfinite(R)):
        raise InputError("rotation has non-finite entries", field=field)
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > tol:
        raise InputError(f"rotation is not orthonormal (max |R^T R - I| = {err:.2e} > {tol:.0e})", field=field)
    if np.linalg.det(R) < 0:
        raise InputError("rotation has determinant -1 (a reflection)", field=field)
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def as_transform(T: ArrayLike, *, field: str = "transform", tol: float = _ORTHO_TOL) -> NDArray[np.float64]:
    """Validate a 4x4 homogeneous rigid transform.

    Returns a (4, 4) float64 copy whose rotation block is exactly orthonormal.
    Raises :class:`InputError` naming ``field`` when the shape, the last row,
    finiteness or the rotation block is wrong.
    """
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise InputError(f"expected a 4x4 transform, got shape {T.shape}", field=field)
    if not np.all(np.isfinite(T)):
        raise InputError("transform has non-finite entries (NaN or inf)", field=field)
    if np.abs(T[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > tol:
        raise InputError(f"last row must be [0, 0, 0, 1], got {T[3].tolist()}", field=field)
    out = np.eye(4)
    out[:3, :3] = as_rotation(T[:3, :3], field=field, tol=tol)
    out[:3, 3] = T[:3, 3]
    return out


def transform_from_rt(R: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
    """Build a (4, 4) transform from a (3, 3) rotation and a (3,) translation."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def invert_transform(T: ArrayLike) -> NDArray[np.float64]:
    """Inverse of a (4, 4) rigid transform: ``T_b_a`` from ``T_a_b``."""
    T = np.asarray(T, dtype=float)
    R = T[:3, :3]
    return transform_from_rt(R.T, -R.T @ T[:3, 3])


def rotation_angle(R: ArrayLike) -> float:
    """Geodesic angle (radians) of a (3, 3) rotation, robust near 0 and pi."""
    R = np.asarray(R, dtype=float)
    c = (np.trace(R) - 1.0) / 2.0
    s = np.linalg.norm(np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])) / 2.0
    return float(np.arctan2(s, np.clip(c, -1.0, 1.0)))


def pose_error(T_est: ArrayLike, T_true: ArrayLike) -> tuple[float, float]:
    """(rotation error in radians, translation error in metres) of a (4, 4) estimate against the truth.

    The rotation error is the angle of ``R_true^T R_est``; the translation error is
    ``||t_est - t_true||``.
    """
    E = np.asarray(T_est, dtype=float)
    G = np.asarray(T_true, dtype=float)
    return rotation_angle(G[:3, :3].T @ E[:3, :3]), float(np.linalg.norm(E[:3, 3] - G[:3, 3]))


def planar_pose_matrix(xyyaw: ArrayLike) -> NDArray[np.float64]:
    """(4, 4) transform of a planar pose ``(x, y, yaw)`` (z up)."""
    x, y, th = (float(v) for v in np.asarray(xyyaw, dtype=float).reshape(3))
    c, s = np.cos(th), np.sin(th)
    return transform_from_rt(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), [x, y, 0.0])


def planar_pose_from_matrix(T: ArrayLike) -> NDArray[np.float64]:
    """``(x, y, yaw)`` of a (4, 4) transform (its projection onto the floor plane)."""
    T = np.asarray(T, dtype=float)
    return np.array([T[0, 3], T[1, 3], np.arctan2(T[1, 0], T[0, 0])])


def compose_planar(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """``a * b`` for planar poses ``(x, y, yaw)``."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c, s = np.cos(a[2]), np.sin(a[2])
    yaw = np.arctan2(np.sin(a[2] + b[2]), np.cos(a[2] + b[2]))
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], yaw])


def relative_planar(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """``a^-1 * b`` for planar poses ``(x, y, yaw)``."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c, s = np.cos(a[2]), np.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    yaw = np.arctan2(np.sin(b[2] - a[2]), np.cos(b[2] - a[2]))
    return np.array([c * dx + s * dy, -s * dx + c * dy, yaw])


def rot3_from_matrix(R: ArrayLike) -> Any:
    """gtsam.Rot3 from a (3, 3) rotation matrix."""
    return gtsam.Rot3(np.asarray(R, dtype=float))


def pose3_from_matrix(T: ArrayLike) -> Any:
    """gtsam.Pose3 from a (4, 4) transform (no validation; see :func:`as_transform`)."""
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


def quat_wxyz_from_matrix(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` from a (3, 3) rotation."""
    q = gtsam.Rot3(np.asarray(R, dtype=float)).toQuaternion()
    out = np.array([q.w(), q.x(), q.y(), q.z()], dtype=float)
    return out if out[0] >= 0 else -out


def matrix_from_quat_wxyz(q: ArrayLike) -> NDArray[np.float64]:
    """(3, 3) rotation from a quaternion ``(w, x, y, z)``; normalised first.

    Raises :class:`InputError` for a zero or non-finite quaternion.
    """
    q = np.asarray(q, dtype=float).reshape(4)
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n < 1e-12:
        raise InputError(f"quaternion {q.tolist()} has no direction", field="quaternion")
    w, x, y, z = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def twist_from_transform(T: ArrayLike) -> NDArray[np.float64]:
    """SE(3) logarithm: ``(omega, v)`` (6,), rotation first (rad, m), with ``T = exp(hat(omega, v))``.

    gtsam's ``Pose3.Logmap``; for ``T = T_a_b`` it is the constant body twist
    (in frame a) that carries frame a onto frame b in unit time.
    """
    return np.asarray(gtsam.Pose3.Logmap(pose3_from_matrix(T)), dtype=float)


def transform_from_twist(xi: ArrayLike) -> NDArray[np.float64]:
    """SE(3) exponential of ``(omega, v)`` (6,), rotation first: the (4, 4) transform (gtsam's ``Pose3.Expmap``)."""
    return matrix_from_pose3(gtsam.Pose3.Expmap(np.asarray(xi, dtype=float).reshape(6)))
