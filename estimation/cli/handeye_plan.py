"""``calgraph handeye-plan``: parse, call :func:`calgraph.estimation.jobs.handeye_plan.handeye_plan`, print."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from calgraph.estimation.cli import JobContext, call_job

HELP = "next-best hand/eye stations: the joint configurations that most reduce the covariance of X"
FORMATS_DOC = "input and output formats: docs/formats.md#handeye-station-plan (session: #handeye-json)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from calgraph.estimation.handeye.data import SETUPS
    from calgraph.estimation.handeye.options import CRITERIA, RESIDUALS, ROBOT_NAMES

    p.add_argument(
        "--input",
        metavar="FILE",
        help="the session so far: calgraph hand/eye JSON or an easy_handeye2 .samples file "
        "(without it: plan from scratch with --x-guess and --board-pose)",
    )
    arm = p.add_mutually_exclusive_group()
    arm.add_argument("--urdf", metavar="FILE.urdf", help="the robot (read by pinocchio; joint limits from it)")
    arm.add_argument(
        "--robot", choices=ROBOT_NAMES, help="a packaged arm of example-robot-data instead of --urdf (simulation)"
    )
    p.add_argument("--hand-frame", metavar="NAME", help="frame of T_base_hand (default tool0, else the last frame)")
    p.add_argument(
        "--setup", default=None, choices=SETUPS, help="without --input (default eye_in_hand), or for a .samples file"
    )
    p.add_argument(
        "--camera-info", metavar="FILE.yaml", help="ROS camera_info or OpenCV YAML (default: the session's intrinsics)"
    )
    p.add_argument(
        "--board", metavar="SPEC", help="chessboard:COLSxROWS:SQUARE_M or charuco:... (default: the session's points)"
    )
    p.add_argument(
        "--board-pose", metavar="FILE", help="4x4 text file: Y (T_base_target eye-in-hand), overriding the estimate"
    )
    p.add_argument(
        "--x-guess",
        metavar="FILE",
        help="4x4 text file: a nominal X (CAD mount), to linearise a degenerate session or plan from scratch",
    )
    p.add_argument("--k", type=int, default=5, help="number of stations to propose (default 5)")
    p.add_argument(
        "--criterion", default="D", choices=CRITERIA, help="D: max -log det cov(X); E: min its largest eigenvalue"
    )
    p.add_argument("--residual", default=None, choices=RESIDUALS, help="estimator residual the information is for")
    p.add_argument("--candidates", type=int, default=300, help="feasible candidate stations to sample (default 300)")
    p.add_argument(
        "--max-tilt-deg", type=float, default=50.0, help="largest angle optical axis / board normal (default 50)"
    )
    p.add_argument(
        "--floor-z",
        type=float,
        default=None,
        metavar="M",
        help="keep the arm and the camera above this height in the base frame (e.g. 0 for the table it stands on)",
    )
    p.add_argument(
        "--write", metavar="FILE.json", default="handeye_plan.json", help="proposal file (default handeye_plan.json)"
    )


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    return call_job("handeye-plan", args, ctx)


def _sig(rot_deg: Any, trans_m: Any) -> str:
    r = ", ".join(f"{v:.4f}" for v in rot_deg)
    t = ", ".join(f"{1e3 * v:.3f}" for v in trans_m)
    return f"rot {r} deg; trans {t} mm"


def format_human(result: dict[str, Any]) -> str:
    names = result["joint_names"]
    lines = [
        f"hand/eye plan: {result['setup']}, {result['n_stations_session']} stations recorded, robot {result['robot']}, "
        f"criterion {result['criterion']}, {len(result['stations'])} of {result['n_candidates']} feasible candidates",
        f"1-sigma of X now:        {_sig(result['sigma_rot_deg_before'], result['sigma_trans_m_before'])}",
    ]
    if result["degenerate_session"]:
        lines.append("  (the session alone leaves X unobservable: sigmas limited by the planning prior)")
    lines.append("station  joints (deg): " + " ".join(f"{n[:10]:>10}" for n in names))
    for i, s in enumerate(result["stations"]):
        lines.append(f"{i + 1:>7}  {'':>14}" + " ".join(f"{v:>10.2f}" for v in np.degrees(s["q"])))
        lines.append(
            f"{'':>9}after: {_sig(s['sigma_rot_deg_after'], s['sigma_trans_m_after'])}; tilt {s['tilt_deg']:.1f} deg"
        )
    return "\n".join(lines)
