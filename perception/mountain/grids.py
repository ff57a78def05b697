"""Node grids over the data's bounding box: axes, nodes, axis checks."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from calgraph.estimation.errors import InputError
from calgraph.perception.mountain.checks import FloatArray, _as_points

__all__ = ["grid_axes", "grid_nodes"]

# ----------------------------------------------------------------------------- grids


def grid_axes(
    points: ArrayLike,
    n_nodes: int | Sequence[int],
    bounds: ArrayLike | None = None,
) -> list[FloatArray]:
    """Uniform node coordinates along each axis of the data's bounding box (or of ``bounds``).

    Parameters
    ----------
    points
        (n, s) data, used for the bounding box when ``bounds`` is None.
    n_nodes
        r (same on every axis) or (r_1, ..., r_s); each >= 2 (>= 1 on a flat axis).
    bounds
        (s, 2) rows ``(lo_j, hi_j)`` with ``lo_j < hi_j``, or None.

    Returns
    -------
    list of s arrays, axis j of shape (r_j,), from lo_j to hi_j inclusive.
    """
    P = _as_points(points)
    s = P.shape[1]
    r = np.broadcast_to(np.asarray(n_nodes, dtype=int), (s,)) if np.ndim(n_nodes) == 0 else np.asarray(n_nodes)
    if r.shape != (s,):
        raise InputError(f"need 1 or {s} node counts, got {np.ravel(n_nodes).tolist()}", field="grid")
    if bounds is None:
        lo, hi = P.min(axis=0), P.max(axis=0)
    else:
        B = np.asarray(bounds, dtype=float)
        if B.shape != (s, 2) or not np.isfinite(B).all():
            raise InputError(f"bounds must be {s} finite (lo, hi) pairs, got shape {B.shape}", field="bounds")
        lo, hi = B[:, 0], B[:, 1]
        if (hi <= lo).any():
            j = int(np.flatnonzero(hi <= lo)[0])
            raise InputError(f"axis {j}: lo must be < hi, got lo={lo[j]}, hi={hi[j]}", field="bounds")
    axes = []
    for j in range(s):
        rj = int(r[j])
        if lo[j] == hi[j]:  # all data on one value: one node is the whole axis
            axes.append(np.array([lo[j]]))
            continue
        if rj < 2:
            raise InputError(f"axis {j}: need at least 2 nodes, got {rj}", field="grid")
        axes.append(np.linspace(lo[j], hi[j], rj))
    return axes


def grid_nodes(axes: Sequence[ArrayLike]) -> FloatArray:
    """All nodes of the tensor grid, (prod r_j, s), in C order (the last axis varies fastest)."""
    mesh = np.meshgrid(*[np.asarray(a, dtype=float) for a in axes], indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def _check_axes(axes: Sequence[ArrayLike], s: int) -> list[FloatArray]:
    if len(axes) != s:
        raise InputError(f"need {s} grid axes for {s}-D points, got {len(axes)}", field="axes")
    out = []
    for j, a in enumerate(axes):
        a = np.asarray(a, dtype=float)
        if a.ndim != 1 or a.size == 0 or not np.isfinite(a).all():
            raise InputError(f"axis {j} must be a non-empty finite 1-D array", field="axes")
        if a.size > 1 and (np.diff(a) <= 0).any():
            raise InputError(f"axis {j} must be strictly increasing", field="axes")
        out.append(a)
    return out


def _is_uniform(a: FloatArray) -> bool:
    if a.size < 2:
        return False
    d = np.diff(a)
    return bool(np.all(np.abs(d - d.mean()) <= 1e-9 * abs(d.mean())))
