"""Merge two adjacent local maps through their view fields (factor graph + fusion): the ``calgraph mapmerge`` job."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from calgraph.datasets.mapmerge_json import read_mapmerge_json
from calgraph.estimation.geometry import pose_error
from calgraph.estimation.jobs import _check
from calgraph.estimation.jobs.context import LogFn, ProgressFn, RunContext
from calgraph.estimation.mapmerge import (
    EVALUATIONS,
    FINALS,
    ROBUST_KERNELS,
    SEARCHES,
    THRESHOLDS,
    MapPair,
    MatchConfig,
    cross_check_casadi,
    is_true_matching,
    merge_maps,
    threshold_sweep,
)
from calgraph.estimation.state.layout import log_mapmerge
from calgraph.estimation.state.store import SharedState

__all__ = ["mapmerge", "format_human", "ROBUST"]

#: choices of --robust
ROBUST = ROBUST_KERNELS


def _load(input: str | None, dataset: str, seed: int, scene_seed: int | None) -> MapPair:
    if input:
        return read_mapmerge_json(input)
    from calgraph import datasets

    info = datasets.info(dataset, kind="mapmerge", field="--dataset")
    if info.source.startswith("synthetic"):
        seed = seed if scene_seed is None else scene_seed
        return datasets.load(dataset, seed=int(seed))  # type: ignore[no-any-return]
    return datasets.load(dataset)  # type: ignore[no-any-return]


def mapmerge(
    *,
    input: str | None = None,
    dataset: str = "mapmerge_rooms",
    evaluation: str = "gradual",
    threshold: str = "variable",
    eps0: float = 0.3,
    r0: float = 4.0,
    search: str = "overlap",
    final: str = "gate",
    no_prior: bool = False,
    robust: str = "huber",
    sweep: bool = False,
    cross_check: bool = False,
    scene_seed: int | None = None,
    seed: int = 0,
    state: SharedState | None = None,
    log: LogFn | None = None,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Merge map B into map A and write both, the matches and the merged map into ``state``.

    Parameters are the options of ``calgraph mapmerge``: ``input`` (two maps as JSON) or ``dataset``
    (default mapmerge_rooms; ``scene_seed`` seeds a synthetic one, default ``seed``); the matching's
    ``evaluation``, ``threshold`` (fixed or variable), ``eps0`` and ``r0`` (metres), ``search``,
    ``final``; ``no_prior`` (ignore the input's rough T_a_b), ``robust`` (kernel), ``sweep`` (freedom
    of threshold), ``cross_check`` (CasADi). Returns T_a_b (4x4), its covariance and sigmas, the
    matches and the sizes.
    """
    _check.exclusive("--input", input is not None, "--dataset", dataset != "mapmerge_rooms")
    _check.text(input, "--input", optional=True)
    _check.text(dataset, "--dataset")
    _check.choice(evaluation, EVALUATIONS, "--evaluation")
    _check.choice(threshold, THRESHOLDS, "--threshold")
    eps0 = _check.number(eps0, "--eps0")
    r0 = _check.number(r0, "--r0")
    _check.choice(search, SEARCHES, "--search")
    _check.choice(final, FINALS, "--final")
    for value, option in ((no_prior, "--no-prior"), (sweep, "--sweep"), (cross_check, "--cross-check")):
        _check.flag(value, option)
    _check.choice(robust, ROBUST, "--robust")
    scene_seed = _check.integer(scene_seed, "--scene-seed", optional=True)
    seed = _check.integer(seed, "--seed")
    ctx = RunContext.make(seed, state, log, progress)
    pair = _load(input, dataset, ctx.seed, scene_seed)
    cfg = MatchConfig(
        evaluation=evaluation,
        threshold=threshold,
        eps0_m=float(eps0),
        r0_m=float(r0),
        search=search,
        final=final,
        seed=int(ctx.seed),
        gravity_aligned=pair.gravity_aligned,
    ).validate()
    prior = None if no_prior else pair.prior_T_a_b
    ctx.log(
        f"map A: {pair.map_a.n_points} points, {len(pair.map_a.view_points)} view points; "
        f"map B: {pair.map_b.n_points} points, {len(pair.map_b.view_points)} view points"
        + ("; with a rough prior" if prior is not None else "; no prior")
    )
    res = merge_maps(pair.map_a, pair.map_b, cfg, prior_T_a_b=prior, robust=robust)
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
    if cross_check:
        out["cross_check"] = cross_check_casadi(pair.map_a, pair.map_b, res.matches, est, res.matching.T_a_b)
    if sweep:
        truth = pair.true_matches
        if truth is None:
            truth = res.matches
            ctx.log("no true matching in the input: sweeping against this run's matching")
        sw = threshold_sweep(pair.map_a, pair.map_b, truth, replace(cfg), prior_T_a_b=prior, progress=ctx.progress)
        out["threshold_range_m"] = list(sw.threshold_range_m) if sw.threshold_range_m else None
        out["freedom_of_threshold"] = sw.freedom
        out["sweep"] = {"eps_grid_m": sw.eps_grid_m, "success": sw.success}
    log_mapmerge(ctx.state, pair.map_a, pair.map_b, res)
    ctx.state.text("summary", format_human(out))
    return out


def format_human(result: dict[str, Any]) -> str:
    """The result as text: matches, T_a_b, sigmas, errors (the CLI prints it; the state's summary)."""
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
        rng = result["threshold_range_m"]
        where = f"eps0 {rng[0]:.3f} .. {rng[1]:.3f} m" if rng else "no eps0 finds the true matching"
        lines.append(f"freedom of threshold: {result['freedom_of_threshold']:.2f} ({where})")
    if "cross_check" in result:
        c = result["cross_check"]
        lines.append(f"CasADi cross-check: rotation {c['rot_diff_deg']:.2e} deg, translation {c['trans_diff_m']:.2e} m")
    return "\n".join(lines)
