"""The hand/eye calibration input, shared by every loader and generator.

Two setups, one equation. With ``A_i`` the hand pose measurement and ``B_i``
the camera's measurement of the target at station i:

- eye-in-hand: camera on the hand, target fixed in the base.
  ``T_base_target = T_base_hand_i @ X @ T_cam_target_i`` with
  ``X = T_hand_cam`` and ``Y = T_base_target``.
- eye-to-hand: camera fixed in the base, target on the hand.
  ``T_base_cam @ T_cam_target_i = T_base_hand_i @ T_hand_target`` with
  ``X = T_base_cam`` and ``Y = T_hand_target``; equivalently the eye-in-hand
  equation with ``T_base_hand_i`` replaced by its inverse.

Measurements come as full poses ``T_cam_target`` (N, 4, 4), or target
points seen in the camera frame (position only, no orientation), or pixels of
known target points (reprojection). Unseen points are NaN.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["SETUPS", "HandEyeSigmas", "HandEyeTruth", "HandEyeData"]

SETUPS = ("eye_in_hand", "eye_to_hand")

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class HandEyeSigmas:
    """Measurement noise, 1-sigma per axis: hand and camera poses (rad, m), points (m), pixels (px)."""

    hand_rot_rad: float = np.deg2rad(0.1)
    hand_trans_m: float = 1e-3
    cam_rot_rad: float = np.deg2rad(0.1)
    cam_trans_m: float = 1e-3
    point_m: float = 1e-3
    pixel_px: float = 0.5


@dataclass(frozen=True)
class HandEyeTruth:
    """Simulated truth: ``X`` (4, 4), ``Y`` (4, 4), the true hand poses (N, 4, 4), outlier station flags (N,)."""

    X: FloatArray
    Y: FloatArray
    T_base_hand: FloatArray
    outliers: NDArray[np.bool_] | None = None


@dataclass(frozen=True)
class HandEyeData:
    """One calibration session.

    Attributes
    ----------
    setup
        "eye_in_hand" or "eye_to_hand".
    T_base_hand
        (N, 4, 4) measured hand poses in the robot base frame, metres.
    T_cam_target
        (N, 4, 4) measured target poses in the camera frame, or None (position-only / pixels).
    target_points
        (M, 3) known target points in the target frame, metres, or None.
    observed_points
        (N, M, 3) the target points measured in the camera frame (NaN where unseen), or None.
    pixels
        (N, M, 2) pixel coordinates of the target points (NaN where unseen), or None.
    K, dist, image_size
        Pinhole intrinsics (3, 3), OpenCV plumb-bob distortion (k1, k2, p1, p2, k3),
        (width, height) px; None where not known.
    sigmas
        The noise the data is believed to have (used to weight the factors).
    truth
        Ground truth for synthetic data, None for real data.
    joints
        (N, n_joints) joint angles in radians, if known.
    source
        Where the data came from (file, generator and seed).
    """

    setup: str
    T_base_hand: FloatArray
    T_cam_target: FloatArray | None = None
    target_points: FloatArray | None = None
    observed_points: FloatArray | None = None
    pixels: FloatArray | None = None
    K: FloatArray | None = None
    dist: FloatArray | None = None
    image_size: tuple[int, int] | None = None
    sigmas: HandEyeSigmas = field(default_factory=HandEyeSigmas)
    truth: HandEyeTruth | None = None
    joints: FloatArray | None = None
    source: str = ""

    @property
    def n_stations(self) -> int:
        return int(self.T_base_hand.shape[0])

    def stations(self, idx: Any) -> HandEyeData:
        """The stations ``idx`` (an index array or a slice) as a session of their own, without ``truth``
        (its per-station fields are not cut)."""

        def cut(a: Any) -> Any:
            return None if a is None else np.asarray(a)[idx]

        return replace(
            self,
            T_base_hand=np.asarray(self.T_base_hand)[idx],
            T_cam_target=cut(self.T_cam_target),
            observed_points=cut(self.observed_points),
            pixels=cut(self.pixels),
            joints=cut(self.joints),
            truth=None,
        )
