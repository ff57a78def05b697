"""Input checks shared by the mountain-method modules (points, positive scalars, norm and kernel)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError

FloatArray = NDArray[np.float64]


# ----------------------------------------------------------------------------- validation


def _as_points(X: ArrayLike, name: str = "points") -> FloatArray:
    try:
        P = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"points must be numeric: {exc}", field=name) from None
    if P.ndim == 1:
        P = P[:, None]
    if P.ndim != 2:
        raise InputError(f"expected points of shape (n, s), got {P.shape}", field=name)
    if P.shape[0] == 0:
        raise InputError("the point set is empty", field=name)
    if P.shape[1] == 0:
        raise InputError("points have no coordinates (s = 0)", field=name)
    bad = ~np.isfinite(P).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"point {i} is not finite: {P[i].tolist()}", field=name)
    return P


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"must be a finite number > 0, got {value}", field=name)
    return v


def _check_norm(p: int, kernel: str) -> None:
    if p not in (1, 2):
        raise InputError(f"norm must be 1 or 2, got {p}", field="norm")
    if kernel not in ("distance", "squared"):
        raise InputError(f"kernel must be 'distance' or 'squared', got {kernel!r}", field="kernel")


def _kernel_exponent(kernel: str) -> int:
    return 1 if kernel == "distance" else 2
