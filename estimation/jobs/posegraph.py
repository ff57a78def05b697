"""Load, optimise, certify and record a pose graph: the ``calgraph posegraph`` job.

Library use (what the end-to-end demo calls)::

    from calgraph.estimation.posegraph import PoseGraph
    from calgraph.estimation.posegraph import solve_posegraph
    from calgraph.estimation.state.layout import log_posegraph

    g = PoseGraph(dim=3, poses={0: start0, 1: start1, ...})
    g.add_edge(0, 1, measurement_7, information_6x6)        # odometry and loop closures
    sol = solve_posegraph(g, init="odometry", optimizer="lm")
    log_posegraph(state, g, sol.initial, sol)
"""

from __future__ import annotations

import dataclasses
import io
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from calgraph.datasets.posegraph_io import read_g2o, read_posegraph, read_toro, read_tum, write_g2o, write_toro
from calgraph.estimation.errors import InputError
from calgraph.estimation.jobs import _check
from calgraph.estimation.jobs.context import LogFn, ProgressFn, RunContext
from calgraph.estimation.posegraph.graph import PoseGraph, check_pose_only
from calgraph.estimation.posegraph.init import init_fallback_warning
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
from calgraph.estimation.posegraph.solve import solve_posegraph
from calgraph.estimation.robust import check_width
from calgraph.estimation.state.layout import log_posegraph
from calgraph.estimation.state.store import SharedState

__all__ = ["posegraph", "DEFAULT_DATASET"]


def _load(input: str | None, dataset: str | None, format: str) -> PoseGraph:
    if input:
        reader = {"auto": read_posegraph, "g2o": read_g2o, "toro": read_toro}[format]
        return _check_magnitudes(reader(input), input)
    from calgraph import datasets  # the registry imports every generator: only for --dataset

    name = dataset or DEFAULT_DATASET
    datasets.info(name, kind="posegraph", field="--dataset")
    g = datasets.load(name)
    if not isinstance(g, PoseGraph):
        raise InputError(f"dataset {name!r} did not load as a pose graph", field="--dataset")
    return g


#: largest information entry accepted: far above any real file's (sigma 1e-50), yet products of two
#: stay finite in the solver (1e308 overflowed in the Shonan initialisation's noise model)
_MAX_INFORMATION = 1e100


def _check_magnitudes(g: PoseGraph, path: str) -> PoseGraph:
    """Refuse pose and measurement values over :data:`~calgraph.estimation.files.MAX_ABS_VALUE` (e.g. 1e308,
    which gtsam turns into a non-finite cost) and information entries over ``_MAX_INFORMATION``,
    naming the vertex or the edge's line."""
    from calgraph.estimation.files import MAX_ABS_VALUE

    ids = list(g.poses)
    if ids:
        P = np.stack([np.asarray(g.poses[v], dtype=float) for v in ids])
        bad = np.flatnonzero(np.any(np.abs(P) > MAX_ABS_VALUE, axis=1))
        if len(bad):
            raise InputError(f"vertex {ids[bad[0]]}: a pose value over the limit of {MAX_ABS_VALUE:g}", path=path)
    if g.edges:  # vectorised over the edges (one Python loop over 10^4 edges took 0.3 s), the first offender named
        info = np.abs(np.stack([e.information for e in g.edges])).reshape(len(g.edges), -1)
        meas = np.abs(np.stack([e.measurement for e in g.edges]))
        over_info = np.any(info > _MAX_INFORMATION, axis=1)
        over_meas = np.any(meas > MAX_ABS_VALUE, axis=1)
        bad = np.flatnonzero(over_info | over_meas)
        if len(bad):
            e = g.edges[int(bad[0])]
            what = (
                f"an information value over the limit of {_MAX_INFORMATION:g}"
                if over_info[bad[0]]
                else f"a measurement value over the limit of {MAX_ABS_VALUE:g}"
            )
            raise InputError(f"edge {e.i}-{e.j}: {what}", path=path, line=e.line or None)
    return g


def _is_tum(path: Path) -> bool:
    """Whether the first data line starts with a number (TUM ``stamp x y z qx qy qz qw``), not a g2o/TORO tag."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                tok = line.split()
                if tok and not tok[0].startswith("#"):
                    float(tok[0])
                    return True
    except ValueError:
        return False
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path=path) from None
    return False


def _read_stamps(path: str) -> np.ndarray:
    """Timestamps (n,) in seconds: the first column of a TUM file, or one number per line (``#`` comments)."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path=p, field="--stamps") from None
    data = [(k, line.split()) for k, line in enumerate(lines, 1) if line.strip() and not line.lstrip().startswith("#")]
    if not data:
        raise InputError("no timestamps", path=p, field="--stamps")
    if len(data[0][1]) == 8:
        return read_tum(p)[0]
    out = []
    for k, tok in data:
        try:
            if len(tok) != 1:
                raise ValueError
            out.append(float(tok[0]))
        except ValueError:
            raise InputError(
                f"expected one timestamp (seconds) per line, or a TUM file, got {' '.join(tok)[:60]!r}",
                path=p,
                line=k,
                field="--stamps",
            ) from None
    return np.asarray(out)


def _trajectory_metrics(
    poses: dict[int, np.ndarray],
    path: str,
    *,
    stamps: str | None,
    t_max_diff: float,
    t_offset: float,
    align: str,
    delta: float,
    delta_unit: str,
    all_pairs: bool,
) -> dict[str, Any]:
    """ATE and RPE of the solution against a ground-truth file (see :func:`posegraph`)."""
    from calgraph.estimation.posegraph import associate, ate, rpe

    p = Path(path)
    ids = sorted(poses)
    est = np.stack([poses[v] for v in ids])
    pairing: dict[str, Any]
    if not _is_tum(p):
        if stamps is not None:
            raise InputError(
                f"{p} is a g2o/TORO graph, matched to the solution by vertex id; --stamps pairs the vertices "
                "with a TUM ground truth by time",
                field="--stamps",
            )
        g = read_posegraph(p, check_connected=False)
        missing = [v for v in ids if v not in g.poses]
        if missing:
            raise InputError(f"ground truth lacks vertices {missing[:5]}", path=p)
        gt = np.stack([g.poses[v] for v in ids])
        pairing = {"by": "vertex id", "pairs": len(ids)}
    else:
        t_ref, gt_all = read_tum(p)
        if est.shape[1] == 3:  # a 2-D solution against a 3-D trajectory: compare as (4, 4) transforms
            from calgraph.estimation.posegraph import as_transforms

            est = as_transforms(est)
            gt_all = as_transforms(gt_all)
        if stamps is None:
            if len(gt_all) != len(ids):
                raise InputError(
                    f"the TUM ground truth has {len(gt_all)} poses and the graph {len(ids)}: without --stamps its "
                    "lines pair with the vertices in id order, so give --stamps FILE (one stamp per vertex) to pair "
                    "them by time",
                    path=p,
                )
            gt = gt_all
            pairing = {"by": "line order", "pairs": len(ids)}
        else:
            t_est = _read_stamps(stamps)
            if len(t_est) != len(ids):
                raise InputError(
                    f"{len(t_est)} timestamps for {len(ids)} vertices; expected one per vertex, in increasing id order",
                    path=Path(stamps),
                    field="--stamps",
                )
            ie, ir = associate(t_est, t_ref, max_diff=t_max_diff, offset=t_offset)
            est, gt = est[ie], gt_all[ir]
            pairing = {
                "by": "timestamp",
                "pairs": len(ie),
                "estimate_poses": len(ids),
                "ground_truth_poses": len(t_ref),
                "t_max_diff_s": t_max_diff,
                "t_offset_s": t_offset,
                "max_abs_dt_s": float(np.max(np.abs(t_est[ie] + t_offset - t_ref[ir]))),
            }
    a = ate(est, gt, align=align)
    try:
        r = rpe(est, gt, delta=delta, delta_unit=delta_unit, all_pairs=all_pairs, correct_scale=align == "sim3")
    except InputError as exc:
        if exc.field != "delta":
            raise
        raise InputError(exc.message, field="--delta") from None

    def stats(e: Any) -> dict[str, Any]:
        return {
            "rmse_m": e.rmse,
            "mean_m": e.mean,
            "median_m": e.median,
            "max_m": e.max,
            "rot_rmse_deg": e.rot_rmse_deg,
            "count": e.count,
        }

    return {
        "ate_rmse_m": a.rmse,
        "ate_rot_rmse_deg": a.rot_rmse_deg,
        "rpe_rmse_m": r.rmse,
        "rpe_rot_rmse_deg": r.rot_rmse_deg,
        "metrics": {
            "association": pairing,
            "align": align,
            "scale": a.scale,
            "ate": stats(a),
            "rpe": {
                **stats(r),
                "delta": delta,
                "delta_unit": delta_unit,
                "all_pairs": all_pairs,
                "scale_corrected": align == "sim3",
            },
        },
    }


def posegraph(
    *,
    input: str | None = None,
    dataset: str | None = None,
    format: str = "auto",
    optimizer: str | None = None,
    init: str = "chordal",
    robust: str | None = None,
    robust_param: float | None = None,
    weights: str | None = None,
    max_iterations: int = 100,
    write: str | None = None,
    certify: bool = False,
    cross_check: bool = False,
    ground_truth: str | None = None,
    stamps: str | None = None,
    t_max_diff: float = 0.01,
    t_offset: float = 0.0,
    align: str = "se3",
    delta: float = 1,
    delta_unit: str = "frames",
    all_pairs: bool = False,
    marginals: str | None = None,
    seed: int = 0,
    state: SharedState | None = None,
    log: LogFn | None = None,
    progress: ProgressFn | None = None,
    on_iteration: Callable[[int, float, float], None] | None = None,
) -> dict[str, Any]:
    """Optimise a pose graph and write it into ``state``; returns the result dict.

    Parameters are the options of ``calgraph posegraph``: ``input`` (a g2o or TORO file, read as
    ``format``) or ``dataset`` (default pose3example-grid); ``optimizer`` (None: lm, or newton with the
    SE-Sync objective), ``init``, ``robust`` (a kernel
    or gnc) and ``robust_param`` (width in whitened units), ``weights`` (file or sesync; None: file,
    or sesync with ``certify``, with a notice), ``max_iterations``; ``write`` (the optimised graph,
    TORO if it ends in .graph), ``certify`` (SE-Sync certificate: needs the SE-Sync objective, so
    ``weights="file"`` with it is an :class:`InputError` before anything is read), ``cross_check``
    (CasADi), ``marginals`` (comma-separated vertex ids).

    Trajectory metrics (as evo's ``evo_ape``/``evo_rpe``, see :mod:`calgraph.estimation.posegraph.metrics`):
    ``ground_truth`` is a g2o/TORO file (poses matched by vertex id) or a TUM file. A TUM ground
    truth pairs with the vertices (in increasing id order) line by line, or, with ``stamps`` (a
    file of one stamp per vertex, in id order: a TUM file's first column or one number per line),
    by time: nearest stamp within ``t_max_diff`` seconds after adding ``t_offset`` to the
    vertices' stamps, one to one. ``align`` (se3, sim3, none) aligns the estimate for the ATE;
    the RPE over ``delta`` ``delta_unit`` (frames or m; consecutive pairs as evo's default, or
    ``all_pairs``) needs no alignment, and with sim3 is scale-corrected (evo's ``--correct_scale``).
    ``on_iteration(iteration, cost_before, cost_after)`` is called after each solver iteration (the CLI
    draws a status line with it, which ``log("")`` ends).
    """
    _check.exclusive("--input", input is not None, "--dataset", dataset is not None)
    _check.text(input, "--input", optional=True)
    _check.text(dataset, "--dataset", optional=True)
    _check.choice(format, FORMATS, "--format")
    _check.choice(optimizer, OPTIMIZERS, "--optimizer", optional=True)
    _check.choice(init, INITIALISATIONS, "--init")
    _check.choice(robust, ROBUST_KERNELS, "--robust", optional=True)
    robust_param = check_width(_check.number(robust_param, "--robust-param", optional=True), field="--robust-param")
    _check.choice(weights, WEIGHTS, "--weights", optional=True)
    max_iterations = _check.integer(max_iterations, "--max-iterations", minimum=0)
    _check.output(write, "--write")
    _check.flag(certify, "--certify")
    _check.flag(cross_check, "--cross-check")
    _check.text(ground_truth, "--ground-truth", optional=True)
    _check.text(stamps, "--stamps", optional=True)
    t_max_diff = _check.number(t_max_diff, "--t-max-diff")
    t_offset = _check.number(t_offset, "--t-offset")
    _check.choice(align, ALIGNMENTS, "--align")
    _check.choice(delta_unit, DELTA_UNITS, "--delta-unit")
    delta = _check.number(delta, "--delta")
    _check.flag(all_pairs, "--all-pairs")
    if not (np.isfinite(t_max_diff) and t_max_diff >= 0):
        raise InputError(f"expected a non-negative number of seconds, got {t_max_diff}", field="--t-max-diff")
    if not np.isfinite(t_offset):
        raise InputError(f"expected a finite number of seconds, got {t_offset}", field="--t-offset")
    if delta_unit == "frames" and (delta != int(delta) or delta < 1):
        raise InputError(f"a delta in frames must be a positive integer, got {delta:g}", field="--delta")
    if delta_unit == "m" and not (np.isfinite(delta) and delta > 0):
        raise InputError(f"a delta in metres must be positive, got {delta:g}", field="--delta")
    if delta_unit == "frames":
        delta = int(delta)
    if stamps is not None and not ground_truth:
        raise InputError("--stamps gives the vertices' times for a TUM --ground-truth; there is none", field="--stamps")
    _check.text(marginals, "--marginals", optional=True)
    seed = _check.integer(seed, "--seed")
    if certify and weights == "file":
        raise InputError(
            "the SE-Sync certificate is for the SE-Sync objective: use --weights sesync (or leave --weights out, "
            "which --certify sets to sesync), or drop --certify",
            field="--certify",
        )
    ctx = RunContext.make(seed, state, log, progress)
    if weights is None:
        weights = "sesync" if certify else "file"
        if certify:
            ctx.log("note: --certify solves the SE-Sync objective (--weights sesync)")
    if optimizer is None:
        optimizer = "newton" if weights == "sesync" and robust is None else "lm"
    if optimizer == "newton" and (weights != "sesync" or robust is not None):
        raise InputError(
            "--optimizer newton (Riemannian Newton) minimises the SE-Sync objective: use it with --weights sesync "
            "(or --certify) and no --robust",
            field="--optimizer",
        )
    t0 = time.perf_counter()
    graph = _load(input, dataset, format)
    if graph.unknown and not ctx.quiet:
        warnings = io.StringIO()
        graph.warn_unknown(warnings)
        for line in warnings.getvalue().splitlines():
            ctx.log(line)
    if graph.edge2_g2o_order:
        ctx.log(f"note: {graph.edge2_g2o_order} EDGE2 line(s) have their information in g2o order, read as such")
    if graph.hypotheses_dropped:
        ctx.log(
            f"note: multi-hypothesis EDGE2 lines: the first hypothesis of each is read, {graph.hypotheses_dropped} "
            "alternative(s) are not (the file has no information: gtsam's City10000 pose noise is used)"
        )
    if certify and not graph.pose_only:
        check_pose_only(graph, "the SE-Sync certificate (--certify)")
    if weights == "sesync" and not graph.pose_only:
        check_pose_only(graph, "the SE-Sync objective (--weights sesync)")
    t_load = time.perf_counter() - t0
    lm = (
        f", {len(graph.landmark_ids())} landmarks, {len(graph.observations)} observations" if graph.observations else ""
    )
    pr = f", {len(graph.priors)} pose priors" if graph.priors else ""
    ctx.log(
        f"pose graph: {graph.dim}-D, {len(graph.vertex_ids())} poses, {len(graph.edges)} edges{lm}{pr} "
        f"({t_load:.3f} s to load)"
    )
    ctx.log(
        f"{init} initialisation, then {optimizer} (at most {max_iterations} iterations): "
        f"{len(graph.vertex_ids())} poses, {len(graph.edges)} edges ..."
    )
    sol = solve_posegraph(
        graph,
        optimizer=optimizer,
        init=init,
        weights=weights,
        robust=robust,
        robust_param=robust_param,
        max_iterations=max_iterations,
        on_iteration=on_iteration,
    )
    if on_iteration is not None:
        ctx.log("")  # ends the status line the iteration callback drew
    fallback = init_fallback_warning(init, sol.init_method)
    if fallback:
        ctx.log(fallback)
    result: dict[str, Any] = {
        "source": graph.source,
        "dim": graph.dim,
        "poses": len(sol.poses),
        "edges": len(graph.edges),
        "landmarks": len(sol.landmarks),
        "observations": len(graph.observations),
        "priors": len(graph.priors),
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
    if certify:
        if sol.robust is not None:
            result["certificate"] = {"reason": "no certificate for robust objectives"}
        else:
            from calgraph.estimation.posegraph import certify as certify_solution
            from calgraph.estimation.posegraph import polish_and_certify, solve_and_certify

            cert = certify_solution(graph, sol.poses)
            if cert.certified is not True and cert.negative_eigenvalues == 0 and sol.optimizer != "newton":
                ctx.log(f"certification: {cert.reason}; polishing with Riemannian Newton")
                sol, cert = polish_and_certify(graph, sol, cert, max_iterations=max_iterations)
                for key in ("final_cost", "sesync_cost"):
                    result[key] = sol.final_cost
                result["optimizer"] = sol.optimizer
                result["iterations"] = sol.iterations
                result["costs"] = sol.costs
            if cert.certified is not True:
                ctx.log(
                    f"certification failed from {sol.init_method} init (f = {sol.final_cost:.6g}); retrying from Shonan"
                )
                sol, cert = solve_and_certify(graph, init="shonan", optimizer=optimizer, max_iterations=max_iterations)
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
    if cross_check:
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
    if ground_truth:
        result.update(
            _trajectory_metrics(
                sol.poses,
                ground_truth,
                stamps=stamps,
                t_max_diff=t_max_diff,
                t_offset=t_offset,
                align=align,
                delta=delta,
                delta_unit=delta_unit,
                all_pairs=all_pairs,
            )
        )
    if marginals:
        from calgraph.estimation.posegraph import marginal_covariances

        try:
            keys = [int(s) for s in marginals.split(",") if s.strip()]
        except ValueError:
            raise InputError(f"expected comma-separated integer ids, got {marginals!r}", field="--marginals") from None
        bad = [k for k in keys if k not in sol.poses]
        if bad:
            raise InputError(f"no vertex {bad[0]}", field="--marginals")
        values, problem = sol.gtsam_problem(graph)
        result["marginals"] = {str(k): v for k, v in marginal_covariances(problem.graph, values, keys).items()}
    if write:
        out = dataclasses.replace(graph, poses=dict(sol.poses), landmarks=dict(sol.landmarks), unknown=[])
        (write_toro if os.fspath(write).endswith(".graph") else write_g2o)(out, write)
        result["written"] = write
    log_posegraph(ctx.state, graph, sol.initial, sol)
    result["time_s"] = time.perf_counter() - t0
    return result
