"""Mountain-method clustering (Yager & Filev 1994), subtractive clustering (Chiu 1994), Fuzzy C-Means.

- ``checks``: input checks shared by the modules below (private helpers).
- ``grids``: node grids over the data's bounding box (:func:`grid_axes`, :func:`grid_nodes`).
- ``exact``: the exact mountain function (:func:`kernel_sums`, :func:`grid_mountain`).
- ``fft``: the approximate mountain function on uniform grids, binning + FFT (:func:`approx_mountain`).
- ``parameters``: the scale rule for ``alpha``, ``beta``, ``delta`` (:func:`suggest_parameters`).
- ``estimators``: the sklearn-style estimators :class:`MountainClustering`,
  :class:`SubtractiveClustering`, :class:`FuzzyCMeans` (and the FCM formulas).
- ``objects``: point clouds -> object centres (:func:`object_centers`).
"""

from calgraph.perception.mountain.estimators import (
    FuzzyCMeans,
    MountainClustering,
    SubtractiveClustering,
    fcm_memberships,
    fcm_objective,
)
from calgraph.perception.mountain.exact import grid_mountain, kernel_sums
from calgraph.perception.mountain.fft import ApproxMountain, approx_mountain
from calgraph.perception.mountain.grids import grid_axes, grid_nodes
from calgraph.perception.mountain.objects import ObjectCenters, object_centers
from calgraph.perception.mountain.parameters import ScaleParameters, suggest_parameters

__all__ = [
    "object_centers",
    "ObjectCenters",
    "MountainClustering",
    "SubtractiveClustering",
    "FuzzyCMeans",
    "ApproxMountain",
    "ScaleParameters",
    "grid_axes",
    "grid_nodes",
    "kernel_sums",
    "grid_mountain",
    "approx_mountain",
    "suggest_parameters",
    "fcm_memberships",
    "fcm_objective",
]
