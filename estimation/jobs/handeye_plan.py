"""Next-best stations for hand/eye calibration: the ``calgraph handeye-plan`` job.

Reads the session recorded so far (a hand/eye JSON file, :mod:`calgraph.datasets.handeye_json`, or
an easy_handeye2 ``.samples`` file) or none (planning from scratch from ``--x-guess`` and
``--board-pose``), the robot (``--urdf FILE`` or, explicitly, a packaged arm ``--robot NAME``),
and proposes the next ``--k`` joint configurations that most reduce the covariance of X
(:func:`calgraph.estimation.handeye.planning.plan_stations`). The proposal is written as JSON
(atomically) to ``--write`` and recorded (:func:`calgraph.estimation.state.layout.log_handeye_plan`).
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import to_jsonable, write_atomic
from calgraph.estimation.handeye.data import SETUPS, HandEyeData
from calgraph.estimation.handeye.planning import CRITERIA, ROBOT_NAMES, StationPlan, load_robot, plan_stations
from calgraph.estimation.handeye.residuals import RESIDUALS
from calgraph.estimation.jobs import _check
from calgraph.estimation.jobs.context import LogFn, ProgressFn, RunContext
from calgraph.estimation.state.layout import frames_of, log_handeye_plan
from calgraph.estimation.state.store import SharedState

__all__ = ["handeye_plan", "plan_to_dict"]


def _session(input: str, setup: str | None) -> HandEyeData:
    if not os.path.exists(input):
        raise InputError("no such file", path=input, field="--input")
    if input.lower().endswith(".samples"):
        from calgraph.datasets.easy_handeye import read_easy_handeye_samples

        return read_easy_handeye_samples(input, setup)
    from calgraph.datasets.handeye_json import load_handeye_json

    return load_handeye_json(input)


def _pose(path: str | None, option: str) -> Any:
    if path is None:
        return None
    from calgraph.datasets.handeye_real import read_pose_file

    if not os.path.exists(path):
        raise InputError("no such file", path=path, field=option)
    return read_pose_file(path)


def plan_to_dict(plan: StationPlan, robot_source: str, hand_frame: str) -> dict[str, Any]:
    """The proposal as a JSON-able dict (the ``--write`` file and the ``stations`` of the result)."""
    stations = []
    for i in range(len(plan.gains)):
        stations.append(
            {
                "q": plan.q[i],
                "T_base_hand": plan.T_base_hand[i],
                "T_cam_target": plan.T_cam_target[i],
                "gain": float(plan.gains[i]),
                "tilt_deg": float(plan.tilt_deg[i]),
                "sigma_rot_deg_after": plan.sigma_rot_deg_after[i],
                "sigma_trans_m_after": plan.sigma_trans_m_after[i],
            }
        )
    return {
        "robot": robot_source,
        "hand_frame": hand_frame,
        "joint_names": plan.joint_names,
        "setup": plan.setup,
        "frames": frames_of(plan.setup),
        "criterion": plan.criterion,
        "X": plan.X,
        "Y": plan.Y,
        "degenerate_session": plan.degenerate_session,
        "n_candidates": plan.n_candidates,
        "sigma_rot_deg_before": plan.sigma_rot_deg_before,
        "sigma_trans_m_before": plan.sigma_trans_m_before,
        "stations": stations,
    }


def handeye_plan(
    *,
    input: str | None = None,
    urdf: str | None = None,
    robot: str | None = None,
    hand_frame: str | None = None,
    setup: str | None = None,
    camera_info: str | None = None,
    board: str | None = None,
    board_pose: str | None = None,
    x_guess: str | None = None,
    k: int = 5,
    criterion: str = "D",
    residual: str | None = None,
    candidates: int = 300,
    max_tilt_deg: float = 50.0,
    floor_z: float | None = None,
    write: str = "handeye_plan.json",
    seed: int = 0,
    state: SharedState | None = None,
    log: LogFn | None = None,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Propose the next ``k`` stations of a hand/eye session; returns the result dict.

    Parameters are the options of ``calgraph handeye-plan``: ``input`` (the session so far; None
    plans from scratch and then needs ``x_guess``, ``board_pose`` and ``setup``), ``urdf`` (the
    robot's URDF) or ``robot`` (a packaged example-robot-data arm, by name), ``hand_frame`` (the
    frame whose pose the session's hand poses are; default ``tool0`` or the model's last frame),
    ``camera_info`` (ROS or OpenCV YAML; default the session's intrinsics), ``board``
    (``chessboard:COLSxROWS:SQUARE_M`` or ``charuco:...``; default the session's target points),
    ``board_pose`` (a 4x4 text file: Y, i.e. ``T_base_target`` eye-in-hand, overriding the
    session's estimate) and ``x_guess`` (4x4: a nominal X, e.g. the CAD mount; used to linearise
    when the session leaves X unobservable, or as X when planning from scratch); ``k``,
    ``criterion`` (D or E), ``residual`` (the estimator's residual the information is for),
    ``candidates`` (feasible stations sampled), ``max_tilt_deg`` (largest angle between optical
    axis and board normal), ``floor_z`` (keep every joint, the hand and the camera above this
    height in the base frame, metres), ``write`` (the proposal's JSON file, written atomically).
    """
    for given, option in (
        (input, "--input"),
        (urdf, "--urdf"),
        (hand_frame, "--hand-frame"),
        (camera_info, "--camera-info"),
        (board, "--board"),
        (board_pose, "--board-pose"),
        (x_guess, "--x-guess"),
        (write, "--write"),
    ):
        _check.text(given, option, optional=option != "--write")
    _check.exclusive("--urdf", urdf is not None, "--robot", robot is not None)
    _check.choice(robot, ROBOT_NAMES, "--robot", optional=True)
    if urdf is None and robot is None:
        raise InputError("give the robot: --urdf FILE (or a packaged arm with --robot NAME)", field="--urdf")
    _check.choice(setup, SETUPS, "--setup", optional=True)
    k = _check.integer(k, "--k", minimum=1)
    _check.choice(criterion, CRITERIA, "--criterion")
    _check.choice(residual, RESIDUALS, "--residual", optional=True)
    candidates = _check.integer(candidates, "--candidates", minimum=1)
    max_tilt_deg = _check.number(max_tilt_deg, "--max-tilt-deg")
    if not 0.0 < max_tilt_deg < 90.0:
        raise InputError(f"expected an angle in (0, 90) degrees, got {max_tilt_deg}", field="--max-tilt-deg")
    floor_z = _check.number(floor_z, "--floor-z", optional=True)
    if floor_z is not None and not np.isfinite(floor_z):
        raise InputError(f"expected a finite height in metres, got {floor_z}", field="--floor-z")
    seed = _check.integer(seed, "--seed")
    ctx = RunContext.make(seed, state, log, progress)

    arm = load_robot(urdf, robot=robot, hand_frame=hand_frame)
    session = _session(str(input), setup) if input is not None else None
    X_guess = _pose(x_guess, "--x-guess")
    Y = _pose(board_pose, "--board-pose")
    if session is None:
        for value, option in ((X_guess, "--x-guess"), (Y, "--board-pose")):
            if value is None:
                raise InputError("required without --input (planning from scratch)", field=option)
    camera = None
    if camera_info is not None:
        from calgraph.datasets.handeye_real import read_camera_info
        from calgraph.estimation.handeye.planning import camera_from_intrinsics

        if not os.path.exists(camera_info):
            raise InputError("no such file", path=camera_info, field="--camera-info")
        ci = read_camera_info(camera_info)
        camera = camera_from_intrinsics(ci.K, ci.image_size, ci.dist)
    board_points = None
    if board is not None:
        from calgraph.estimation.handeye.images import parse_board

        board_points = np.asarray(parse_board(board).points, dtype=float)
    ctx.log(
        f"handeye-plan: robot {arm.source}, hand frame {arm.hand_frame}; "
        + (f"session of {session.n_stations} stations" if session is not None else "no session (from scratch)")
    )
    ctx.log(f"handeye-plan: sampling {candidates} feasible candidates ...")
    plan = plan_stations(
        arm,
        session=session,
        X=X_guess if session is None else None,
        Y=Y,
        X_guess=X_guess,
        setup=(setup or "eye_in_hand") if session is None else None,
        k=k,
        residual=residual,
        criterion=criterion,
        camera=camera,
        board_points=board_points,
        n_candidates=candidates,
        max_tilt_deg=max_tilt_deg,
        floor_z=floor_z,
        seed=ctx.seed,
    )
    if plan.degenerate_session:
        ctx.log("handeye-plan: the session alone leaves X unobservable; linearised with the planning prior")
    out = plan_to_dict(plan, arm.source, arm.hand_frame)
    path = write_atomic(write, json.dumps(to_jsonable(out), indent=1, allow_nan=False) + "\n", field="--write")
    used_board = board_points if board_points is not None else np.asarray(session.target_points)  # type: ignore[union-attr]
    if camera is not None:
        K, size = camera.K, (camera.width, camera.height)
    else:
        assert session is not None and session.K is not None and session.image_size is not None
        K, size = session.K, session.image_size
    log_handeye_plan(
        ctx.state,
        plan,
        used_board,
        K,
        size,
        session_hands=None if session is None else session.T_base_hand,
    )
    out["n_stations_session"] = 0 if session is None else session.n_stations
    out["written"] = str(path)
    return out
