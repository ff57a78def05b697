"""Closed-form alignment of corresponding point sets (Umeyama 1991; weighted Kabsch).

Used by the trajectory metrics (SE(3) and Sim(3) alignment before ATE) and as
the linear baseline of map integration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import DegenerateError, InputError

__all__ = ["Alignment", "umeyama"]


@dataclass(frozen=True)
class Alignment:
    """``p_a ≈ scale * R_a_b @ p_b + t_a_b``; ``T_a_b`` is the rigid part (4, 4)."""

    R_a_b: NDArray[np.float64]
    t_a_b: NDArray[np.float64]
    scale: float

    @property
    def T_a_b(self) -> NDArray[np.float64]:
        T = np.eye(4)
        T[:3, :3] = self.R_a_b
        T[:3, 3] = self.t_a_b
        return T

    def apply(self, points_b: ArrayLike) -> NDArray[np.float64]:
        """Map (N, 3) points from frame b to frame a."""
        p = np.asarray(points_b, dtype=float)
        return self.scale * p @ self.R_a_b.T + self.t_a_b


def umeyama(
    points_a: ArrayLike,
    points_b: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    with_scale: bool = False,
) -> Alignment:
    """Least-squares similarity (or rigid) transform taking ``points_b`` onto ``points_a``.

    Minimises ``sum_i w_i ||a_i - (s R b_i + t)||^2`` in closed form
    (Umeyama, IEEE TPAMI 13(4), 1991, eqs. 40-42), with per-point scalar
    weights ``w_i >= 0``.

    Parameters
    ----------
    points_a, points_b
        (N, 3) corresponding points (or (N, 2) for planar data), metres.
    weights
        (N,) non-negative weights; uniform if None.
    with_scale
        Estimate the scale s (Sim(3)); otherwise s = 1 (SE(3)).

    Raises
    ------
    InputError
        Mismatched shapes, non-finite values, negative weights.
    DegenerateError
        Fewer than 3 points, or points (nearly) collinear so the rotation is not determined.
    """
    a = np.asarray(points_a, dtype=float)
    b = np.asarray(points_b, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] not in (2, 3):
        raise InputError(f"expected two (N, 3) or (N, 2) arrays of equal shape, got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise InputError("points contain NaN or inf", field="points")
    n, dim = a.shape
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float).reshape(-1)
    if w.shape != (n,) or np.any(w < 0) or not np.all(np.isfinite(w)):
        raise InputError(f"weights must be {n} finite non-negative numbers", field="weights")
    if n < dim or np.count_nonzero(w) < dim:
        raise DegenerateError("the alignment rotation", f"needs at least {dim} weighted points, got {n}")
    w = w / w.sum()
    mu_a = w @ a
    mu_b = w @ b
    da = a - mu_a
    db = b - mu_b
    cov = (da * w[:, None]).T @ db
    U, S, Vt = np.linalg.svd(cov)
    var_b = float(w @ np.sum(db * db, axis=1))
    if var_b <= 0 or S[dim - 2] <= 1e-12 * max(S[0], 1e-300):
        raise DegenerateError("the alignment rotation", "the points are collinear (or coincide)")
    D = np.eye(dim)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[-1, -1] = -1.0
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / var_b) if with_scale else 1.0
    t = mu_a - s * R @ mu_b
    if dim == 2:
        R3 = np.eye(3)
        R3[:2, :2] = R
        t3 = np.zeros(3)
        t3[:2] = t
        return Alignment(R3, t3, s)
    return Alignment(R, t, s)
