"""SO(3), SE(3) and SE(2) maths in numpy: the one place for exp, log, compose, invert, mean and angles.

Conventions: ``T_a_b`` is a (4, 4) homogeneous transform mapping points from frame b to frame a
(``p_a = T_a_b @ p_b``); metres and radians; 6-vector tangents are ``(omega, v)``, rotation first,
as in gtsam's ``Pose3``; quaternions are ``(w, x, y, z)`` unless a name says ``xyzw``.
Functions named ``*_batch`` (or taking ``(..., 3, 3)``) work on stacks.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError

__all__ = [
    "adjoint",
    "as_rotation",
    "as_transform",
    "compose_planar",
    "invert_transform",
    "matrices_from_quat_xyzw",
    "matrix_from_quat_wxyz",
    "mean_transform",
    "planar_pose_from_matrix",
    "planar_pose_matrix",
    "pose_error",
    "project_to_so3",
    "quat_wxyz_from_matrix",
    "quat_xyzw_from_matrices",
    "relative_planar",
    "rotation_about",
    "rotation_angle",
    "rotation_angles",
    "skew",
    "so3_exp",
    "so3_exp_batch",
    "so3_log",
    "so3_log_batch",
    "transform_from_rt",
    "transform_from_twist",
    "twist_from_transform",
    "uniform_rotation",
]

FloatArray = NDArray[np.float64]

_ORTHO_TOL = 1e-6


# --------------------------------------------------------------------------- validation


def as_rotation(R: ArrayLike, *, field: str = "rotation", tol: float = _ORTHO_TOL) -> FloatArray:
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


def as_transform(T: ArrayLike, *, field: str = "transform", tol: float = _ORTHO_TOL) -> FloatArray:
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


# --------------------------------------------------------------------------- SO(3)


def skew(w: ArrayLike) -> FloatArray:
    """(3, 3) cross-product matrix ``[w]x`` of a (3,) vector: ``skew(w) @ v == cross(w, v)``."""
    w = np.asarray(w, dtype=float)
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_exp(w: ArrayLike) -> FloatArray:
    """Rotation matrix (3, 3) of a rotation vector ``w`` (3,) in radians (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    th = float(np.linalg.norm(w))
    W = skew(w)
    if th < 1e-8:
        return np.eye(3) + W + 0.5 * W @ W
    return np.eye(3) + np.sin(th) / th * W + (1 - np.cos(th)) / th**2 * (W @ W)


def so3_exp_batch(w: ArrayLike) -> FloatArray:
    """(K, 3, 3) rotations of (K, 3) rotation vectors, radians (Rodrigues, vectorised)."""
    w = np.asarray(w, dtype=float).reshape(-1, 3)
    a = np.linalg.norm(w, axis=1)
    safe = np.where(a > 1e-15, a, 1.0)
    k = w / safe[:, None]
    Kx = np.zeros((len(w), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx[:, 1, 0], Kx[:, 2, 0], Kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(a)[:, None, None], (1 - np.cos(a))[:, None, None]
    return np.eye(3) + s * Kx + c * (Kx @ Kx)


def rotation_angle(R: ArrayLike) -> float:
    """Geodesic angle (radians) of a (3, 3) rotation, robust near 0 and pi."""
    R = np.asarray(R, dtype=float)
    c = (np.trace(R) - 1.0) / 2.0
    s = np.linalg.norm(np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])) / 2.0
    return float(np.arctan2(s, np.clip(c, -1.0, 1.0)))


def rotation_angles(R: ArrayLike) -> FloatArray:
    """(K,) rotation angles (radians) of (K, 3, 3) rotations, from the trace."""
    R = np.asarray(R, dtype=float)
    return np.arccos(np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0))


def so3_log(R: ArrayLike) -> FloatArray:
    """Rotation vector (3,) of a (3, 3) rotation, valid for angles up to pi."""
    R = np.asarray(R, dtype=float)
    th = rotation_angle(R)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-8:
        return 0.5 * v
    if th > np.pi - 1e-6:
        # near pi: axis from the symmetric part, (R + R^T) / 2 - cos(th) I = (1 - cos(th)) axis axis^T
        S = (R + R.T) / 2.0 - np.cos(th) * np.eye(3)
        k = int(np.argmax(np.diag(S)))
        axis = S[:, k] / np.sqrt(max(S[k, k], 1e-300))
        if axis @ v < 0:
            axis = -axis
        return th * axis / np.linalg.norm(axis)
    return th / (2.0 * np.sin(th)) * v


def so3_log_batch(R: ArrayLike) -> FloatArray:
    """Rotation vectors (P, 3) of (P, 3, 3) rotations (vectorised :func:`so3_log`)."""
    R = np.asarray(R, dtype=float)
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    sn = np.linalg.norm(v, axis=1) / 2.0
    th = np.arctan2(sn, c)
    f = np.where(th < 1e-8, 0.5, th / (2.0 * np.where(sn < 1e-300, 1.0, sn)))
    out = f[:, None] * v
    near_pi = th > np.pi - 1e-6
    for k in np.flatnonzero(near_pi):
        out[k] = so3_log(R[k])
    return out


def project_to_so3(M: ArrayLike) -> FloatArray:
    """Nearest rotation (Frobenius norm) to a (3, 3) matrix."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def rotation_about(axis: ArrayLike, angle_rad: float) -> FloatArray:
    """(3, 3) rotation by ``angle_rad`` about ``axis`` (normalised), Rodrigues' formula."""
    a = np.asarray(axis, dtype=float).reshape(3)
    a = a / np.linalg.norm(a)
    Kx = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle_rad) * Kx + (1 - np.cos(angle_rad)) * (Kx @ Kx)


def uniform_rotation(rng: np.random.Generator) -> FloatArray:
    """(3, 3) rotation drawn uniformly on SO(3) (a normalised Gaussian quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


# --------------------------------------------------------------------------- quaternions


def matrices_from_quat_xyzw(q: ArrayLike) -> FloatArray:
    """(..., 4) quaternions ``(x, y, z, w)``, normalised first, -> (..., 3, 3) rotations."""
    qa = np.asarray(q, dtype=float)
    qa = qa / np.linalg.norm(qa, axis=-1, keepdims=True)
    x, y, z, w = (qa[..., k] for k in range(4))
    R = np.empty(qa.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_from_quat_wxyz(q: ArrayLike) -> FloatArray:
    """(3, 3) rotation from a quaternion ``(w, x, y, z)``; normalised first.

    Raises :class:`InputError` for a zero or non-finite quaternion.
    """
    q = np.asarray(q, dtype=float).reshape(4)
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n < 1e-12:
        raise InputError(f"quaternion {q.tolist()} has no direction", field="quaternion")
    return matrices_from_quat_xyzw(np.array([q[1], q[2], q[3], q[0]]))


def quat_xyzw_from_matrices(R: ArrayLike) -> FloatArray:
    """(..., 3, 3) rotations -> (..., 4) quaternions ``(x, y, z, w)`` with ``w >= 0`` (Shepperd's method)."""
    Rm: FloatArray = np.asarray(R, dtype=float)
    flat = Rm.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for k in range(flat.shape[0]):
        M = flat[k]
        tr = M[0, 0] + M[1, 1] + M[2, 2]
        c = int(np.argmax(np.array([tr, M[0, 0], M[1, 1], M[2, 2]])))
        if c == 0:
            s = math.sqrt(1.0 + tr) * 2
            q = [(M[2, 1] - M[1, 2]) / s, (M[0, 2] - M[2, 0]) / s, (M[1, 0] - M[0, 1]) / s, 0.25 * s]
        elif c == 1:
            s = math.sqrt(1.0 + M[0, 0] - M[1, 1] - M[2, 2]) * 2
            q = [0.25 * s, (M[0, 1] + M[1, 0]) / s, (M[0, 2] + M[2, 0]) / s, (M[2, 1] - M[1, 2]) / s]
        elif c == 2:
            s = math.sqrt(1.0 + M[1, 1] - M[0, 0] - M[2, 2]) * 2
            q = [(M[0, 1] + M[1, 0]) / s, 0.25 * s, (M[1, 2] + M[2, 1]) / s, (M[0, 2] - M[2, 0]) / s]
        else:
            s = math.sqrt(1.0 + M[2, 2] - M[0, 0] - M[1, 1]) * 2
            q = [(M[0, 2] + M[2, 0]) / s, (M[1, 2] + M[2, 1]) / s, 0.25 * s, (M[1, 0] - M[0, 1]) / s]
        qa = np.array(q)
        out[k] = qa if qa[3] >= 0 else -qa
    return out.reshape(Rm.shape[:-2] + (4,))


def quat_wxyz_from_matrix(R: ArrayLike) -> FloatArray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` from a (3, 3) rotation."""
    x, y, z, w = quat_xyzw_from_matrices(np.asarray(R, dtype=float).reshape(3, 3))
    return np.array([w, x, y, z])


# --------------------------------------------------------------------------- SE(3)


def transform_from_rt(R: ArrayLike, t: ArrayLike) -> FloatArray:
    """Build a (4, 4) transform from a (3, 3) rotation and a (3,) translation."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def invert_transform(T: ArrayLike) -> FloatArray:
    """Inverse of a (4, 4) rigid transform: ``T_b_a`` from ``T_a_b``."""
    T = np.asarray(T, dtype=float)
    R = T[:3, :3]
    return transform_from_rt(R.T, -R.T @ T[:3, 3])


def adjoint(T: ArrayLike) -> FloatArray:
    """6x6 adjoint of a (4, 4) pose in gtsam's (rotation, translation) order: ``[[R, 0], [t^ R, R]]``."""
    T = np.asarray(T, dtype=float)
    R, t = T[:3, :3], T[:3, 3]
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = R
    Ad[3:, 3:] = R
    Ad[3:, :3] = skew(t) @ R
    return Ad


def twist_from_transform(T: ArrayLike) -> FloatArray:
    """SE(3) logarithm: ``(omega, v)`` (6,), rotation first (rad, m), with ``T = exp(hat(omega, v))``.

    gtsam's ``Pose3.Logmap``; for ``T = T_a_b`` it is the constant body twist
    (in frame a) that carries frame a onto frame b in unit time.
    """
    import gtsam

    return np.asarray(gtsam.Pose3.Logmap(gtsam.Pose3(np.asarray(T, dtype=float))), dtype=float)


def transform_from_twist(xi: ArrayLike) -> FloatArray:
    """SE(3) exponential of ``(omega, v)`` (6,), rotation first: the (4, 4) transform (gtsam's ``Pose3.Expmap``)."""
    import gtsam

    return np.asarray(gtsam.Pose3.Expmap(np.asarray(xi, dtype=float).reshape(6)).matrix(), dtype=float)


def mean_transform(Ts: ArrayLike) -> FloatArray:
    """Chordal mean of rotations and arithmetic mean of translations of (N, 4, 4) transforms."""
    Ts = np.asarray(Ts, dtype=float)
    R = project_to_so3(Ts[:, :3, :3].sum(axis=0))
    return transform_from_rt(R, Ts[:, :3, 3].mean(axis=0))


def pose_error(T_est: ArrayLike, T_true: ArrayLike) -> tuple[float, float]:
    """(rotation error in radians, translation error in metres) of a (4, 4) estimate against the truth.

    The rotation error is the angle of ``R_true^T R_est``; the translation error is
    ``||t_est - t_true||``.
    """
    E = np.asarray(T_est, dtype=float)
    G = np.asarray(T_true, dtype=float)
    return rotation_angle(G[:3, :3].T @ E[:3, :3]), float(np.linalg.norm(E[:3, 3] - G[:3, 3]))


# --------------------------------------------------------------------------- SE(2), planar poses (x, y, yaw)


def planar_pose_matrix(xyyaw: ArrayLike) -> FloatArray:
    """(4, 4) transform of a planar pose ``(x, y, yaw)`` (z up)."""
    x, y, th = (float(v) for v in np.asarray(xyyaw, dtype=float).reshape(3))
    c, s = np.cos(th), np.sin(th)
    return transform_from_rt(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), [x, y, 0.0])


def planar_pose_from_matrix(T: ArrayLike) -> FloatArray:
    """``(x, y, yaw)`` of a (4, 4) transform (its projection onto the floor plane)."""
    T = np.asarray(T, dtype=float)
    return np.array([T[0, 3], T[1, 3], np.arctan2(T[1, 0], T[0, 0])])


def compose_planar(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """``a * b`` for planar poses ``(x, y, yaw)``."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c, s = np.cos(a[2]), np.sin(a[2])
    yaw = np.arctan2(np.sin(a[2] + b[2]), np.cos(a[2] + b[2]))
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], yaw])


def relative_planar(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """``a^-1 * b`` for planar poses ``(x, y, yaw)``."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c, s = np.cos(a[2]), np.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    yaw = np.arctan2(np.sin(b[2] - a[2]), np.cos(b[2] - a[2]))
    return np.array([c * dx + s * dy, -s * dx + c * dy, yaw])


# --------------------------------------------------------------------------- SE(3) on stacks
# gtsam's Pose3 Expmap/Logmap and their derivatives, vectorised over (K, ...) stacks (same maths,
# same conventions: tangent (omega, v), rotation first, right Jacobians).

_SERIES_BELOW = 0.2  # rad: below it the coefficients come from their Taylor series (no cancellation)
_F = [float(math.factorial(k)) for k in range(20)]
#: Taylor coefficients in th^2 (columns) of sin th / th, (1 - cos th) / th^2, (th - sin th) / th^3,
#: (th^2 + 2 cos th - 2) / (2 th^4), (2 th - 3 sin th + th cos th) / (2 th^5) and
#: (1 - (th / 2) cot(th / 2)) / th^2
_COEFFS = ("a", "b", "c", "c2", "c3", "d")
_SERIES = np.array(
    [
        [(-1) ** k / _F[2 * k + 1] for k in range(7)],
        [(-1) ** k / _F[2 * k + 2] for k in range(7)],
        [(-1) ** k / _F[2 * k + 3] for k in range(7)],
        [(-1) ** k / _F[2 * k + 4] for k in range(7)],
        [(-1) ** k * (k - 1) / _F[2 * k + 1] for k in range(2, 9)],
        [1 / 12, 1 / 720, 1 / 30240, 1 / 1209600, 1 / 47900160, 0.0, 0.0],
    ]
).T  # (7 powers, 6 functions)
_POWERS = np.arange(7)
_GEN = np.zeros((3, 3, 3))  # hat(w) = w @ _GEN
_GEN[0, 2, 1], _GEN[0, 1, 2], _GEN[1, 0, 2], _GEN[1, 2, 0], _GEN[2, 1, 0], _GEN[2, 0, 1] = 1, -1, 1, -1, 1, -1
_VEE = (np.array([2, 0, 1]), np.array([1, 2, 0]))


def _coefficients(th: FloatArray, cols: slice) -> FloatArray:
    """(K, m) values of the :data:`_COEFFS` functions ``cols`` at the angles ``th`` (K,)."""
    small = th < _SERIES_BELOW
    out = None
    if small.any():
        out = np.power.outer(th * th, _POWERS) @ _SERIES[:, cols]
        if small.all():
            return out
    t = np.where(small, 1.0, th)[:, None]
    s, c = np.sin(t), np.cos(t)
    direct = np.concatenate(
        [
            s / t,
            (1.0 - c) / (t * t),
            (t - s) / t**3,
            (t * t + 2.0 * c - 2.0) / (2.0 * t**4),
            (2.0 * t - 3.0 * s + t * c) / (2.0 * t**5),
            (1.0 - t * s / (2.0 * (1.0 - c))) / (t * t),
        ],
        axis=1,
    )[:, cols]
    return direct if out is None else np.where(small[:, None], out, direct)


def _skew_batch(w: FloatArray) -> FloatArray:
    """(K, 3, 3) cross-product matrices of (K, 3) vectors."""
    w = np.asarray(w, dtype=float)
    return (w @ _GEN.reshape(3, 9)).reshape(*w.shape[:-1], 3, 3)


def invert_transform_batch(T: ArrayLike) -> FloatArray:
    """Inverses (K, 4, 4) of rigid transforms (K, 4, 4) (no validation)."""
    T = np.asarray(T, dtype=float)
    out = np.empty(T.shape)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -(Rt @ T[..., :3, 3:])
    out[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
    return out


def adjoint_batch(T: ArrayLike) -> FloatArray:
    """(K, 6, 6) adjoints of (K, 4, 4) poses (:func:`adjoint` on a stack)."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    Ad = np.zeros((*T.shape[:-2], 6, 6))
    Ad[..., :3, :3] = R
    Ad[..., 3:, 3:] = R
    Ad[..., 3:, :3] = _skew_batch(T[..., :3, 3]) @ R
    return Ad


def se3_exp_batch(xi: ArrayLike) -> FloatArray:
    """(K, 4, 4) transforms of (K, 6) twists ``(omega, v)`` (gtsam's ``Pose3.Expmap`` on a stack)."""
    xi = np.asarray(xi, dtype=float).reshape(-1, 6)
    w = xi[:, :3]
    abc = _coefficients(np.sqrt(np.einsum("ki,ki->k", w, w)), slice(0, 3))[:, :, None, None]
    W = _skew_batch(w)
    W2 = W @ W
    T = np.zeros((len(xi), 4, 4))
    T[:, :3, :3] = W * abc[:, 0] + W2 * abc[:, 1]
    T[:, :3, 3] = np.einsum("kij,kj->ki", W * abc[:, 1] + W2 * abc[:, 2], xi[:, 3:]) + xi[:, 3:]
    T[:, (0, 1, 2, 3), (0, 1, 2, 3)] += 1.0
    return T


def _so3_log_small(R: FloatArray) -> FloatArray | None:
    """Rotation vectors (K, 3) of (K, 3, 3) rotations all below pi - 1e-6 rad, else None."""
    v = (R - np.swapaxes(R, 1, 2))[:, _VEE[0], _VEE[1]]
    c = 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0)
    sn = 0.5 * np.sqrt(np.einsum("ki,ki->k", v, v))
    th = np.arctan2(sn, c)
    if th.max(initial=0.0) > np.pi - 1e-6:
        return None
    return (np.where(th < 1e-8, 0.5, th / (2.0 * np.where(sn < 1e-300, 1.0, sn))))[:, None] * v


def se3_log_batch(T: ArrayLike) -> FloatArray:
    """(K, 6) twists ``(omega, v)`` of (K, 4, 4) transforms (gtsam's ``Pose3.Logmap`` on a stack)."""
    T = np.asarray(T, dtype=float).reshape(-1, 4, 4)
    R = T[:, :3, :3]
    w = _so3_log_small(R)
    if w is None:
        w = so3_log_batch(R)
    W = _skew_batch(w)
    d = _coefficients(np.sqrt(np.einsum("ki,ki->k", w, w)), slice(5, 6))[:, :, None]
    t = T[:, :3, 3]
    # inverse of the SO(3) left Jacobian: I - W/2 + d W^2
    Wt = W @ T[:, :3, 3:]
    u = t - 0.5 * Wt[:, :, 0] + d[:, 0] * (W @ Wt)[:, :, 0]
    return np.concatenate([w, u], axis=1)


def se3_log_derivative_batch(xi: ArrayLike) -> FloatArray:
    """(K, 6, 6) derivatives of ``Pose3.Logmap`` at the twists ``xi`` (K, 6): the inverse right Jacobians.

    ``[[Jw, 0], [-Jw Q Jw, Jw]]`` with ``Jw`` the inverse right Jacobian of SO(3) and ``Q`` the
    translation block of the SE(3) right Jacobian (T. Barfoot, "State Estimation for Robotics",
    2017, eq. 7.86, at ``-xi``): gtsam's ``Pose3.LogmapDerivative`` on a stack.
    """
    xi = np.asarray(xi, dtype=float).reshape(-1, 6)
    w = xi[:, :3]
    k = _coefficients(np.sqrt(np.einsum("ki,ki->k", w, w)), slice(2, 6))[:, :, None, None]
    Wn = -_skew_batch(w)  # hat(-omega)
    P = -_skew_batch(xi[:, 3:])  # hat(-v)
    W2 = Wn @ Wn
    Jw = k[:, 3] * W2 - 0.5 * Wn
    Jw[:, (0, 1, 2), (0, 1, 2)] += 1.0
    WP, PW = Wn @ P, P @ Wn
    WPW = WP @ Wn
    Q = 0.5 * P + k[:, 0] * (WP + PW + WPW) + k[:, 1] * (W2 @ P + P @ W2 - 3.0 * WPW) + k[:, 2] * (WPW @ Wn + Wn @ WPW)
    out = np.zeros((len(xi), 6, 6))
    out[:, :3, :3] = Jw
    out[:, 3:, 3:] = Jw
    out[:, 3:, :3] = -Jw @ Q @ Jw
    return out
