"""``calgraph mapmerge``: merge two adjacent local maps through their view fields (factor graph + fusion)."""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calgraph.datasets.mapmerge_json import read_mapmerge_json
from calgraph.estimation.cli import JobContext
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import pose_error
from calgraph.estimation.mapmerge import (
    EVALUATIONS,
    FINALS,
    SEARCHES,
    THRESHOLDS,
    LocalMap,
    MapPair,
    MatchConfig,
    MergeResult,
    cross_check_casadi,
    is_true_matching,
    merge_maps,
    threshold_sweep,
)
from calgraph.estimation.recording import View
from calgraph.estimation.state import Covariances, SharedState

HELP = "merge two adjacent stereo maps: common points in the overlapping view field, T_a_b as a factor graph"

VIEWS = [View("3d", "mapmerge", "maps and merged map"), View("text", "summary", "summary")]

_COLORS = {
    "a": np.array([230, 120, 40], dtype=np.uint8),
    "b": np.array([40, 140, 230], dtype=np.uint8),
    "overlap": np.array([240, 220, 40], dtype=np.uint8),
    "match": np.array([40, 200, 80], dtype=np.uint8),
    "merged": np.array([200, 200, 200], dtype=np.uint8),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--input", metavar="FILE.json", help='two maps: {"maps": [A, B], "prior_T_a_b"?: 4x4}')
    src.add_argument(
        "--dataset",
        default="mapmerge_rooms",
        metavar="NAME",
        help="a registered mapmerge dataset (see: calgraph datasets list) (default mapmerge_rooms)",
    )
    p.add_argument("--evaluation", choices=EVALUATIONS, default="gradual", help="matching evaluation (default gradual)")
    p.add_argument(
        "--threshold",
        choices=THRESHOLDS,
        default="variable",
        help="fixed eps0, or variable with the range following the stereo error model (default)",
    )
    p.add_argument("--eps0", type=float, default=0.3, metavar="M", help="threshold in metres (at r0 for variable)")
    p.add_argument("--r0", type=float, default=4.0, metavar="M", help="reference range of the variable threshold")
    p.add_argument("--search", choices=SEARCHES, default="overlap", help="overlapping view field or whole area")
    p.add_argument(
        "--final",
        choices=FINALS,
        default="gate",
        help="final matching: chi-square gate on the covariances (default) or the threshold itself",
    )
    p.add_argument("--no-prior", action="store_true", help="ignore the rough prior T_a_b even if the input has one")
    p.add_argument("--robust", choices=["huber", "cauchy", "none"], default="huber", help="robust kernel")
    p.add_argument("--sweep", action="store_true", help="sweep eps0 and report the freedom of threshold")
    p.add_argument("--cross-check", action="store_true", help="re-solve the factor graph's objective with CasADi")
    p.add_argument("--scene-seed", type=int, default=None, help="seed of a synthetic dataset (default: --seed)")


def _load(args: argparse.Namespace) -> MapPair:
    if args.input:
        return read_mapmerge_json(args.input)
    from calgraph import datasets

    info = datasets.info(args.dataset)
    if info.kind != "mapmerge":
        raise InputError(f"dataset {args.dataset!r} is a {info.kind} dataset, not a mapmerge one", field="--dataset")
    if info.source.startswith("synthetic"):
        seed = args.seed if args.scene_seed is None else args.scene_seed
        return datasets.load(args.dataset, seed=int(seed))  # type: ignore[no-any-return]
    return datasets.load(args.dataset)  # type: ignore[no-any-return]


def _frustum_strips(
    m: LocalMap, T_frame_map: NDArray[np.float64], far_m: float | None = None
) -> list[NDArray[np.float64]]:
    """Outline of each view field (near and far rectangles and the four edges), in the frame ``T_frame_map``."""
    near, far = float(m.range_m[0]), float(far_m if far_m is not None else m.range_m[1])
    th, tv = np.tan(np.deg2rad(m.fov_deg) / 2.0)
    strips = []
    for T in m.view_points:
        Tf = T_frame_map @ T

        def rect(z: float, Tf: NDArray[np.float64] = Tf) -> NDArray[np.float64]:
            c = np.array([[-th, -tv], [th, -tv], [th, tv], [-th, tv], [-th, -tv]]) * z
            p = np.column_stack([c, np.full(5, z)])
            return p @ Tf[:3, :3].T + Tf[:3, 3]

        rn, rf = rect(max(near, 0.05)), rect(far)
        strips.append(rn)
        strips.append(rf)
        for k in range(4):
            strips.append(np.vstack([rn[k], rf[k]]))
    return strips


def log_mapmerge(
    state: SharedState, map_a: LocalMap, map_b: LocalMap, result: MergeResult, prefix: str = "mapmerge"
) -> None:
    """Write both maps, view fields (frustum outlines), the overlap, matches and the merged map into ``state``.

    Everything is drawn in map A's frame: map B moved by the estimated ``T_a_b``.
    """
    T = result.T_a_b
    pb = map_b.points @ T[:3, :3].T + T[:3, 3]
    state.points(
        f"{prefix}/map_a/points", map_a.points, colors=np.tile(_COLORS["a"], (map_a.n_points, 1)), radii_m=0.03
    )
    state.points(f"{prefix}/map_b/points", pb, colors=np.tile(_COLORS["b"], (map_b.n_points, 1)), radii_m=0.03)
    state.strips(f"{prefix}/map_a/view_fields", _frustum_strips(map_a, np.eye(4)), colors=_COLORS["a"], radius_m=0.005)
    state.strips(f"{prefix}/map_b/view_fields", _frustum_strips(map_b, T), colors=_COLORS["b"], radius_m=0.005)
    ov = np.vstack([map_a.points[result.overlap_a], pb[result.overlap_b]])
    if len(ov):
        state.points(f"{prefix}/overlap", ov, colors=np.tile(_COLORS["overlap"], (len(ov), 1)), radii_m=0.05)
    M = result.matches
    if len(M):
        state.strips(
            f"{prefix}/matches",
            [np.vstack([map_a.points[i], pb[j]]) for i, j in M],
            colors=_COLORS["match"],
            radius_m=0.01,
        )
    mg = result.merged
    state.points(
        f"{prefix}/merged/points", mg.points, colors=np.tile(_COLORS["merged"], (len(mg.points), 1)), radii_m=0.02
    )
    state.write(Covariances(f"{prefix}/merged/covariances", mg.points, mg.covariances, n_sigma=3.0))
    state.pose(f"{prefix}/T_a_b", T, parent=prefix, axis_length_m=0.5)


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    pair = _load(args)
    cfg = MatchConfig(
        evaluation=args.evaluation,
        threshold=args.threshold,
        eps0_m=float(args.eps0),
        r0_m=float(args.r0),
        search=args.search,
        final=args.final,
        seed=int(args.seed),
    ).validate()
    prior = None if args.no_prior else pair.prior_T_a_b
    ctx.log(
        f"map A: {pair.map_a.n_points} points, {len(pair.map_a.view_points)} view points; "
        f"map B: {pair.map_b.n_points} points, {len(pair.map_b.view_points)} view points"
        + ("; with a rough prior" if prior is not None else "; no prior")
    )
    res = merge_maps(pair.map_a, pair.map_b, cfg, prior_T_a_b=prior, robust=args.robust)
    est = res.estimate
    out: dict[str, Any] = {
        "source": pair.source,
        "T_a_b": res.T_a_b,
        "matches": res.matches,
        "n_matches": int(len(res.matches)),
        "sigma_rot_deg": est.sigma_rot_deg,
        "sigma_trans_m": est.sigma_trans_m,
        "covariance_T_a_b": est.covariance,
        "planar": est.planar,
        "n_points_a": pair.map_a.n_points,
        "n_points_b": pair.map_b.n_points,
        "n_merged_points": int(len(res.merged.points)),
        "n_hypotheses": res.matching.n_hypotheses,
        "score": res.matching.score,
        "used_prior": prior is not None,
        "config": {
            "evaluation": cfg.evaluation,
            "threshold": cfg.threshold,
            "eps0_m": cfg.eps0_m,
            "r0_m": cfg.r0_m,
            "search": cfg.search,
            "final": cfg.final,
        },
        "timings_s": res.timings_s,
    }
    if pair.true_T_a_b is not None:
        rot, tr = pose_error(res.T_a_b, pair.true_T_a_b)
        out["error_rot_deg"] = float(np.rad2deg(rot))
        out["error_trans_m"] = tr
    if pair.true_matches is not None:
        out["true_matching"] = is_true_matching(res.matches, pair.true_matches)
    if args.cross_check:
        out["cross_check"] = cross_check_casadi(pair.map_a, pair.map_b, res.matches, est, res.matching.T_a_b)
    if args.sweep:
        truth = pair.true_matches
        if truth is None:
            truth = res.matches
            ctx.log("no true matching in the input: sweeping against this run's matching")
        sw = threshold_sweep(pair.map_a, pair.map_b, truth, replace(cfg), prior_T_a_b=prior)
        out["threshold_range_m"] = list(sw.threshold_range_m) if sw.threshold_range_m else None
        out["freedom_of_threshold"] = sw.freedom
        out["sweep"] = {"eps_grid_m": sw.eps_grid_m, "success": sw.success}
    log_mapmerge(ctx.state, pair.map_a, pair.map_b, res)
    ctx.state.text("summary", format_human(out))
    return out


def format_human(result: dict[str, Any]) -> str:
    T = np.asarray(result["T_a_b"])
    lines = [
        f"# mapmerge: {result['n_matches']} common points of {result['n_points_a']} (A) and {result['n_points_b']} (B)",
        f"T_a_b translation [m]: {np.round(T[:3, 3], 4).tolist()}",
        f"sigma_rot_deg {result['sigma_rot_deg']:.4f}, sigma_trans_m {result['sigma_trans_m']:.4f}",
        f"merged map: {result['n_merged_points']} points",
    ]
    if "error_rot_deg" in result:
        lines.append(
            f"error vs truth: {result['error_rot_deg']:.4f} deg, {result['error_trans_m']:.4f} m; "
            f"true matching: {result.get('true_matching')}"
        )
    if "freedom_of_threshold" in result:
        lines.append(f"freedom of threshold: {result['freedom_of_threshold']:.2f} over {result['threshold_range_m']}")
    if "cross_check" in result:
        c = result["cross_check"]
        lines.append(f"CasADi cross-check: rotation {c['rot_diff_deg']:.2e} deg, translation {c['trans_diff_m']:.2e} m")
    return "\n".join(lines)
