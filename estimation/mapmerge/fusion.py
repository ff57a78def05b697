"""The merged map: every point of both maps in A's frame, common points fused by information weighting."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calgraph.estimation.geometry import as_transform
from calgraph.estimation.mapmerge.config import FloatArray, IntArray
from calgraph.estimation.mapmerge.localmap import LocalMap
from calgraph.estimation.mapmerge.overlap import _apply

__all__ = ["MergedMap", "fuse_maps"]


@dataclass(frozen=True)
class MergedMap:
    """Every point of both maps in A's frame.

    ``points`` (P, 3) m, ``covariances`` (P, 3, 3) m^2, ``from_a`` / ``from_b``
    (P,) index of the source point in map A / B or -1 (a common point has both).
    """

    points: FloatArray
    covariances: FloatArray
    from_a: IntArray
    from_b: IntArray

    @property
    def n_common(self) -> int:
        return int(np.count_nonzero((self.from_a >= 0) & (self.from_b >= 0)))


def fuse_maps(map_a: LocalMap, map_b: LocalMap, T_a_b: ArrayLike, matches: ArrayLike) -> MergedMap:
    """Merge two maps into A's frame, fusing common points by information weighting.

    A common point ``(i, j)`` becomes ``C (C_a^-1 a_i + C_b'^-1 b_j')`` with
    ``C = (C_a^-1 + C_b'^-1)^-1``, where ``b_j' = T_a_b b_j`` and
    ``C_b' = R C_b R^T`` (the uncertainty of ``T_a_b`` itself is left out). Every
    other point is kept as it is (B's moved into A's frame).
    """
    T = as_transform(T_a_b, field="T_a_b")
    M = np.asarray(matches, dtype=np.int64).reshape(-1, 2)
    R = T[:3, :3]
    Ca = map_a.covariances()
    Cb = np.einsum("ij,njk,lk->nil", R, map_b.covariances(), R)
    pb = _apply(T, map_b.points)
    pts_out, cov_out, fa, fb = [], [], [], []
    matched_b = set(M[:, 1].tolist())
    partner = {int(i): int(j) for i, j in M}
    for i in range(map_a.n_points):
        if i in partner:
            j = partner[i]
            if map_a.planar and map_b.planar:
                Ia = np.linalg.inv(Ca[i, :2, :2])
                Ib = np.linalg.inv(Cb[j, :2, :2])
                C2 = np.linalg.inv(Ia + Ib)
                p = np.append(C2 @ (Ia @ map_a.points[i, :2] + Ib @ pb[j, :2]), 0.0)
                C = np.zeros((3, 3))
                C[:2, :2] = C2
                C[2, 2] = min(Ca[i, 2, 2], Cb[j, 2, 2])
            else:
                Ia, Ib = np.linalg.inv(Ca[i]), np.linalg.inv(Cb[j])
                C = np.linalg.inv(Ia + Ib)
                p = C @ (Ia @ map_a.points[i] + Ib @ pb[j])
            pts_out.append(p)
            cov_out.append(0.5 * (C + C.T))
            fa.append(i)
            fb.append(j)
        else:
            pts_out.append(map_a.points[i])
            cov_out.append(Ca[i])
            fa.append(i)
            fb.append(-1)
    for j in range(map_b.n_points):
        if j not in matched_b:
            pts_out.append(pb[j])
            cov_out.append(Cb[j])
            fa.append(-1)
            fb.append(j)
    return MergedMap(
        np.array(pts_out).reshape(-1, 3),
        np.array(cov_out).reshape(-1, 3, 3),
        np.array(fa, dtype=np.int64),
        np.array(fb, dtype=np.int64),
    )
