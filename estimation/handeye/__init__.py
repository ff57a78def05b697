"""Hand/eye calibration (eye-in-hand and eye-to-hand): ``Y = A_i X B_i`` for every station i.

- :mod:`.data`: the input types (``HandEyeData``, ``HandEyeSigmas``, ``HandEyeTruth``, ``SETUPS``).
- :mod:`.residuals`: pose, position and reprojection residuals with their analytic identification Jacobians.
- :mod:`.graph`: the one-stage factor graph, its initial guess and solve with covariances (:func:`calibrate`).
- :mod:`.observability`: motion-spread test and the identification Jacobian's spectrum (degeneracy analysis).
- :mod:`.sigmas`: measurement noise levels from the data (variance component estimation).
- :mod:`.closed_form`: input checks, the equation terms, Tsai-Lenz, Park-Martin, Daniilidis, Kronecker AX = YB.
- :mod:`.casadi`: CasADi/IPOPT cross-check of the graph's cost.
- :mod:`.opencv`: adapters to OpenCV's ``calibrateHandEye`` and ``calibrateRobotWorldHandEye`` (baselines).
- :mod:`.pose_lm`: the pose-residual graph solved in numpy (stations vectorised, hands eliminated by Schur).
- :mod:`.intrinsics`: camera intrinsics as variables of the reprojection graph (packing, priors).
- :mod:`.outliers`: the outlier-station report (which stations, their residual, why; none dropped).
- :mod:`.consistency`: ground-truth-free consistency of a solution (target-pose spread, reprojection RMS).
- :mod:`.time_offset`: time alignment of pose streams (SLERP interpolation, association, clock offset).
- :mod:`.images`: a session from an image folder, a hand-poses file and camera info (:func:`session_from_images`).
- :mod:`.trials`: the hand/eye Monte Carlo trial of the batch registry.
- :mod:`.planning`: next-best stations on a robot (URDF, joint limits, board in view): :func:`plan_stations`.

Importing this package is cheap: the names below are loaded from their module on first use (the
graph modules import gtsam, :mod:`.casadi` imports casadi, :mod:`.opencv` imports cv2 when called).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from calgraph import _lazy

if TYPE_CHECKING:
    from calgraph.estimation.handeye.casadi import CrossCheck, casadi_handeye
    from calgraph.estimation.handeye.closed_form import (
        LINEAR_METHODS,
        MIN_STATIONS,
        check_handeye_data,
        daniilidis,
        equation_terms,
        kronecker_axyb,
        park_martin,
        relative_motions,
        solve_linear,
        tsai_lenz,
    )
    from calgraph.estimation.handeye.consistency import (
        PoseSpread,
        mean_pose,
        pose_spread,
        predicted_Y,
        reprojection_rms,
        target_spread,
    )
    from calgraph.estimation.handeye.data import SETUPS, HandEyeData, HandEyeSigmas, HandEyeTruth
    from calgraph.estimation.handeye.graph import (
        METHODS,
        ROBUST_KERNELS,
        X_KEY,
        Y_KEY,
        HandEyeResult,
        build_graph,
        calibrate,
        camera_poses_from_points,
        hand_key,
        initial_guess,
        station_residuals,
    )
    from calgraph.estimation.handeye.images import IMAGE_SUFFIXES, parse_board, session_from_images
    from calgraph.estimation.handeye.observability import (
        MotionAdvice,
        Observability,
        analyse_observability,
        check_motion_spread,
        motion_advice,
        stacked_jacobian,
    )
    from calgraph.estimation.handeye.opencv import (
        HAND_EYE_METHODS,
        ROBOT_WORLD_METHODS,
        from_opencv_hand_eye,
        from_opencv_robot_world,
        opencv_hand_eye,
        opencv_robot_world,
        to_opencv_hand_eye,
        to_opencv_robot_world,
    )
    from calgraph.estimation.handeye.outliers import OutlierStation, find_outlier_stations
    from calgraph.estimation.handeye.planning import Robot, StationPlan, load_robot, plan_stations
    from calgraph.estimation.handeye.pose_lm import solve_pose_graph
    from calgraph.estimation.handeye.residuals import (
        RESIDUALS,
        pose_residual,
        position_residual,
        reprojection_residual,
    )
    from calgraph.estimation.handeye.sigmas import SIGMA_GROUPS, SigmaEstimate, estimate_sigmas
    from calgraph.estimation.handeye.time_offset import associate_streams, estimate_time_offset, interpolate_poses
    from calgraph.estimation.handeye.trials import handeye_trial

#: module (relative to this package) -> its public names, re-exported here
_MODULES: dict[str, tuple[str, ...]] = {
    "data": ("SETUPS", "HandEyeData", "HandEyeSigmas", "HandEyeTruth"),
    "residuals": ("RESIDUALS", "pose_residual", "position_residual", "reprojection_residual"),
    "graph": (
        "METHODS",
        "ROBUST_KERNELS",
        "X_KEY",
        "Y_KEY",
        "HandEyeResult",
        "build_graph",
        "calibrate",
        "camera_poses_from_points",
        "hand_key",
        "initial_guess",
        "station_residuals",
    ),
    "observability": (
        "Observability",
        "MotionAdvice",
        "analyse_observability",
        "check_motion_spread",
        "motion_advice",
        "stacked_jacobian",
    ),
    "sigmas": ("SIGMA_GROUPS", "SigmaEstimate", "estimate_sigmas"),
    "closed_form": (
        "LINEAR_METHODS",
        "MIN_STATIONS",
        "check_handeye_data",
        "daniilidis",
        "equation_terms",
        "kronecker_axyb",
        "park_martin",
        "relative_motions",
        "solve_linear",
        "tsai_lenz",
    ),
    "casadi": ("CrossCheck", "casadi_handeye"),
    "opencv": (
        "HAND_EYE_METHODS",
        "ROBOT_WORLD_METHODS",
        "from_opencv_hand_eye",
        "from_opencv_robot_world",
        "opencv_hand_eye",
        "opencv_robot_world",
        "to_opencv_hand_eye",
        "to_opencv_robot_world",
    ),
    "consistency": ("PoseSpread", "mean_pose", "pose_spread", "predicted_Y", "reprojection_rms", "target_spread"),
    "outliers": ("OutlierStation", "find_outlier_stations"),
    "pose_lm": ("solve_pose_graph",),
    "time_offset": ("associate_streams", "estimate_time_offset", "interpolate_poses"),
    "trials": ("handeye_trial",),
    "images": ("IMAGE_SUFFIXES", "parse_board", "session_from_images"),
    "planning": ("Robot", "StationPlan", "load_robot", "plan_stations"),
}
_HOME = {name: module for module, names in _MODULES.items() for name in names}

__all__ = [
    "SETUPS",
    "HandEyeData",
    "HandEyeSigmas",
    "HandEyeTruth",
    "RESIDUALS",
    "pose_residual",
    "position_residual",
    "reprojection_residual",
    "METHODS",
    "ROBUST_KERNELS",
    "X_KEY",
    "Y_KEY",
    "HandEyeResult",
    "build_graph",
    "calibrate",
    "camera_poses_from_points",
    "hand_key",
    "initial_guess",
    "station_residuals",
    "Observability",
    "analyse_observability",
    "check_motion_spread",
    "stacked_jacobian",
    "MotionAdvice",
    "motion_advice",
    "SIGMA_GROUPS",
    "SigmaEstimate",
    "estimate_sigmas",
    "LINEAR_METHODS",
    "MIN_STATIONS",
    "check_handeye_data",
    "daniilidis",
    "equation_terms",
    "kronecker_axyb",
    "park_martin",
    "relative_motions",
    "solve_linear",
    "tsai_lenz",
    "CrossCheck",
    "casadi_handeye",
    "HAND_EYE_METHODS",
    "ROBOT_WORLD_METHODS",
    "from_opencv_hand_eye",
    "from_opencv_robot_world",
    "opencv_hand_eye",
    "opencv_robot_world",
    "to_opencv_hand_eye",
    "to_opencv_robot_world",
    "PoseSpread",
    "mean_pose",
    "pose_spread",
    "predicted_Y",
    "target_spread",
    "reprojection_rms",
    "OutlierStation",
    "find_outlier_stations",
    "solve_pose_graph",
    "associate_streams",
    "estimate_time_offset",
    "interpolate_poses",
    "handeye_trial",
    "IMAGE_SUFFIXES",
    "parse_board",
    "session_from_images",
    "Robot",
    "StationPlan",
    "load_robot",
    "plan_stations",
]


def __getattr__(name: str) -> Any:
    return _lazy.load(__name__, _HOME, name)


def __dir__() -> list[str]:
    return _lazy.names(__name__, _HOME)
