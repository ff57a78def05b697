"""``calgraph handeye``: hand/eye calibration (eye-in-hand or eye-to-hand) with uncertainty.

Reads a session from a JSON file (:mod:`datasets.handeye_json`) or a registered dataset,
checks observability, solves the one-stage factor graph (or a closed form), reports X and Y
with 1-sigma per axis and per-station residuals, and records frames, target, camera frustum,
covariance ellipsoids and residual series.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import numpy as np

from calgraph.estimation.cli import JobContext
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import pose_error
from calgraph.estimation.handeye import METHODS, RESIDUALS, ROBUST_KERNELS, HandEyeResult, calibrate
from calgraph.estimation.handeye.closed_form import LINEAR_METHODS
from calgraph.estimation.handeye.data import HandEyeData
from calgraph.estimation.recording import View
from calgraph.estimation.state import Calibration, Camera, SharedState

HELP = "hand/eye calibration: one-stage factor graph with observability check, covariance and residuals"

VIEWS = [
    View("3d", "calibration", "hand/eye"),
    View("series", "calibration/residuals", "station residuals"),
    View("text", "calibration/summary", "summary"),
]

_DEFAULT_K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--input", metavar="FILE.json", help="session in calgraph's hand/eye JSON format")
    src.add_argument(
        "--dataset", default=None, help="registered hand/eye dataset (default handeye_synth; see `calgraph datasets`)"
    )
    p.add_argument("--stations", type=int, default=None, help="number of stations for synthetic datasets")
    p.add_argument("--method", default="graph", choices=METHODS, help="estimator (default graph: one-stage)")
    p.add_argument(
        "--residual",
        default=None,
        choices=RESIDUALS,
        help="graph residual (default: pose if camera poses are given, else position, else reprojection)",
    )
    p.add_argument("--robust", default=None, choices=ROBUST_KERNELS, help="robust kernel on each station")
    p.add_argument("--robust-k", type=float, default=None, help="kernel threshold in sigmas")
    p.add_argument(
        "--no-eiv", action="store_true", help="fix the hand poses (no errors in variables; underestimates sigma)"
    )
    p.add_argument(
        "--estimate-sigmas",
        action="store_true",
        help="rescale the rotation and translation sigmas to the data (variance components) before solving",
    )
    p.add_argument("--init", default="axyb", choices=sorted(LINEAR_METHODS), help="closed form for the start")
    p.add_argument(
        "--cross-check", action="store_true", help="re-solve the same cost with CasADi and print the difference"
    )


def _load(args: argparse.Namespace, ctx: JobContext) -> HandEyeData:
    if args.input is not None:
        if not os.path.isfile(args.input):
            raise InputError("no such file", path=args.input, field="--input")
        from calgraph.datasets.handeye_json import load_handeye_json

        return load_handeye_json(args.input)
    from calgraph import datasets

    name = args.dataset or "handeye_synth"
    info = datasets.info(name)
    if info.kind != "handeye":
        raise InputError(f"dataset {name!r} is a {info.kind} dataset, not handeye", field="--dataset")
    params: dict[str, Any] = {"seed": ctx.seed}
    if args.stations is not None:
        params["n_stations"] = args.stations
    try:
        data = datasets.load(name, **params)
    except TypeError:  # real datasets take no seed / n_stations
        data = datasets.load(name)
    if not isinstance(data, HandEyeData):
        raise InputError(f"dataset {name!r} did not load as a hand/eye session", field="--dataset")
    return data


def _default_residual(data: HandEyeData) -> str:
    if data.T_cam_target is not None:
        return "pose"
    if data.observed_points is not None:
        return "position"
    return "reprojection"


def frames_of(setup: str) -> dict[str, str]:
    """What X and Y are for a setup."""
    if setup == "eye_in_hand":
        return {"X": "T_hand_cam", "Y": "T_base_target"}
    return {"X": "T_base_cam", "Y": "T_hand_target"}


def log_handeye(state: SharedState, data: HandEyeData, result: HandEyeResult, prefix: str = "calibration") -> None:
    """Write a calibration into the shared state.

    Entities (eye-in-hand; eye-to-hand swaps which frame moves): ``{prefix}/base`` the robot base;
    ``{prefix}/base/hand`` the (estimated, else measured) hand pose per station on the ``step``
    timeline; ``X`` as a Calibration record with its covariance ellipsoid and the camera frustum
    (Pinhole) under it; ``Y`` (the target) with its points; the measured target pose per
    station; per-station residuals as Scalars under ``{prefix}/residuals``; a summary text.
    """
    H = result.T_base_hand if result.T_base_hand is not None else np.asarray(data.T_base_hand, dtype=float)
    K = np.asarray(data.K, dtype=float) if data.K is not None else _DEFAULT_K
    w, h = data.image_size if data.image_size is not None else (int(2 * K[0, 2]), int(2 * K[1, 2]))
    base = f"{prefix}/base"
    state.set_time(step=0)
    state.pose(base, np.eye(4), parent="world", axis_length_m=0.2)
    if data.setup == "eye_in_hand":
        x_path, y_path = f"{base}/hand/X", f"{base}/target"
    else:
        x_path, y_path = f"{base}/X", f"{base}/hand/target"
    x_parent, y_parent = x_path.rsplit("/", 1)[0], y_path.rsplit("/", 1)[0]
    state.write(Calibration(x_path, result.X, result.cov_X, parent=x_parent, child="camera"))
    state.write(Camera(f"{x_path}/camera", K, int(w), int(h), np.eye(4)))
    state.write(Calibration(y_path, result.Y, result.cov_Y, parent=y_parent, child="target"))
    if data.target_points is not None:
        state.points(f"{y_path}/points", np.asarray(data.target_points, dtype=float), radii_m=0.003)
    state.strips(f"{base}/hand_path", [H[:, :3, 3]], radius_m=0.002)
    for i in range(data.n_stations):
        state.set_time(step=i)
        state.pose(f"{base}/hand", H[i], parent=base, axis_length_m=0.08)
        state.pose(f"{base}/hand_measured", np.asarray(data.T_base_hand[i]), parent=base, axis_length_m=0.04)
        if data.T_cam_target is not None:
            state.pose(f"{x_path}/camera/target_measured", np.asarray(data.T_cam_target[i]), parent=f"{x_path}/camera")
        if data.observed_points is not None:
            seen = np.all(np.isfinite(data.observed_points[i]), axis=1)
            state.points(f"{x_path}/camera/observed_points", data.observed_points[i][seen], radii_m=0.002)
        for key, value in result.station_residuals[i].items():
            state.scalar(f"{prefix}/residuals/{key}", value)
    state.text(f"{prefix}/summary", summary_markdown(data, result))


def summary_markdown(data: HandEyeData, result: HandEyeResult) -> str:
    """A short markdown summary: X, Y, 1-sigma, solver statistics."""
    fr = frames_of(data.setup)
    lines = [f"### Hand/eye calibration ({data.setup}, {data.n_stations} stations, {result.method}/{result.residual})"]
    for name, T in (("X", result.X), ("Y", result.Y)):
        lines.append(f"**{name} = {fr[name]}** (m)\n```\n{np.array2string(T, precision=5, suppress_small=True)}\n```")
    if result.sigma_rot_deg is not None and result.sigma_trans_m is not None:
        lines.append(
            f"1-sigma X: rot {np.round(result.sigma_rot_deg, 4).tolist()} deg, "
            f"trans {np.round(1e3 * result.sigma_trans_m, 3).tolist()} mm"
        )
    lines.append(f"iterations {result.iterations}, final cost {result.final_cost:.6g}")
    if result.observability is not None:
        o = result.observability
        lines.append(f"observability: rank {o.rank}/{o.n_params}, condition {o.condition_number:.3g}")
        for w in o.weak:
            lines.append(f"weakly observable: {w}")
    return "\n\n".join(lines)


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    data = _load(args, ctx)
    residual = args.residual or _default_residual(data)
    ctx.log(f"handeye: {data.n_stations} stations, {data.setup}, method {args.method}, residual {residual}")
    sigmas_est = None
    if args.estimate_sigmas:
        from dataclasses import replace

        from calgraph.estimation.handeye import estimate_sigmas

        est = estimate_sigmas(data, residual)
        data = replace(data, sigmas=est.sigmas)
        s = est.sigmas
        sigmas_est = {
            "hand_rot_deg": float(np.degrees(s.hand_rot_rad)),
            "hand_trans_m": s.hand_trans_m,
            "cam_rot_deg": float(np.degrees(s.cam_rot_rad)),
            "cam_trans_m": s.cam_trans_m,
            "point_m": s.point_m,
            "pixel_px": s.pixel_px,
            "iterations": len(est.history),
            "converged": est.converged,
        }
        ctx.log(f"handeye: estimated sigmas {sigmas_est}")
    result = calibrate(
        data,
        method=args.method,
        residual=residual,
        robust=args.robust,
        robust_k=args.robust_k,
        errors_in_variables=not args.no_eiv,
        init=args.init,
    )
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
    }
    if data.truth is not None:
        er, et = pose_error(result.X, data.truth.X)
        out["error_X"] = {"rot_deg": float(np.degrees(er)), "trans_mm": 1e3 * et}
    if args.cross_check:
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
            errors_in_variables=not args.no_eiv,
            robust=args.robust,
            robust_k=args.robust_k,
            reference=(result.X, result.final_cost),
        )
        out["cross_check"] = cc.as_dict()
    log_handeye(ctx.state, data, result)
    return out


def format_human(result: dict[str, Any]) -> str:
    fr = result["frames"]
    lines = [
        f"hand/eye calibration: {result['setup']}, {result['n_stations']} stations, "
        f"{result['method']} / {result['residual']}",
        f"X = {fr['X']}:",
        np.array2string(np.asarray(result["X"]), precision=6, suppress_small=True),
        f"Y = {fr['Y']}:",
        np.array2string(np.asarray(result["Y"]), precision=6, suppress_small=True),
    ]
    if result.get("sigma_rot_deg") is not None:
        lines.append(
            "1-sigma X: rot "
            + ", ".join(f"{v:.4f}" for v in result["sigma_rot_deg"])
            + " deg; trans "
            + ", ".join(f"{1e3 * v:.3f}" for v in result["sigma_trans_m"])
            + " mm (about/along X's own axes)"
        )
    lines.append(f"iterations {result['iterations']}, final cost {result['final_cost']:.6g}")
    obs = result.get("observability")
    if obs:
        lines.append(f"observability: rank {obs['rank']}/{obs['n_params']}, condition {obs['condition_number']:.3g}")
        for w in obs["weak"]:
            lines.append(f"  weakly observable: {w}")
    res = result["station_residuals"]
    if res:
        keys = list(res[0])
        lines.append("station  " + "  ".join(f"{k:>10}" for k in keys))
        worst = int(np.argmax([r["chi2"] for r in res]))
        for i, r in enumerate(res):
            mark = "  <- largest chi2" if i == worst else ""
            lines.append(f"{i:>7}  " + "  ".join(f"{r[k]:>10.4f}" for k in keys) + mark)
    if "error_X" in result:
        e = result["error_X"]
        lines.append(f"error vs truth: {e['rot_deg']:.4f} deg, {e['trans_mm']:.3f} mm")
    if "cross_check" in result:
        c = result["cross_check"]
        lines.append(
            f"CasADi cross-check: |dX| {c['rot_diff_deg']:.2e} deg, {1e3 * c['trans_diff_m']:.2e} mm; "
            f"cost difference {c['cost_diff']:.2e}"
        )
    lines.append(f"recording: {result.get('recording', '(viewer)')}")
    return "\n".join(lines)
