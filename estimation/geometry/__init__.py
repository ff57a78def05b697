"""Geometry on numpy arrays, one home for all of calgraph.

- :mod:`.lie`: SO(3), SE(3), SE(2): exp, log, compose, invert, mean, angles, quaternions, pose errors.
- :mod:`.camera`: pinhole (with plumb-bob distortion) and spherical camera models, projection.
- :mod:`.stereo`: rectified stereo projection, triangulation and its covariance.
- :mod:`.alignment`: least-squares similarity/rigid alignment of point sets (Umeyama, Kabsch).

numpy <-> gtsam types are in :mod:`calgraph.estimation.conversions`.
"""

from calgraph.estimation.geometry.alignment import Alignment, umeyama
from calgraph.estimation.geometry.camera import (
    CameraModel,
    PinholeCamera,
    SphericalCamera,
    camera_model,
    distortion5,
    project_points,
    project_points_with_jacobian,
)
from calgraph.estimation.geometry.lie import (
    adjoint,
    as_rotation,
    as_transform,
    compose_planar,
    invert_transform,
    matrices_from_quat_xyzw,
    matrix_from_quat_wxyz,
    mean_transform,
    planar_pose_from_matrix,
    planar_pose_matrix,
    pose_error,
    project_to_so3,
    quat_wxyz_from_matrix,
    quat_xyzw_from_matrices,
    relative_planar,
    rotation_about,
    rotation_angle,
    rotation_angles,
    skew,
    so3_exp,
    so3_exp_batch,
    so3_log,
    so3_log_batch,
    transform_from_rt,
    transform_from_twist,
    twist_from_transform,
    uniform_rotation,
)
from calgraph.estimation.geometry.stereo import (
    StereoParams,
    project_stereo,
    stereo_covariance_cam,
    triangulate_stereo,
)

__all__ = [
    "Alignment",
    "CameraModel",
    "PinholeCamera",
    "SphericalCamera",
    "StereoParams",
    "adjoint",
    "as_rotation",
    "as_transform",
    "camera_model",
    "compose_planar",
    "distortion5",
    "invert_transform",
    "matrices_from_quat_xyzw",
    "matrix_from_quat_wxyz",
    "mean_transform",
    "planar_pose_from_matrix",
    "planar_pose_matrix",
    "pose_error",
    "project_points",
    "project_points_with_jacobian",
    "project_stereo",
    "project_to_so3",
    "quat_wxyz_from_matrix",
    "quat_xyzw_from_matrices",
    "relative_planar",
    "rotation_about",
    "rotation_angle",
    "rotation_angles",
    "skew",
    "so3_exp",
    "so3_exp_batch",
    "so3_log",
    "so3_log_batch",
    "stereo_covariance_cam",
    "transform_from_rt",
    "transform_from_twist",
    "twist_from_transform",
    "triangulate_stereo",
    "umeyama",
    "uniform_rotation",
]
