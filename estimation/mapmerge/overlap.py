"""The overlapping view field of two maps under a transform, and the small geometry helpers of map merging."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.geometry import as_transform
from calgraph.estimation.mapmerge.config import FloatArray
from calgraph.estimation.mapmerge.localmap import LocalMap, in_view_field

__all__ = ["overlap_masks"]


def _apply(T: FloatArray, p: FloatArray) -> FloatArray:
    return p @ T[:3, :3].T + T[:3, 3]


def _lambda_max(C: FloatArray) -> FloatArray:
    return np.asarray(np.linalg.eigvalsh(C)[..., -1], dtype=float)


def _margins(m: LocalMap, cov: FloatArray) -> FloatArray:
    """Per-point widening (m) of view fields for noisy points: 3 sigma along the long axis."""
    return 3.0 * np.sqrt(np.clip(_lambda_max(cov), 0.0, None))


def overlap_masks(
    map_a: LocalMap, map_b: LocalMap, T_a_b: ArrayLike, *, margin: bool = True
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Which points lie in the overlapping view field under ``T_a_b``.

    Returns ``(in_a, in_b)``: (N_A,) points of A inside a view field of a view
    point of B (B's view points moved into A's frame), and (N_B,) points of B
    inside a view field of A. With ``margin`` each field is widened by 3 sigma
    of the point's covariance (long axis).
    """
    T = as_transform(T_a_b, field="T_a_b")
    ma = _margins(map_a, map_a.covariances()) if margin else 0.0
    mb = _margins(map_b, map_b.covariances()) if margin else 0.0
    Vb_in_a = np.einsum("ij,njk->nik", T, map_b.view_points)
    in_a = in_view_field(map_a.points, Vb_in_a, map_b.fov_deg, map_b.range_m, ma).any(axis=1)
    in_b = in_view_field(_apply(T, map_b.points), map_a.view_points, map_a.fov_deg, map_a.range_m, mb).any(axis=1)
    return np.asarray(in_a, dtype=bool), np.asarray(in_b, dtype=bool)
