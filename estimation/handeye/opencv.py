"""Adapters between :class:`HandEyeData` and OpenCV's hand/eye argument conventions.

OpenCV names a transform ``a2b`` for the map of points from frame a to frame
b, i.e. our ``T_b_a``. Its two calibration functions:

``cv2.calibrateHandEye(R_gripper2base, t_gripper2base, R_target2cam, t_target2cam)``
    -> ``R_cam2gripper, t_cam2gripper``; model ``T_base_target =
    T_base_gripper @ T_gripper_cam @ T_cam_target`` (AX = XB, Tsai & Lenz
    1989; Park & Martin 1994; Horaud & Dornaika 1995; Andreff et al. 1999;
    Daniilidis 1999).

    - eye-in-hand: gripper2base = ``T_base_hand``, target2cam =
      ``T_cam_target``; output cam2gripper = ``T_hand_cam = X``.
    - eye-to-hand (OpenCV documentation's recipe): pass base2gripper =
      ``inv(T_base_hand)`` in the gripper2base slot; the output is then
      cam2base = ``T_base_cam = X``.

``cv2.calibrateRobotWorldHandEye(R_world2cam, t_world2cam, R_base2gripper, t_base2gripper)``
    -> ``R_base2world, t_base2world, R_gripper2cam, t_gripper2cam``; model
    ``T_cam_world = T_cam_gripper @ T_gripper_base @ T_base_world``
    (AX = ZB, Shah 2013; Li et al. 2010), world = target.

    - eye-in-hand: world2cam = ``T_cam_target``, base2gripper =
      ``inv(T_base_hand)``; ``X = inv(gripper2cam)``, ``Y = T_base_target =
      inv(base2world)``.
    - eye-to-hand: our ``T_cam_target = inv(X) @ T_base_hand @ Y`` has the same
      form with OpenCV's "gripper" = our base and "base" = our hand:
      base2gripper = ``T_base_hand``; ``X = T_base_cam = inv(gripper2cam)``,
      ``Y = T_hand_target = inv(base2world)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import invert_transform, transform_from_rt
from calgraph.estimation.handeye.data import HandEyeData

__all__ = [
    "HAND_EYE_METHODS",
    "ROBOT_WORLD_METHODS",
    "to_opencv_hand_eye",
    "from_opencv_hand_eye",
    "to_opencv_robot_world",
    "from_opencv_robot_world",
    "opencv_hand_eye",
    "opencv_robot_world",
]

FloatArray = NDArray[np.float64]
RT = tuple[list[FloatArray], list[FloatArray]]


def _cv2() -> Any:
    import cv2

    return cv2


def _methods() -> tuple[dict[str, int], dict[str, int]]:
    cv2 = _cv2()
    he = {
        "tsai": cv2.CALIB_HAND_EYE_TSAI,
        "park": cv2.CALIB_HAND_EYE_PARK,
        "horaud": cv2.CALIB_HAND_EYE_HORAUD,
        "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
        "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
    }
    rw = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
    return he, rw


HAND_EYE_METHODS: tuple[str, ...] = ("tsai", "park", "horaud", "andreff", "daniilidis")
ROBOT_WORLD_METHODS: tuple[str, ...] = ("shah", "li")


def _split(T: FloatArray) -> RT:
    return [np.ascontiguousarray(t[:3, :3]) for t in T], [np.ascontiguousarray(t[:3, 3:4]) for t in T]


def _camera_poses(data: HandEyeData) -> FloatArray:
    if data.T_cam_target is None:
        raise InputError("OpenCV's hand/eye solvers need camera poses T_cam_target", field="camera_poses")
    C = np.asarray(data.T_cam_target, dtype=float)
    if not np.all(np.isfinite(C)):
        bad = np.flatnonzero(~np.isfinite(C).all(axis=(1, 2)))
        raise InputError(f"camera poses of stations {bad.tolist()} are not finite", field="camera_poses")
    return C


def to_opencv_hand_eye(
    data: HandEyeData,
) -> tuple[list[FloatArray], list[FloatArray], list[FloatArray], list[FloatArray]]:
    """``(R_gripper2base, t_gripper2base, R_target2cam, t_target2cam)`` for ``cv2.calibrateHandEye``.

    Lists of N (3, 3) rotations and (3, 1) translations (metres). For
    eye-to-hand the first pair holds ``inv(T_base_hand)`` (OpenCV's recipe).
    """
    H = np.asarray(data.T_base_hand, dtype=float)
    if data.setup == "eye_to_hand":
        H = np.stack([invert_transform(h) for h in H])
    Rg, tg = _split(H)
    Rc, tc = _split(_camera_poses(data))
    return Rg, tg, Rc, tc


def from_opencv_hand_eye(setup: str, R: ArrayLike, t: ArrayLike) -> FloatArray:
    """Our ``X`` (4, 4) from ``cv2.calibrateHandEye``'s output: ``T_hand_cam`` or ``T_base_cam`` (eye-to-hand)."""
    del setup  # the same mapping for both setups (the setup is encoded in the inputs)
    return transform_from_rt(np.asarray(R, dtype=float), np.asarray(t, dtype=float).reshape(3))


def to_opencv_robot_world(
    data: HandEyeData,
) -> tuple[list[FloatArray], list[FloatArray], list[FloatArray], list[FloatArray]]:
    """``(R_world2cam, t_world2cam, R_base2gripper, t_base2gripper)`` for ``cv2.calibrateRobotWorldHandEye``.

    world2cam = ``T_cam_target``; base2gripper = ``inv(T_base_hand)``
    (eye-in-hand) or ``T_base_hand`` (eye-to-hand).
    """
    H = np.asarray(data.T_base_hand, dtype=float)
    if data.setup == "eye_in_hand":
        H = np.stack([invert_transform(h) for h in H])
    Rw, tw = _split(_camera_poses(data))
    Rb, tb = _split(H)
    return Rw, tw, Rb, tb


def from_opencv_robot_world(
    setup: str, R_base2world: ArrayLike, t_base2world: ArrayLike, R_gripper2cam: ArrayLike, t_gripper2cam: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Our ``(X, Y)`` from ``cv2.calibrateRobotWorldHandEye``'s outputs (X = inv(Z), Y = inv(world pose))."""
    del setup  # the same mapping for both setups (the setup is encoded in the inputs)
    Y = invert_transform(transform_from_rt(np.asarray(R_base2world, float), np.asarray(t_base2world, float).reshape(3)))
    X = invert_transform(
        transform_from_rt(np.asarray(R_gripper2cam, float), np.asarray(t_gripper2cam, float).reshape(3))
    )
    return X, Y


def opencv_hand_eye(data: HandEyeData, method: str = "tsai") -> FloatArray:
    """Run ``cv2.calibrateHandEye`` with ``method`` in :data:`HAND_EYE_METHODS` on ``data``; returns our X (4, 4)."""
    he, _ = _methods()
    if method not in he:
        raise InputError(f"unknown OpenCV hand/eye method {method!r}; known: {list(he)}", field="method")
    R, t = _cv2().calibrateHandEye(*to_opencv_hand_eye(data), method=he[method])
    return from_opencv_hand_eye(data.setup, R, t)


def opencv_robot_world(data: HandEyeData, method: str = "shah") -> tuple[FloatArray, FloatArray]:
    """Run ``cv2.calibrateRobotWorldHandEye`` (``method`` in :data:`ROBOT_WORLD_METHODS`); returns our (X, Y)."""
    _, rw = _methods()
    if method not in rw:
        raise InputError(f"unknown OpenCV robot-world method {method!r}; known: {list(rw)}", field="method")
    Rbw, tbw, Rgc, tgc = _cv2().calibrateRobotWorldHandEye(*to_opencv_robot_world(data), method=rw[method])
    return from_opencv_robot_world(data.setup, Rbw, tbw, Rgc, tgc)
