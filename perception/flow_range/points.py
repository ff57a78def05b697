"""From a range image to the world: back-projection of every finite pixel."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import CameraModel, PinholeCamera, SphericalCamera, as_transform, camera_model

__all__ = ["range_to_points"]

FloatArray = NDArray[np.float64]


def range_to_points(range_m: ArrayLike, camera: CameraModel | ArrayLike, T_world_cam: ArrayLike) -> FloatArray:
    """World points (N, 3), metres, of every finite pixel of ``range_m`` (H, W), in row-major pixel order.

    ``camera`` is a :class:`PinholeCamera`/:class:`SphericalCamera` or a (3, 3)
    ``K``; ``T_world_cam`` (4, 4) is the pose of the camera that saw the range
    image. A camera point is ``range * ray``; the world point is ``T_world_cam`` applied to it.
    """
    r = np.asarray(range_m, dtype=float)
    if r.ndim != 2:
        raise InputError(f"range image must be (H, W), got {r.shape}", field="range_m")
    cam = camera if isinstance(camera, (PinholeCamera, SphericalCamera)) else camera_model(K=camera)
    T = as_transform(T_world_cam, field="T_world_cam")
    d = cam.rays(r.shape)
    ok = np.isfinite(r)
    p_cam = d[ok] * r[ok][:, None]
    return p_cam @ T[:3, :3].T + T[:3, 3]
