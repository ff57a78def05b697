"""``calgraph handeye``: parse, call :func:`calgraph.estimation.jobs.handeye.handeye`, print."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from calgraph.estimation.cli import JobContext, call_job

HELP = "hand/eye calibration: one-stage factor graph with observability check, covariance and residuals"
FORMATS_DOC = (
    "input formats: docs/formats.md#handeye-json (also #easy_handeye2-samples, #hand-pose-files-and-camera_info)"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from calgraph.estimation.handeye.data import SETUPS
    from calgraph.estimation.handeye.options import (
        LINEAR_METHOD_NAMES,
        METHODS,
        RESIDUALS,
        ROBUST_KERNELS,
        SIGMA_GROUPS,
    )

    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--input",
        metavar="FILE",
        help="session in calgraph's hand/eye JSON format, or an easy_handeye2 .samples file (robot + tracker poses)",
    )
    src.add_argument(
        "--dataset", default=None, help="registered hand/eye dataset (default handeye_synth; see `calgraph datasets`)"
    )
    src.add_argument(
        "--images", metavar="DIR", help="folder of board images (with --hand-poses, --camera-info, --board)"
    )
    p.add_argument(
        "--hand-poses",
        metavar="FILE",
        help="with --images: per line an image name and T_base_hand as 16 numbers (row-major, m) or x y z qx qy qz qw",
    )
    p.add_argument(
        "--camera-info", metavar="FILE.yaml", help="with --images: ROS camera_info or OpenCV calibration YAML"
    )
    p.add_argument(
        "--board",
        metavar="SPEC",
        help="with --images: chessboard:COLSxROWS:SQUARE_M (inner corners) or "
        "charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT] (squares)",
    )
    p.add_argument(
        "--setup",
        default=None,
        choices=SETUPS,
        help="with --images or a .samples --input: eye_in_hand (X = T_hand_cam, default) or eye_to_hand "
        "(X = T_base_cam)",
    )
    p.add_argument("--stations", type=int, default=None, help="number of stations for synthetic datasets")
    p.add_argument("--method", default="graph", choices=METHODS, help="estimator (default graph: one-stage)")
    p.add_argument(
        "--residual",
        default=None,
        choices=RESIDUALS,
        help="graph residual (default: reprojection with --images; else pose if camera poses are given, "
        "else position, else reprojection)",
    )
    p.add_argument("--robust", default=None, choices=ROBUST_KERNELS, help="robust kernel on each station")
    p.add_argument("--robust-k", type=float, default=None, help="kernel threshold in sigmas")
    p.add_argument(
        "--no-eiv", action="store_true", help="fix the hand poses (no errors in variables; underestimates sigma)"
    )
    p.add_argument(
        "--refine-intrinsics",
        action="store_true",
        help="reprojection residual: refine fx, fy, cx, cy and the distortion too, with a prior at the camera info",
    )
    p.add_argument(
        "--estimate-sigmas",
        action="store_true",
        help="estimate the noise levels from the session (variance components) before solving",
    )
    p.add_argument(
        "--sigma-groups",
        default="auto",
        choices=SIGMA_GROUPS,
        help="with --estimate-sigmas: rot_trans (one rotation and one translation factor), sources (hand "
        "rotation, hand translation, pixels/points), hand_axes (per hand-frame axis of the hand error, and "
        "pixels/points) or auto (rot_trans for poses, else sources); sources and hand_axes not for poses",
    )
    p.add_argument("--init", default="axyb", choices=sorted(LINEAR_METHOD_NAMES), help="closed form for the start")
    p.add_argument(
        "--cross-check", action="store_true", help="re-solve the same cost with CasADi and print the difference"
    )


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    return call_job("handeye", args, ctx)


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
    intr = result.get("intrinsics")
    if intr:
        lines.append("intrinsics (camera info -> refined +- 1-sigma):")
        for name, a, b, sg in zip(intr["names"], intr["camera_info"], intr["refined"], intr["sigma"], strict=True):
            lines.append(f"  {name:>3} {a:12.6g} -> {b:12.6g} +- {sg:.3g}")
    for o in result.get("outlier_stations", []):
        lines.append(f"outlier station {o['name']} ({o['residual']}; kept in the solve): {o['reason']}")
    motion = result.get("motion")
    if motion and motion["weak_axes"]:
        lines.append(f"motions: {motion['advice']}")
    if result.get("skipped_stations"):
        lines.append(
            "skipped (not used): " + "; ".join(f"{s['image']} ({s['reason']})" for s in result["skipped_stations"])
        )
    if "error_X" in result:
        e = result["error_X"]
        lines.append(f"error vs truth: {e['rot_deg']:.4f} deg, {e['trans_mm']:.3f} mm")
    if "cross_check" in result:
        c = result["cross_check"]
        lines.append(
            f"CasADi cross-check: |dX| {c['rot_diff_deg']:.2e} deg, {1e3 * c['trans_diff_m']:.2e} mm; "
            f"cost difference {c['cost_diff']:.2e}"
        )
    return "\n".join(lines)
