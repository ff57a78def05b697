"""``calgraph posegraph``: load, optimise, certify and record a pose graph.

Library use (what the end-to-end demo calls)::

    from calgraph.estimation.posegraph import PoseGraph, solve_posegraph
    from calgraph.estimation.job_posegraph import log_posegraph

    g = PoseGraph(dim=3, poses={0: start0, 1: start1, ...})
    g.add_edge(0, 1, measurement_7, information_6x6)        # odometry and loop closures
    sol = solve_posegraph(g, init="odometry", optimizer="lm")
    log_posegraph(state, g, sol.initial, sol)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from calgraph import datasets
from calgraph.datasets.posegraph_io import (
    read_g2o,
    read_posegraph,
    read_toro,
    read_tum,
    write_g2o,
    write_toro,
)
from calgraph.estimation.cli import JobContext
from calgraph.estimation.errors import InputError
from calgraph.estimation.posegraph import (
    INITIALISATIONS,
    ROBUST_KERNELS,
    WEIGHTS,
    PoseGraph,
    PoseGraphSolution,
    solve_posegraph,
)
from calgraph.estimation.recording import View
from calgraph.estimation.state import SharedState

HELP = "optimise a pose graph (g2o/TORO) with gtsam: LM/GN/Dogleg/iSAM2, robust kernels, GNC, certification"
DEFAULT_DATASET = "pose3example-grid"
VIEWS = [View("3d", "posegraph", name="pose graph"), View("series", "posegraph/cost", name="cost per iteration")]

__all__ = ["HELP", "VIEWS", "add_arguments", "run", "log_posegraph", "format_human"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--input", metavar="FILE", help="g2o or TORO file")
    src.add_argument(
        "--dataset",
        metavar="NAME",
        help=f"registered pose graph (default {DEFAULT_DATASET}); see `calgraph datasets list --kind posegraph`",
    )
    p.add_argument("--format", choices=["auto", "g2o", "toro"], default="auto", help="input format (default: by tags)")
    p.add_argument("--optimizer", choices=["lm", "gn", "dogleg", "isam2"], default="lm", help="default lm")
    p.add_argument("--init", choices=INITIALISATIONS, default="chordal", help="initial estimate (default chordal)")
    p.add_argument("--robust", choices=ROBUST_KERNELS, help="robust kernel on every edge, or gnc (outlier rejection)")
    p.add_argument("--robust-param", type=float, help="kernel width in whitened units (default per kernel)")
    p.add_argument(
        "--weights",
        choices=WEIGHTS,
        default="file",
        help="file: the files' full information; sesync: SE-Sync's isotropic chordal objective (default file)",
    )
    p.add_argument("--max-iterations", type=int, default=100)
    p.add_argument("--write", metavar="OUT", help="write the optimised graph (g2o, or TORO if OUT ends in .graph)")
    p.add_argument("--certify", action="store_true", help="verify global optimality (SE-Sync certificate)")
    p.add_argument("--cross-check", action="store_true", help="re-solve in CasADi/IPOPT (small graphs) and compare")
    p.add_argument("--ground-truth", metavar="FILE", help="ground-truth poses (g2o/TORO vertices or TUM) for ATE/RPE")
    p.add_argument("--marginals", metavar="IDS", help="comma-separated vertex ids whose marginal covariance to report")


def _load(args: argparse.Namespace) -> PoseGraph:
    if args.input:
        reader = {"auto": read_posegraph, "g2o": read_g2o, "toro": read_toro}[args.format]
        return reader(args.input)
    name = args.dataset or DEFAULT_DATASET
    info = datasets.info(name)
    if info.kind != "posegraph":
        raise InputError(f"dataset {name!r} is a {info.kind} dataset, not a pose graph", field="--dataset")
    g = datasets.load(name)
    if not isinstance(g, PoseGraph):
        raise InputError(f"dataset {name!r} did not load as a pose graph", field="--dataset")
    return g


def log_posegraph(
    state: SharedState,
    graph: PoseGraph,
    initial: dict[int, np.ndarray],
    result: PoseGraphSolution,
    prefix: str = "posegraph",
) -> None:
    """Record a solved pose graph: trajectories, loop closures, rejected closures, cost per iteration.

    Entities: ``{prefix}/initial/trajectory`` and ``{prefix}/optimised/trajectory``
    (line strips through the positions in id order), ``{prefix}/optimised/loop_closures``
    (one segment per non-odometry inlier edge), ``{prefix}/optimised/rejected`` (GNC
    outliers), ``{prefix}/cost`` (Scalars, one per iteration on the step timeline).
    """
    ids = sorted(result.poses)

    def pos(poses: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
        if graph.dim == 2:
            return {v: np.array([poses[v][0], poses[v][1], 0.0]) for v in ids}
        return {v: np.asarray(poses[v][:3], dtype=float) for v in ids}

    p0, p1 = pos(initial), pos(result.poses)
    for k, c in enumerate([result.initial_cost, *result.costs]):
        state.set_time(step=k)
        state.scalar(f"{prefix}/cost", c)
    state.strips(
        f"{prefix}/initial/trajectory", [np.stack([p0[v] for v in ids])], colors=np.array([[150, 150, 150]], np.uint8)
    )
    state.strips(
        f"{prefix}/optimised/trajectory", [np.stack([p1[v] for v in ids])], colors=np.array([[30, 120, 220]], np.uint8)
    )
    loops = [
        np.stack([p1[e.i], p1[e.j]])
        for e, ok in zip(graph.edges, result.inliers, strict=True)
        if ok and abs(e.j - e.i) != 1
    ]
    if loops:
        state.strips(f"{prefix}/optimised/loop_closures", loops, colors=np.array([[240, 160, 30]], np.uint8))
    bad = [np.stack([p1[e.i], p1[e.j]]) for e, ok in zip(graph.edges, result.inliers, strict=True) if not ok]
    if bad:
        state.strips(f"{prefix}/optimised/rejected", bad, colors=np.array([[220, 30, 30]], np.uint8))


def _ground_truth(path: str, ids: list[int]) -> np.ndarray:
    p = Path(path)
    try:
        g = read_posegraph(p, check_connected=False)
        poses = g.poses
        if not poses:
            raise InputError("ground-truth file has no vertices", path=p)
    except InputError:
        _, P = read_tum(p)
        poses = {k: row for k, row in enumerate(P)}
    missing = [v for v in ids if v not in poses]
    if missing:
        raise InputError(f"ground truth lacks vertices {missing[:5]}", path=p)
    return np.stack([poses[v] for v in ids])


def run(args: argparse.Namespace, ctx: JobContext) -> dict[str, Any]:
    t0 = time.perf_counter()
    graph = _load(args)
    if graph.unknown and not ctx.quiet:
        graph.warn_unknown(sys.stderr)
    t_load = time.perf_counter() - t0
    ctx.log(
        f"pose graph: {graph.dim}-D, {len(graph.vertex_ids())} poses, {len(graph.edges)} edges ({t_load:.3f} s to load)"
    )

    def hook(it: int, before: float, after: float) -> None:
        if not ctx.quiet:
            print(f"\r  iteration {it:4d}: cost {before:.6g} -> {after:.6g}    ", end="", file=sys.stderr, flush=True)

    sol = solve_posegraph(
        graph,
        optimizer=args.optimizer,
        init=args.init,
        weights=args.weights,
        robust=args.robust,
        robust_param=args.robust_param,
        max_iterations=args.max_iterations,
        on_iteration=hook,
    )
    if not ctx.quiet:
        print(file=sys.stderr)
    result: dict[str, Any] = {
        "source": graph.source,
        "dim": graph.dim,
        "poses": len(sol.poses),
        "edges": len(graph.edges),
        "unknown_tags": graph.unknown_tags(),
        "optimizer": sol.optimizer,
        "init": sol.init_method,
        "weights": sol.weights,
        "robust": sol.robust,
        "initial_cost": sol.initial_cost,
        "final_cost": sol.final_cost,
        "sesync_cost": sol.final_cost if sol.weights == "sesync" else None,
        "iterations": sol.iterations,
        "costs": sol.costs,
        "solve_time_s": sol.time_s,
        "certified": None,
    }
    if sol.robust == "gnc":
        result["rejected_edges"] = [int(k) for k in np.flatnonzero(~sol.inliers)]
    if args.certify:
        if sol.weights != "sesync":
            result["certificate"] = {"reason": "the certificate is for the SE-Sync objective: use --weights sesync"}
            ctx.log("certification: not done (the SE-Sync certificate needs --weights sesync)")
        elif sol.robust is not None:
            result["certificate"] = {"reason": "no certificate for robust objectives"}
        else:
            from calgraph.estimation.posegraph import certify, solve_and_certify

            cert = certify(graph, sol.poses)
            if cert.certified is not True:
                ctx.log(
                    f"certification failed from {sol.init_method} init (f = {sol.final_cost:.6g}); retrying from Shonan"
                )
                sol, cert = solve_and_certify(
                    graph, init="shonan", optimizer=args.optimizer, max_iterations=args.max_iterations
                )
                for key in ("final_cost", "sesync_cost"):
                    result[key] = sol.final_cost
                result["init"] = sol.init_method
                result["iterations"] = sol.iterations
                result["costs"] = sol.costs
            result["certified"] = cert.certified
            result["certificate"] = {
                "reason": cert.reason,
                "negative_eigenvalues": cert.negative_eigenvalues,
                "min_eigenvalue": cert.min_eigenvalue,
                "tolerance": cert.tolerance,
                "stationarity": cert.stationarity,
                "duality_gap": cert.duality_gap,
            }
            ctx.log(f"certification: {cert.reason}")
    if args.cross_check:
        from calgraph.estimation.posegraph import solve_posegraph_casadi

        if sol.weights != "file" or sol.robust is not None:
            raise InputError("--cross-check re-solves the file-weighted least-squares objective", field="--cross-check")
        cs = solve_posegraph_casadi(graph, sol.initial)
        result["cross_check"] = {
            "casadi_cost": cs.cost,
            "relative_cost_difference": abs(cs.cost - sol.final_cost) / max(abs(sol.final_cost), 1e-300),
            "max_position_difference_m": max(
                float(np.abs(cs.poses[v][:3] - sol.poses[v][:3]).max()) for v in sol.poses
            ),
        }
    if args.ground_truth:
        from calgraph.estimation.posegraph import ate, rpe

        ids = sorted(sol.poses)
        gt = _ground_truth(args.ground_truth, ids)
        est = np.stack([sol.poses[v] for v in ids])
        a = ate(est, gt, align="se3")
        r = rpe(est, gt)
        result["ate_rmse_m"] = a.rmse
        result["ate_rot_rmse_deg"] = a.rot_rmse_deg
        result["rpe_rmse_m"] = r.rmse
        result["rpe_rot_rmse_deg"] = r.rot_rmse_deg
    if args.marginals:
        from calgraph.estimation.posegraph import marginal_covariances

        try:
            keys = [int(s) for s in args.marginals.split(",") if s.strip()]
        except ValueError:
            raise InputError(
                f"expected comma-separated integer ids, got {args.marginals!r}", field="--marginals"
            ) from None
        bad = [k for k in keys if k not in sol.poses]
        if bad:
            raise InputError(f"no vertex {bad[0]}", field="--marginals")
        assert sol.problem is not None
        result["marginals"] = {str(k): v for k, v in marginal_covariances(sol.problem.graph, sol.values, keys).items()}
    if args.write:
        out = PoseGraph(graph.dim, dict(sol.poses), list(graph.edges), set(graph.fixed), [], list(graph.comments))
        (write_toro if os.fspath(args.write).endswith(".graph") else write_g2o)(out, args.write)
        result["written"] = args.write
    log_posegraph(ctx.state, graph, sol.initial, sol)
    result["time_s"] = time.perf_counter() - t0
    return result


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
        lines.append(
            f"  ATE {result['ate_rmse_m']:.4g} m, "
            f"RPE {result['rpe_rmse_m']:.4g} m / {result['rpe_rot_rmse_deg']:.3g} deg"
        )
    if "written" in result:
        lines.append(f"  wrote {result['written']}")
    return "\n".join(lines)
