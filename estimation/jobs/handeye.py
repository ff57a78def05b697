"""Hand/eye calibration (eye-in-hand or eye-to-hand) with uncertainty: the ``calgraph handeye`` job.

Reads a session from a JSON file (:mod:`calgraph.datasets.handeye_json`), a registered dataset, or
an image folder with a hand-poses file and camera info
(:func:`calgraph.estimation.handeye.images.session_from_images`; stations whose board is not found
are listed in the result's ``skipped_stations`` and on the log), checks observability, solves the
one-stage factor graph (or a closed form), reports X and Y with 1-sigma per axis and per-station
residuals, and records frames, target, camera frustum, covariance ellipsoids and residual series
(:func:`calgraph.estimation.state.layout.log_handeye`).
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import Any

import numpy as np

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import pose_error
from calgraph.estimation.handeye import LINEAR_METHODS, METHODS, RESIDUALS, ROBUST_KERNELS, SIGMA_GROUPS, calibrate
from calgraph.estimation.handeye.data import SETUPS, HandEyeData
from calgraph.estimation.jobs import _check
from calgraph.estimation.jobs.context import LogFn, ProgressFn, RunContext
from calgraph.estimation.robust import check_width
from calgraph.estimation.state.layout import frames_of, log_handeye
from calgraph.estimation.state.store import SharedState

__all__ = ["handeye"]


def _load(input: str | None, dataset: str | None, stations: int | None, seed: int, setup: str | None) -> HandEyeData:
    if input is not None:
        if not os.path.exists(input):
            raise InputError("no such file", path=input, field="--input")
        if input.lower().endswith(".samples"):
            from calgraph.datasets.easy_handeye import read_easy_handeye_samples

            return read_easy_handeye_samples(input, setup)
        from calgraph.datasets.handeye_json import load_handeye_json

        return load_handeye_json(input)
    from calgraph import datasets

    name = dataset or "handeye_synth"
    datasets.info(name, kind="handeye", field="--dataset")
    params: dict[str, Any] = {"seed": seed}
    if stations is not None:
        params["n_stations"] = stations
    try:
        data = datasets.load(name, **params)
    except TypeError:  # real datasets take no seed / n_stations
        data = datasets.load(name)
    if not isinstance(data, HandEyeData):
        raise InputError(f"dataset {name!r} did not load as a hand/eye session", field="--dataset")
    return data


def _load_images(
    images: str, hand_poses: str | None, camera_info: str | None, board: str | None, setup: str, ctx: RunContext
) -> tuple[HandEyeData, dict[str, Any]]:
    """The session of an image folder and the detection report (stations, skipped, PnP RMS)."""
    from calgraph.estimation.handeye.images import session_from_images

    for value, option in ((hand_poses, "--hand-poses"), (camera_info, "--camera-info"), (board, "--board")):
        if value is None:
            raise InputError("required with --images", field=option)
    assert hand_poses is not None and camera_info is not None and board is not None
    session = session_from_images(
        images,
        hand_poses,
        camera_info,
        board,
        setup=setup,
        progress=lambda it: ctx.progress(it, total=len(it), desc="detecting the board"),
    )
    for name, reason in session.skipped:
        ctx.log(f"handeye: skipped {name}: {reason}")
    report = {
        "stations": list(session.stations),
        "skipped_stations": [{"image": name, "reason": reason} for name, reason in session.skipped],
        "pnp_rms_px": session.reprojection_rms_px,
        "detectors": list(session.detectors),
    }
    return session.data, report


def _default_residual(data: HandEyeData) -> str:
    if data.T_cam_target is not None:
        return "pose"
    if data.observed_points is not None:
        return "position"
    return "reprojection"


def handeye(
    *,
    input: str | None = None,
    dataset: str | None = None,
    images: str | None = None,
    hand_poses: str | None = None,
    camera_info: str | None = None,
    board: str | None = None,
    setup: str | None = None,
    stations: int | None = None,
    method: str = "graph",
    residual: str | None = None,
    robust: str | None = None,
    robust_k: float | None = None,
    no_eiv: bool = False,
    refine_intrinsics: bool = False,
    estimate_sigmas: bool = False,
    sigma_groups: str = "auto",
    init: str = "axyb",
    cross_check: bool = False,
    seed: int = 0,
    state: SharedState | None = None,
    log: LogFn | None = None,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Calibrate X and Y of a hand/eye session and write it into ``state``; returns the result dict.

    Parameters are the options of ``calgraph handeye``: ``input`` (a hand/eye JSON file, or an
    easy_handeye2 ``.samples`` file: :mod:`calgraph.datasets.easy_handeye`), ``dataset``
    (a registered hand/eye dataset, default handeye_synth, ``stations`` for synthetic ones) or ``images``
    (an image folder) with ``hand_poses`` (file), ``camera_info`` (ROS or OpenCV YAML), ``board``
    (``chessboard:COLSxROWS:SQUARE_M`` or ``charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT]``) and ``setup``
    (eye_in_hand, the default, or eye_to_hand; also for a ``.samples`` file without calibration_type);
    ``method`` (graph or a closed form), ``residual`` (default: reprojection for an image folder;
    otherwise pose if camera poses are given, else position, else reprojection), ``robust`` and
    ``robust_k`` (kernel and threshold in sigmas), ``no_eiv`` (fix the hand
    poses), ``refine_intrinsics`` (reprojection residual: the camera intrinsics and distortion become
    variables with a prior at the camera info; the result's ``intrinsics``), ``estimate_sigmas``
    (the noise levels from the session by variance components first, grouped by ``sigma_groups``:
    auto, rot_trans, sources or hand_axes, see :func:`calgraph.estimation.handeye.sigmas.estimate_sigmas`),
    ``init`` (closed form for the start),
    ``cross_check`` (re-solve with CasADi). X and Y are 4x4 (metres); sigmas in degrees and metres.
    """
    _check.exclusive("--input", input is not None, "--dataset", dataset is not None)
    _check.exclusive("--input", input is not None, "--images", images is not None)
    _check.exclusive("--dataset", dataset is not None, "--images", images is not None)
    for given, option in (
        (input, "--input"),
        (dataset, "--dataset"),
        (images, "--images"),
        (hand_poses, "--hand-poses"),
        (camera_info, "--camera-info"),
        (board, "--board"),
    ):
        _check.text(given, option, optional=True)
    if images is None:
        for given, option in ((hand_poses, "--hand-poses"), (camera_info, "--camera-info"), (board, "--board")):
            if given is not None:
                raise InputError("only with --images", field=option)
    _check.choice(setup, SETUPS, "--setup", optional=True)
    if setup is not None and images is None and not (input or "").lower().endswith(".samples"):
        raise InputError("only with --images or an easy_handeye2 .samples --input", field="--setup")
    stations = _check.integer(stations, "--stations", optional=True)
    _check.choice(method, METHODS, "--method")
    _check.choice(residual, RESIDUALS, "--residual", optional=True)
    _check.choice(robust, ROBUST_KERNELS, "--robust", optional=True)
    robust_k = check_width(_check.number(robust_k, "--robust-k", optional=True), field="--robust-k")
    for value, option in (
        (no_eiv, "--no-eiv"),
        (refine_intrinsics, "--refine-intrinsics"),
        (estimate_sigmas, "--estimate-sigmas"),
        (cross_check, "--cross-check"),
    ):
        _check.flag(value, option)
    if refine_intrinsics and cross_check:
        raise InputError("the CasADi cross-check has no intrinsics variables; drop one", field="--refine-intrinsics")
    _check.choice(sigma_groups, SIGMA_GROUPS, "--sigma-groups")
    if sigma_groups != "auto" and not estimate_sigmas:
        raise InputError("only with --estimate-sigmas", field="--sigma-groups")
    _check.choice(init, sorted(LINEAR_METHODS), "--init")
    seed = _check.integer(seed, "--seed")
    ctx = RunContext.make(seed, state, log, progress)
    detection: dict[str, Any] = {}
    if images is not None:
        data, detection = _load_images(images, hand_poses, camera_info, board, setup or "eye_in_hand", ctx)
        residual = residual or "reprojection"
    else:
        data = _load(input, dataset, stations, ctx.seed, setup)
    residual = residual or _default_residual(data)
    ctx.log(f"handeye: {data.n_stations} stations, {data.setup}, method {method}, residual {residual}")
    from calgraph.estimation.handeye.observability import motion_advice

    motion = motion_advice(data)
    ctx.log(f"handeye: motions: {motion.message}")
    result = calibrate(
        data,
        method=method,
        residual=residual,
        robust=robust,
        robust_k=robust_k,
        errors_in_variables=not no_eiv,
        init=init,
        refine_intrinsics=refine_intrinsics,
        station_names=detection.get("stations"),
        estimate_noise=sigma_groups if estimate_sigmas else None,
    )
    sigmas_est = None
    if result.noise_estimate is not None:
        est = result.noise_estimate
        s = est.sigmas
        data = replace(data, sigmas=s)  # what the solve weighted with (also for the cross-check)
        sigmas_est = {
            "groups": est.groups,
            "hand_rot_deg": float(np.degrees(s.hand_rot_rad)),
            "hand_trans_m": s.hand_trans_m,
            "cam_rot_deg": float(np.degrees(s.cam_rot_rad)),
            "cam_trans_m": s.cam_trans_m,
            "point_m": s.point_m,
            "pixel_px": s.pixel_px,
            "redundancy": est.redundancy,
            # hand_axes: per hand-frame axis sigmas of the hand pose error (rotation deg, translation m)
            "hand_axes_rot_deg": None if est.hand_axes is None else np.degrees(est.hand_axes[:3]).tolist(),
            "hand_axes_trans_m": None if est.hand_axes is None else est.hand_axes[3:].tolist(),
            "iterations": len(est.history),
            "converged": est.converged,
        }
        ctx.log(f"handeye: estimated sigmas {sigmas_est}")
    for o in result.outliers:
        ctx.log(f"handeye: station {o.name} looks like an outlier ({o.residual}): {o.reason}; kept in the solve")
    out: dict[str, Any] = {
        "setup": data.setup,
        "frames": frames_of(data.setup),
        "source": data.source,
        "n_stations": data.n_stations,
        "method": result.method,
        "residual": result.residual,
        "X": result.X,
        "Y": result.Y,
        "sigma_rot_deg": result.sigma_rot_deg,
        "sigma_trans_m": result.sigma_trans_m,
        "sigma_rot_deg_Y": result.sigma_rot_deg_Y,
        "sigma_trans_m_Y": result.sigma_trans_m_Y,
        "cov_X": result.cov_X,
        "cov_Y": result.cov_Y,
        "iterations": result.iterations,
        "initial_cost": result.initial_cost,
        "final_cost": result.final_cost,
        "station_residuals": result.station_residuals,
        "observability": None if result.observability is None else result.observability.as_dict(),
        "solve_time_s": result.solve_time_s,
        "sigmas_estimated": sigmas_est,
        "motion": motion.as_dict(),
        "outlier_stations": [o.as_dict() for o in result.outliers],
        **detection,
    }
    if result.K is not None:
        from calgraph.estimation.handeye.intrinsics import INTRINSICS, intrinsics_vector

        assert data.K is not None and result.cov_intrinsics is not None
        out["intrinsics"] = {
            "names": list(INTRINSICS),
            "camera_info": intrinsics_vector(data.K, data.dist),
            "refined": intrinsics_vector(result.K, result.dist),
            "sigma": np.sqrt(np.diag(result.cov_intrinsics)),
            "K": result.K,
            "dist": result.dist,
        }
    if data.truth is not None:
        er, et = pose_error(result.X, data.truth.X)
        out["error_X"] = {"rot_deg": float(np.degrees(er)), "trans_mm": 1e3 * et}
    if cross_check:
        if result.method != "graph":
            raise InputError("--cross-check compares the graph solution; use --method graph", field="--cross-check")
        from calgraph.estimation.handeye.casadi import casadi_handeye

        assert result.X_init is not None and result.Y_init is not None
        ctx.log("handeye: cross-checking with CasADi/IPOPT ...")
        cc = casadi_handeye(
            data,
            result.X_init,
            result.Y_init,
            residual=residual,
            errors_in_variables=not no_eiv,
            robust=robust,
            robust_k=robust_k,
            reference=(result.X, result.final_cost),
        )
        out["cross_check"] = cc.as_dict()
    log_handeye(ctx.state, data, result)
    return out
