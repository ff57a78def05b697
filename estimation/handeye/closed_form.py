"""Closed-form hand/eye solvers: Tsai-Lenz, Park-Martin, Daniilidis, and a simultaneous AX = YB solver.

All solvers here work on one equation. With ``A_i`` the hand term and ``B_i``
the camera's measurement of the target (see :func:`equation_terms`)::

    Y = A_i @ X @ B_i            for every station i

- eye-in-hand: ``A_i = T_base_hand_i``, ``X = T_hand_cam``, ``B_i = T_cam_target_i``,
  ``Y = T_base_target``;
- eye-to-hand: ``A_i = inv(T_base_hand_i)``, ``X = T_base_cam``, ``B_i = T_cam_target_i``,
  ``Y = T_hand_target``.

Eliminating ``Y`` between stations i and j gives the classic ``AX = XB``::

    (A_j^-1 A_i) X = X (B_j B_i^-1)

which Tsai-Lenz, Park-Martin and Daniilidis solve. The Kronecker solver keeps ``Y``
(``A_i X = Y B_i^-1``, Shah 2013). Each returns ``(X, Y)`` as (4, 4) arrays; the
AX = XB methods recover ``Y`` afterwards as the mean of ``A_i X B_i``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import (
    as_transform,
    invert_transform,
    mean_transform,
    project_to_so3,
    skew,
    so3_log_batch,
    transform_from_rt,
)
from calgraph.estimation.handeye.data import SETUPS, HandEyeData
from calgraph.estimation.handeye.options import LINEAR_METHOD_NAMES

__all__ = [
    "LINEAR_METHODS",
    "MIN_STATIONS",
    "check_handeye_data",
    "equation_terms",
    "relative_motions",
    "tsai_lenz",
    "park_martin",
    "daniilidis",
    "kronecker_axyb",
    "solve_linear",
]

FloatArray = NDArray[np.float64]

#: Fewer stations than this cannot determine X (two relative motions with non-parallel axes).
MIN_STATIONS = 3


# ---------------------------------------------------------------------------------------------
# input checks and the common equation
# ---------------------------------------------------------------------------------------------
def check_handeye_data(data: HandEyeData, *, need: str = "pose") -> None:
    """Validate a :class:`HandEyeData` for an estimator.

    ``need`` is ``"pose"`` (T_cam_target), ``"position"`` (target_points and observed_points)
    or ``"reprojection"`` (target_points, pixels, K, dist).

    Raises
    ------
    InputError
        Unknown setup, wrong shapes, NaN/inf, non-orthonormal rotations, mismatched
        station counts, missing measurements (exit 2).
    DegenerateError
        Fewer than :data:`MIN_STATIONS` stations (exit 3).
    """
    src = data.source or None
    if data.setup not in SETUPS:
        raise InputError(f"setup must be one of {SETUPS}, got {data.setup!r}", path=src, field="setup")
    H = np.asarray(data.T_base_hand, dtype=float)
    if H.ndim != 3 or H.shape[1:] != (4, 4):
        raise InputError(f"expected (N, 4, 4) hand poses, got shape {H.shape}", path=src, field="hand_poses")
    n = H.shape[0]
    _check_poses(H, "hand_poses")
    if need == "pose":
        if data.T_cam_target is None:
            raise InputError("the pose residual needs camera poses T_cam_target", path=src, field="camera_poses")
        C = np.asarray(data.T_cam_target, dtype=float)
        if C.ndim != 3 or C.shape[1:] != (4, 4):
            raise InputError(f"expected (N, 4, 4) camera poses, got shape {C.shape}", path=src, field="camera_poses")
        if C.shape[0] != n:
            raise InputError(
                f"station counts differ: {n} hand poses but {C.shape[0]} camera poses", path=src, field="camera_poses"
            )
        _check_poses(C, "camera_poses")
    elif need in ("position", "reprojection"):
        if data.target_points is None:
            raise InputError(f"the {need} residual needs target_points", path=src, field="target_points")
        P = np.asarray(data.target_points, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or not np.all(np.isfinite(P)):
            raise InputError(
                f"target_points must be finite (M, 3), got shape {P.shape}", path=src, field="target_points"
            )
        obs = data.observed_points if need == "position" else data.pixels
        fname, dim = ("observed_points", 3) if need == "position" else ("pixels", 2)
        if obs is None:
            raise InputError(f"the {need} residual needs {fname}", path=src, field=fname)
        O = np.asarray(obs, dtype=float)
        if O.shape != (n, P.shape[0], dim):
            raise InputError(
                f"expected {fname} of shape ({n}, {P.shape[0]}, {dim}) for {n} stations and "
                f"{P.shape[0]} target points, got {O.shape}",
                path=src,
                field=fname,
            )
        if np.any(np.isinf(O)):
            raise InputError(f"{fname} has infinite entries (use NaN for unseen points)", path=src, field=fname)
        seen = np.all(np.isfinite(O), axis=2)
        if need == "position":
            few = np.flatnonzero(seen.sum(axis=1) < 3)
            what = "3 non-collinear points"
        else:
            few = np.flatnonzero(seen.sum(axis=1) < 4)
            what = "4 points"
        if few.size:
            raise InputError(f"station {int(few[0])} sees fewer than {what}", path=src, field=fname)
        if need == "reprojection":
            if data.K is None or np.asarray(data.K).shape != (3, 3) or not np.all(np.isfinite(data.K)):
                raise InputError("the reprojection residual needs finite (3, 3) intrinsics K", path=src, field="K")
            if data.dist is not None and (
                np.asarray(data.dist).size not in (4, 5, 8) or not np.all(np.isfinite(data.dist))
            ):
                raise InputError("dist must hold 4, 5 or 8 finite plumb-bob coefficients", path=src, field="dist")
    else:
        raise InputError(f"unknown residual {need!r}; expected pose, position or reprojection", field="--residual")
    if n < MIN_STATIONS:
        raise DegenerateError("X", f"{n} station(s) given; at least {MIN_STATIONS} are needed")


def _check_poses(T: FloatArray, field: str) -> None:
    """Vectorised validity test of (N, 4, 4) poses; the first bad one is reported by ``as_transform``."""
    R = T[:, :3, :3]
    with np.errstate(invalid="ignore"):
        ortho = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
        bad = ~np.isfinite(T).all(axis=(1, 2))
        bad |= ~(ortho <= 1e-6)
        bad |= np.abs(T[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1) > 1e-6
        bad |= np.linalg.det(np.where(np.isfinite(R), R, 0.0)) < 0
    for i in np.flatnonzero(bad):
        as_transform(T[i], field=f"{field}[{i}]")  # raises with the precise message


def equation_terms(data: HandEyeData) -> tuple[FloatArray, FloatArray | None]:
    """``(A, B)`` of ``Y = A_i X B_i``: (N, 4, 4) hand terms and (N, 4, 4) camera poses (or None)."""
    H = np.asarray(data.T_base_hand, dtype=float)
    A = H.copy() if data.setup == "eye_in_hand" else np.stack([invert_transform(h) for h in H])
    B = None if data.T_cam_target is None else np.asarray(data.T_cam_target, dtype=float)
    return A, B


def relative_motions(A: FloatArray, B: FloatArray, pairs: str = "all") -> tuple[FloatArray, FloatArray]:
    """Relative motions ``(A_rel, B_rel)`` with ``A_rel X = X B_rel``, each (P, 4, 4).

    ``A_rel = A_j^-1 A_i`` and ``B_rel = B_j B_i^-1``; ``pairs`` is ``"all"`` (i < j) or
    ``"consecutive"``.
    """
    n = A.shape[0]
    if pairs == "all":
        idx = [(i, j) for i in range(n) for j in range(i + 1, n)]
    else:
        idx = [(i, i + 1) for i in range(n - 1)]
    Ainv = _inv_batch(A)
    Binv = _inv_batch(B)
    ii = np.array([i for i, _ in idx], dtype=int)
    jj = np.array([j for _, j in idx], dtype=int)
    return Ainv[jj] @ A[ii], B[jj] @ Binv[ii]


def _inv_batch(T: FloatArray) -> FloatArray:
    out = np.zeros_like(T)
    Rt = np.transpose(T[:, :3, :3], (0, 2, 1))
    out[:, :3, :3] = Rt
    out[:, :3, 3] = -np.einsum("nij,nj->ni", Rt, T[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def _translation_lsq(Ar: FloatArray, Br: FloatArray, R_X: FloatArray) -> FloatArray:
    """Least-squares ``t_X`` from ``(R_A - I) t_X = R_X t_B - t_A`` (Tsai & Lenz 1989)."""
    M = (Ar[:, :3, :3] - np.eye(3)).reshape(-1, 3)
    rhs = (np.einsum("ij,pj->pi", R_X, Br[:, :3, 3]) - Ar[:, :3, 3]).reshape(-1)
    t, *_ = np.linalg.lstsq(M, rhs, rcond=None)
    return np.asarray(t)


def _with_y(A: FloatArray, B: FloatArray, X: FloatArray) -> tuple[FloatArray, FloatArray]:
    return X, mean_transform(np.einsum("nij,jk,nkl->nil", A, X, B))


# ---------------------------------------------------------------------------------------------
# the solvers
# ---------------------------------------------------------------------------------------------
def tsai_lenz(A: FloatArray, B: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Tsai & Lenz (1989), "A new technique for fully autonomous and efficient 3D robotics
    hand/eye calibration", IEEE T-RA 5(3): modified Rodrigues vectors ``P = 2 sin(theta/2) k``.

    Rotation from ``skew(P_A + P_B) P' = P_B - P_A``, ``P_X = 2 P' / sqrt(1 + |P'|^2)``,
    then translation by least squares. All pairs of stations are used.
    """
    Ar, Br = relative_motions(A, B)

    def mrod(R: FloatArray) -> FloatArray:
        w = so3_log_batch(R)
        th = np.linalg.norm(w, axis=1)
        return np.where(th[:, None] < 1e-12, 0.0, 2.0 * np.sin(th / 2.0)[:, None] * w / np.maximum(th, 1e-300)[:, None])

    Pa = mrod(Ar[:, :3, :3])
    Pb = mrod(Br[:, :3, :3])
    S = Pa + Pb
    Z = np.zeros(S.shape[0])
    M = np.stack(
        [
            np.stack([Z, -S[:, 2], S[:, 1]], axis=1),
            np.stack([S[:, 2], Z, -S[:, 0]], axis=1),
            np.stack([-S[:, 1], S[:, 0], Z], axis=1),
        ],
        axis=1,
    ).reshape(-1, 3)
    rhs = (Pb - Pa).reshape(-1)
    Pp, *_ = np.linalg.lstsq(M, rhs, rcond=None)
    Px = 2.0 * Pp / np.sqrt(1.0 + Pp @ Pp)
    n2 = float(Px @ Px)
    R_X = (1 - n2 / 2.0) * np.eye(3) + 0.5 * (np.outer(Px, Px) + np.sqrt(max(4.0 - n2, 0.0)) * skew(Px))
    R_X = project_to_so3(R_X)
    return _with_y(A, B, transform_from_rt(R_X, _translation_lsq(Ar, Br, R_X)))


def park_martin(A: FloatArray, B: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Park & Martin (1994), "Robot sensor calibration: solving AX = XB on the Euclidean group",
    IEEE T-RA 10(5): ``M = sum beta_i alpha_i^T`` with ``alpha = log R_A``, ``beta = log R_B``,
    ``R_X = (M^T M)^-1/2 M^T``; translation by least squares.
    """
    Ar, Br = relative_motions(A, B)
    alpha = so3_log_batch(Ar[:, :3, :3])
    beta = so3_log_batch(Br[:, :3, :3])
    M = beta.T @ alpha  # sum_i beta_i alpha_i^T
    w, V = np.linalg.eigh(M.T @ M)
    if w.min() <= 1e-14 * max(w.max(), 1e-300):
        raise DegenerateError(
            "rotation of X", "the relative rotation axes do not span 3-D (Park-Martin M^T M singular)"
        )
    R_X = V @ np.diag(w**-0.5) @ V.T @ M.T
    R_X = project_to_so3(R_X)
    return _with_y(A, B, transform_from_rt(R_X, _translation_lsq(Ar, Br, R_X)))


def _qmul_left(q: FloatArray) -> FloatArray:
    """Matrix ``L(q)`` with ``q * p = L(q) p`` (w, x, y, z)."""
    w, x, y, z = q
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])


def _qmul_left_batch(q: FloatArray) -> FloatArray:
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([w, -x, -y, -z], 1),
            np.stack([x, w, -z, y], 1),
            np.stack([y, z, w, -x], 1),
            np.stack([z, -y, x, w], 1),
        ],
        axis=1,
    )


def _qmul_right_batch(q: FloatArray) -> FloatArray:
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([w, -x, -y, -z], 1),
            np.stack([x, w, z, -y], 1),
            np.stack([y, -z, w, x], 1),
            np.stack([z, y, -x, w], 1),
        ],
        axis=1,
    )


def _dual_quat_batch(T: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit dual quaternions ``(q, q')`` (P, 4) each of (P, 4, 4) transforms: ``q' = 0.5 t q``."""
    w = so3_log_batch(T[:, :3, :3])
    th = np.linalg.norm(w, axis=1)
    axis = w / np.maximum(th, 1e-300)[:, None]
    q = np.column_stack([np.cos(th / 2), np.sin(th / 2)[:, None] * axis])
    t = np.column_stack([np.zeros(len(T)), T[:, :3, 3]])
    return q, 0.5 * np.einsum("nij,nj->ni", _qmul_left_batch(t), q)


def daniilidis(A: FloatArray, B: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Daniilidis (1999), "Hand-eye calibration using dual quaternions", IJRR 18(3).

    Each motion pair gives ``a q = q b`` and ``a' q + a q' = q b' + q' b`` for the unit dual
    quaternion ``(q, q')`` of X: a homogeneous 6 x 8 block (written here with
    quaternion multiplication matrices). The solution lies in the span of the two right
    singular vectors of the stacked matrix with smallest singular values; the unit and
    orthogonality constraints fix the combination (a quadratic in their ratio).
    """
    Ar, Br = relative_motions(A, B)
    a, a_d = _dual_quat_batch(Ar)
    b, b_d = _dual_quat_batch(Br)
    # same hemisphere: the scalar parts of a and b are equal for an exact motion pair
    flip = np.where(a[:, 0] * b[:, 0] < 0, -1.0, 1.0)[:, None]
    b, b_d = b * flip, b_d * flip
    P = a.shape[0]
    rows = np.zeros((P, 6, 8))
    D = _qmul_left_batch(a) - _qmul_right_batch(b)
    Dd = _qmul_left_batch(a_d) - _qmul_right_batch(b_d)
    # the scalar rows are identically zero for an exact pair: keep the vector rows
    rows[:, :3, :4] = D[:, 1:]
    rows[:, 3:, :4] = Dd[:, 1:]
    rows[:, 3:, 4:] = D[:, 1:]
    T = rows.reshape(-1, 8)
    _, V = np.linalg.eigh(T.T @ T)
    v7, v8 = V[:, 1], V[:, 0]
    u1, v1 = v7[:4], v7[4:]
    u2, v2 = v8[:4], v8[4:]
    # s^2 (u1.v1) + s (u1.v2 + u2.v1) + u2.v2 = 0, with lambda1 = s lambda2
    a_ = u1 @ v1
    b_ = u1 @ v2 + u2 @ v1
    c_ = u2 @ v2
    if abs(a_) > 1e-12:
        disc = max(b_ * b_ - 4 * a_ * c_, 0.0)
        roots = [(-b_ + np.sqrt(disc)) / (2 * a_), (-b_ - np.sqrt(disc)) / (2 * a_)]
    else:
        roots = [-c_ / b_] if abs(b_) > 1e-15 else [0.0]
    best = None
    for sr in roots:
        val = sr * sr * (u1 @ u1) + 2 * sr * (u1 @ u2) + u2 @ u2
        if best is None or val > best[0]:
            best = (val, sr)
    assert best is not None
    val, sr = best
    lam2 = 1.0 / np.sqrt(val)
    lam1 = sr * lam2
    x = lam1 * v7 + lam2 * v8
    q, qd = x[:4], x[4:]
    w, xq, yq, zq = q / np.linalg.norm(q)
    R_X = np.array(
        [
            [1 - 2 * (yq * yq + zq * zq), 2 * (xq * yq - w * zq), 2 * (xq * zq + w * yq)],
            [2 * (xq * yq + w * zq), 1 - 2 * (xq * xq + zq * zq), 2 * (yq * zq - w * xq)],
            [2 * (xq * zq - w * yq), 2 * (yq * zq + w * xq), 1 - 2 * (xq * xq + yq * yq)],
        ]
    )
    qc = np.array([q[0], -q[1], -q[2], -q[3]])
    t = 2.0 * _qmul_left(qd) @ qc
    return _with_y(A, B, transform_from_rt(R_X, t[1:]))


def kronecker_axyb(A: FloatArray, B: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Simultaneous X and Y after Shah (2013), "Solving the robot-world/hand-eye calibration
    problem using the Kronecker product", ASME J. Mech. Robotics 5(3).

    With ``C_i = B_i^-1`` the equation is ``A_i X = Y C_i``. Rotations: ``R_A R_X = R_Y R_C``
    is linear in ``(vec R_X, vec R_Y)``: ``[I (x) R_A, -(R_C^T (x) I)] v = 0`` (column-major vec);
    the null vector (SVD) is rescaled and projected to SO(3). Translations
    from ``R_A t_X - t_Y = R_Y t_C - t_A`` by least squares. Uses no relative motions,
    so noise in one station does not enter twice.
    """
    n = A.shape[0]
    RC = np.swapaxes(B[:, :3, :3], 1, 2)  # rotations of C_i = B_i^-1
    # kron(P, Q)[3a + i, 3b + j] = P[a, b] Q[i, j], built for all stations at once
    I3 = np.eye(3)
    Kn = np.zeros((n, 9, 18))
    Kn[:, :, :9] = np.einsum("ab,nij->naibj", I3, A[:, :3, :3]).reshape(n, 9, 9)  # I (x) R_A
    Kn[:, :, 9:] = -np.einsum("nba,ij->naibj", RC, I3).reshape(n, 9, 9)  # R_C^T (x) I
    K = Kn.reshape(9 * n, 18)
    # null vector of K = eigenvector of the 18x18 K^T K with the smallest eigenvalue
    _, V = np.linalg.eigh(K.T @ K)
    v = V[:, 0]
    Rx = v[:9].reshape(3, 3, order="F")
    Ry = v[9:].reshape(3, 3, order="F")
    scale = np.cbrt(np.linalg.det(Rx))
    if abs(scale) < 1e-12:
        raise DegenerateError("rotation of X", "the Kronecker system has no rotation-like null vector")
    R_X = project_to_so3(Rx / scale)
    R_Y = project_to_so3(Ry / scale)
    Mn = np.zeros((n, 3, 6))
    Mn[:, :, :3] = A[:, :3, :3]
    Mn[:, :, 3:] = -I3
    rhs = np.empty((n, 3))
    for i in range(n):
        rhs[i] = R_Y @ (-RC[i] @ B[i, :3, 3]) - A[i, :3, 3]  # t_C = -R_B^T t_B
    t, *_ = np.linalg.lstsq(Mn.reshape(3 * n, 6), rhs.reshape(3 * n), rcond=None)
    return transform_from_rt(R_X, t[:3]), transform_from_rt(R_Y, t[3:])


LINEAR_METHODS: dict[str, Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]] = {
    "tsai": tsai_lenz,
    "park": park_martin,
    "daniilidis": daniilidis,
    "axyb": kronecker_axyb,
}
assert tuple(LINEAR_METHODS) == LINEAR_METHOD_NAMES  # the light vocabulary of --help (handeye/options.py)


def solve_linear(data: HandEyeData, method: str = "axyb", *, check: bool = True) -> tuple[FloatArray, FloatArray]:
    """Closed-form ``(X, Y)`` for a session with camera poses; ``method`` in :data:`LINEAR_METHODS`.

    Validates the data (:func:`check_handeye_data`) first unless ``check`` is False. Returns (4, 4)
    arrays: for eye-in-hand ``X = T_hand_cam``, ``Y = T_base_target``; for eye-to-hand
    ``X = T_base_cam``, ``Y = T_hand_target``.
    """
    if method not in LINEAR_METHODS:
        raise InputError(
            f"unknown linear method {method!r}; expected one of {sorted(LINEAR_METHODS)}", field="--method"
        )
    if check:
        check_handeye_data(data, need="pose")
    A, B = equation_terms(data)
    assert B is not None
    X, Y = LINEAR_METHODS[method](A, B)
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise DegenerateError("X", f"the {method} closed form produced a non-finite result")
    return X, Y
