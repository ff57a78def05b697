"""``calgraph posegraph``: parse, call :func:`calgraph.estimation.jobs.posegraph.posegraph`, print."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from calgraph.estimation.cli import JobContext, call_job

HELP = "optimise a pose graph (g2o/TORO) with gtsam: LM/GN/Dogleg/iSAM2, robust kernels, GNC, certification"
FORMATS_DOC = "input formats: docs/formats.md#pose-graphs-g2o-and-toro"
#: the process ends without the interpreter's teardown after a successful run (see ``run_cli``)
QUICK_EXIT = True


def add_arguments(p: argparse.ArgumentParser) -> None:
    from calgraph.estimation.posegraph.options import (
        ALIGNMENTS,
        DEFAULT_DATASET,
        DELTA_UNITS,
        FORMATS,
        INITIALISATIONS,
        OPTIMIZERS,
        ROBUST_KERNELS,
        WEIGHTS,
    )

    src = p.add_mutually_exclusive_group()
    src.add_argument("--input", metavar="FILE", help="g2o or TORO file")
    src.add_argument(
        "--dataset",
        metavar="NAME",
        help=f"registered pose graph (default {DEFAULT_DATASET}); see `calgraph datasets list --kind posegraph`",
    )
    p.add_argument("--format", choices=FORMATS, default="auto", help="input format (default: by tags)")
    p.add_argument(
        "--optimizer",
        choices=OPTIMIZERS,
        help="default lm; newton (Riemannian Newton, second order) with the SE-Sync objective (--weights sesync or "
        "--certify), where it is the default",
    )
    p.add_argument("--init", choices=INITIALISATIONS, default="chordal", help="initial estimate (default chordal)")
    p.add_argument("--robust", choices=ROBUST_KERNELS, help="robust kernel on every edge, or gnc (outlier rejection)")
    p.add_argument("--robust-param", type=float, help="kernel width in whitened units (default per kernel)")
    p.add_argument(
        "--weights",
        choices=WEIGHTS,
        help="file: the files' full information; sesync: SE-Sync's isotropic chordal objective "
        "(default file, or sesync with --certify)",
    )
    p.add_argument("--max-iterations", type=int, default=100)
    p.add_argument("--write", metavar="OUT", help="write the optimised graph (g2o, or TORO if OUT ends in .graph)")
    p.add_argument(
        "--certify",
        action="store_true",
        help="verify global optimality (SE-Sync certificate); it is for the SE-Sync objective, so it sets "
        "--weights sesync (with --weights file it is an error)",
    )
    p.add_argument("--cross-check", action="store_true", help="re-solve in CasADi/IPOPT (small graphs) and compare")
    m = p.add_argument_group(
        "trajectory metrics (as evo_ape / evo_rpe)",
        "ATE after --align; RPE over --delta, scale-corrected with --align sim3 (evo's --correct_scale)",
    )
    m.add_argument(
        "--ground-truth",
        metavar="FILE",
        help="ground-truth poses for ATE/RPE: g2o/TORO (matched by vertex id) or TUM (by line in vertex id order, "
        "or by time with --stamps)",
    )
    m.add_argument(
        "--stamps",
        metavar="FILE",
        help="the vertices' timestamps, one per vertex in increasing id order (a TUM file's first column, or one "
        "number per line): pairs them with a TUM --ground-truth by nearest stamp, one to one",
    )
    m.add_argument(
        "--t-max-diff", type=float, default=0.01, metavar="S", help="largest stamp difference paired (default 0.01 s)"
    )
    m.add_argument(
        "--t-offset", type=float, default=0.0, metavar="S", help="seconds added to the vertices' stamps (default 0)"
    )
    m.add_argument(
        "--align",
        choices=ALIGNMENTS,
        default="se3",
        help="alignment before the ATE (default se3; evo_ape's default is none, add -a for se3, -as for sim3)",
    )
    m.add_argument("--delta", type=float, default=1, metavar="N", help="RPE pair distance (default 1)")
    m.add_argument("--delta-unit", choices=DELTA_UNITS, default="frames", help="unit of --delta (default frames)")
    m.add_argument(
        "--all-pairs",
        action="store_true",
        help="RPE over every pair delta apart (evo's --all_pairs); default: consecutive non-overlapping pairs, "
        "as evo's default",
    )
    p.add_argument("--marginals", metavar="IDS", help="comma-separated vertex ids whose marginal covariance to report")


def _status(it: int, before: float, after: float) -> None:
    print(f"\r  iteration {it:4d}: cost {before:.6g} -> {after:.6g}    ", end="", file=sys.stderr, flush=True)


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    return call_job("posegraph", args, ctx, on_iteration=None if ctx.quiet else _status)


def format_human(result: dict[str, Any]) -> str:
    lines = [
        f"{result['dim']}-D pose graph, {result['poses']} poses, {result['edges']} edges ({result['source']})",
        f"  {result['optimizer']} from {result['init']} init, weights {result['weights']}"
        + (f", robust {result['robust']}" if result["robust"] else ""),
        f"  cost {result['initial_cost']:.6g} -> {result['final_cost']:.6g} in {result['iterations']} iterations "
        f"({result['solve_time_s']:.3f} s)",
    ]
    if result.get("sesync_cost") is not None:
        lines.append(f"  SE-Sync objective f = {result['sesync_cost']:.6g}")
    if "certificate" in result:
        v = result["certified"]
        lines.append(f"  certified global optimum: {'yes' if v else 'NO' if v is False else 'not decided'}")
    if "rejected_edges" in result:
        lines.append(f"  GNC rejected {len(result['rejected_edges'])} edges")
    if "cross_check" in result:
        c = result["cross_check"]
        lines.append(f"  CasADi cost {c['casadi_cost']:.10g} (relative difference {c['relative_cost_difference']:.1e})")
    if "ate_rmse_m" in result:
        m = result["metrics"]
        r = m["rpe"]
        pairs = m["association"]
        lines.append(
            f"  {pairs['pairs']} poses paired by {pairs['by']}; ATE ({m['align']}"
            + (f", scale {m['scale']:.6g}" if m["align"] == "sim3" else "")
            + f") {result['ate_rmse_m']:.4g} m, "
            f"RPE ({r['delta']:g} {r['delta_unit']}{', all pairs' if r['all_pairs'] else ''}, {r['count']} pairs"
            + (", scale-corrected" if r["scale_corrected"] else "")
            + f") {result['rpe_rmse_m']:.4g} m / {result['rpe_rot_rmse_deg']:.3g} deg"
        )
    return "\n".join(lines)
