"""Point clouds -> object centres: the mountain method seeds Fuzzy C-Means, one centre per object."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.perception.mountain.checks import FloatArray, _as_points
from calgraph.perception.mountain.estimators import FuzzyCMeans, MountainClustering

__all__ = ["ObjectCenters", "object_centers"]

# ----------------------------------------------------------------------------- point clouds -> object centres


@dataclass(frozen=True)
class ObjectCenters:
    """Object centres found in a point cloud.

    ``centers_m`` (k, 3) in the frame of the points; ``labels`` (n,) index of each point's centre
    (largest FCM membership); ``peaks`` (k,) mountain heights M*_1, M*_2, ... (a point count scale);
    ``mountain_centers_m`` (k, 3) the grid nodes the mountain method chose (before FCM);
    ``mountain`` the fitted :class:`MountainClustering` (its ``mountains_``, for recording).
    """

    centers_m: FloatArray
    labels: NDArray[np.int64]
    peaks: FloatArray
    mountain_centers_m: FloatArray
    mountain: MountainClustering


def object_centers(
    points_m: ArrayLike,
    *,
    n_nodes: int = 16,
    max_centers: int = 20,
    refine_with_fcm: bool = True,
    bounds: ArrayLike | None = None,
) -> ObjectCenters:
    """Cluster a 3-D point cloud (n, 3), metres, into object centres (for landmarks and obstacles).

    The mountain method on an ``n_nodes``^3 grid over the cloud's bounding box (or ``bounds``),
    Gaussian kernel (``kernel="squared"``, parameters from :func:`suggest_parameters`, stop by the
    background rule), then Fuzzy C-Means started from the mountain centres to move them off the
    grid. Any s-D cloud works; the names assume 3-D.
    """
    P = _as_points(points_m)
    m = MountainClustering(n_nodes, bounds=bounds, kernel="squared", max_centers=max_centers).fit(P)
    C = m.cluster_centers_
    if refine_with_fcm and len(C):
        f = FuzzyCMeans(init=C).fit(P)
        centers, labels = f.cluster_centers_, np.argmax(f.memberships_, axis=1)
    else:
        centers, labels = C, m.predict(P)
    return ObjectCenters(centers, labels.astype(np.int64), m.peaks_, C, m)
