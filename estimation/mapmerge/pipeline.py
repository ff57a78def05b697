"""The whole pipeline (:func:`merge_maps`): find the common points, estimate ``T_a_b``, fuse."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import as_transform, pose_error
from calgraph.estimation.mapmerge.config import FloatArray, IntArray, MatchConfig
from calgraph.estimation.mapmerge.fusion import MergedMap, fuse_maps
from calgraph.estimation.mapmerge.graph import TransformEstimate, estimate_transform
from calgraph.estimation.mapmerge.hypotheses import _near_prior
from calgraph.estimation.mapmerge.joint import JointTest, associate, joint_test, prior_covariance_left
from calgraph.estimation.mapmerge.localmap import LocalMap
from calgraph.estimation.mapmerge.matching import Matching, match_maps
from calgraph.estimation.mapmerge.overlap import overlap_masks

__all__ = ["MergeResult", "merge_maps"]


@dataclass(frozen=True)
class MergeResult:
    """Result of :func:`merge_maps`: matching, factor-graph estimate, merged map, overlap masks, timings."""

    matching: Matching
    estimate: TransformEstimate
    merged: MergedMap
    overlap_a: NDArray[np.bool_]
    overlap_b: NDArray[np.bool_]
    config: MatchConfig
    timings_s: dict[str, float] = field(default_factory=dict)
    joint: JointTest | None = None
    """The acceptance test of the matching (association "joint"; None for "paper")."""

    @property
    def T_a_b(self) -> FloatArray:
        return self.estimate.T_a_b

    @property
    def matches(self) -> IntArray:
        return self.matching.matches


def _check_maps(map_a: LocalMap, map_b: LocalMap) -> None:
    for m, nm in ((map_a, "maps[0]"), (map_b, "maps[1]")):
        if not np.all(np.isfinite(m.points)):
            raise InputError("points contain NaN or inf", field=f"{nm}.points")
        if m.n_points < 3:
            raise DegenerateError("the transform T_a_b", f"map {m.name or nm} has only {m.n_points} points")


def merge_maps(
    map_a: LocalMap,
    map_b: LocalMap,
    cfg: MatchConfig | None = None,
    *,
    prior_T_a_b: ArrayLike | None = None,
    prior_cov: ArrayLike | None = None,
    robust: str = "huber",
    robust_k: float = 3.0,
) -> MergeResult:
    """Merge two adjacent local maps: find the common points, estimate ``T_a_b``, fuse.

    Parameters
    ----------
    map_a, map_b
        :class:`~calgraph.estimation.mapmerge.localmap.LocalMap` (each in its own frame; build them
        with :func:`~calgraph.estimation.mapmerge.localmap.observe_points` from world points and view points).
    cfg
        :class:`MatchConfig` (evaluation, threshold, eps0, search, ...).
    prior_T_a_b
        Optional rough prior (4, 4) mapping B's frame to A's (odometry).
    prior_cov
        The prior's covariance in gtsam's tangent (Pose3: 6x6, rotation rad then translation m;
        planar maps: Pose2 3x3, x, y m then theta rad; ``T_prior = T_true Exp(xi)``). Default:
        the config's prior gates read as 3 sigma (``prior_gate_rot_deg / 3``, ``prior_gate_trans_m / 3``).
    robust, robust_k
        Kernel of the factor graph ("huber", "cauchy", "none") and its threshold (whitened units).

    Raises
    ------
    InputError
        NaN in the points, bad settings.
    DegenerateError
        No overlap, too few common points (fewer than ``cfg.min_matches``), collinear common points.
    """
    cfg = (cfg or MatchConfig()).validate()
    _check_maps(map_a, map_b)
    if cfg.association == "joint":
        return _merge_joint(map_a, map_b, cfg, prior_T_a_b, prior_cov, robust, robust_k)
    planar = bool(map_a.planar and map_b.planar)
    t0 = time.perf_counter()
    matching = match_maps(map_a, map_b, cfg, prior_T_a_b=prior_T_a_b)
    t1 = time.perf_counter()
    need = cfg.min_matches if cfg.min_matches is not None else (3 if planar else 4)
    if len(matching.matches) < need:
        raise DegenerateError(
            "the transform T_a_b",
            f"too few common points in the overlapping view field ({len(matching.matches)} found, {need} needed)",
        )
    ov_a, ov_b = overlap_masks(map_a, map_b, matching.T_a_b, margin=False)
    n_ov = int(min(np.count_nonzero(ov_a), np.count_nonzero(ov_b)))
    if len(matching.matches) < cfg.min_explained * n_ov:
        raise DegenerateError(
            "the matching of the two maps",
            f"ambiguous: only {len(matching.matches)} of the {n_ov} points in the overlapping view field are matched "
            "(a shifted match along repeated structure?)",
        )
    est = estimate_transform(
        map_a, map_b, matching.matches, matching.T_a_b, robust=robust, robust_k=robust_k, planar=planar
    )
    if prior_T_a_b is not None and cfg.use_prior:
        prior = as_transform(prior_T_a_b, field="prior_T_a_b")
        if not _near_prior(est.T_a_b[None], prior, cfg)[0]:
            rot, tr = pose_error(est.T_a_b, prior)
            raise DegenerateError(
                "the transform T_a_b",
                f"the estimate from {len(matching.matches)} common points is {np.degrees(rot):.1f} deg / {tr:.2f} m "
                f"from the prior, outside its gate ({cfg.prior_gate_rot_deg} deg / {cfg.prior_gate_trans_m} m)",
            )
    t2 = time.perf_counter()
    merged = fuse_maps(map_a, map_b, est.T_a_b, matching.matches)
    # the fused common points are the factor-graph landmarks (same information weighting, jointly with T)
    pts = merged.points.copy()
    for n, (i, _j) in enumerate(matching.matches):
        k = int(np.flatnonzero(merged.from_a == i)[0])
        pts[k] = est.landmarks[n]
    merged = replace(merged, points=pts)
    in_a, in_b = overlap_masks(map_a, map_b, est.T_a_b)
    return MergeResult(
        matching, est, merged, in_a, in_b, cfg, {"match": t1 - t0, "solve": t2 - t1, "total": time.perf_counter() - t0}
    )


def _prior_cov_left(cfg: MatchConfig, prior: FloatArray, prior_cov: ArrayLike | None, mode: str) -> FloatArray:
    if prior_cov is not None:
        C = np.asarray(prior_cov, dtype=float)
        if C.shape not in ((6, 6), (3, 3)) or not np.all(np.isfinite(C)):
            raise InputError(
                f"expected a finite 6x6 (Pose3) or 3x3 (Pose2) covariance, got shape {C.shape}", field="prior_cov"
            )
        if np.linalg.eigvalsh((C + C.T) / 2.0)[0] <= 0:
            raise InputError("the prior's covariance must be positive definite", field="prior_cov")
        return prior_covariance_left(C, prior, mode)
    sr, st = np.deg2rad(cfg.prior_gate_rot_deg) / 3.0, cfg.prior_gate_trans_m / 3.0
    return np.diag({"6dof": [sr] * 3 + [st] * 3, "4dof": [sr] + [st] * 3, "planar": [sr, st, st]}[mode]) ** 2


def _merge_joint(
    map_a: LocalMap,
    map_b: LocalMap,
    cfg: MatchConfig,
    prior_T_a_b: ArrayLike | None,
    prior_cov: ArrayLike | None,
    robust: str,
    robust_k: float,
) -> MergeResult:
    planar = bool(map_a.planar and map_b.planar)
    mode = "planar" if planar else ("4dof" if cfg.gravity_aligned else "6dof")
    t0 = time.perf_counter()
    prior = P = None
    if prior_T_a_b is not None and cfg.use_prior:
        prior = as_transform(prior_T_a_b, field="prior_T_a_b")
        P = _prior_cov_left(cfg, prior, prior_cov, mode)
        ov_a, ov_b = overlap_masks(map_a, map_b, prior)
        if not (np.any(ov_a) or np.any(ov_b)):
            sig = np.sqrt(np.linalg.eigvalsh(P)[-1])
            from calgraph.estimation.mapmerge.localmap import in_view_field

            far = float(map_b.range_m[1])
            Vb = np.einsum("ij,njk->nik", prior, map_b.view_points)
            if not np.any(in_view_field(map_a.points, Vb, map_b.fov_deg, map_b.range_m, 3 * sig * (1 + far))):
                raise DegenerateError("the transform T_a_b", "the maps have no overlapping view field under the prior")
    jm = associate(map_a, map_b, cfg, mode=mode, prior_T_a_b=prior, prior_cov_left=P)
    t1 = time.perf_counter()
    need = cfg.min_matches if cfg.min_matches is not None else (3 if planar else 4)
    if prior is None:
        need = max(need, cfg.min_matches_no_prior)
    if len(jm.matches) < need:
        raise DegenerateError(
            "the transform T_a_b",
            f"too few common points in the overlapping view field ({len(jm.matches)} found, {need} needed"
            + (" without a prior)" if prior is None else ")"),
        )
    jt = joint_test(map_a, map_b, jm.matches, jm.T_a_b, cfg, mode=mode, prior_T_a_b=prior, prior_cov_left=P)
    if not jt.accepted:
        raise DegenerateError("the matching of the two maps", "; ".join(jt.reasons))
    if jm.runner_up >= cfg.ambiguity_ratio * len(jm.matches):
        raise DegenerateError(
            "the matching of the two maps",
            f"ambiguous: another transform, incompatible with the chosen one, matches {jm.runner_up} points "
            f"against {len(jm.matches)} (a shifted match along repeated structure?)",
        )
    matching = Matching(jt.T_a_b, jm.matches, float(len(jm.matches)), jm.n_hypotheses)
    est = estimate_transform(map_a, map_b, jm.matches, jt.T_a_b, robust=robust, robust_k=robust_k, planar=planar)
    t2 = time.perf_counter()
    merged = fuse_maps(map_a, map_b, est.T_a_b, jm.matches)
    pts = merged.points.copy()
    for n, (i, _j) in enumerate(jm.matches):
        k = int(np.flatnonzero(merged.from_a == i)[0])
        pts[k] = est.landmarks[n]
    merged = replace(merged, points=pts)
    in_a, in_b = overlap_masks(map_a, map_b, est.T_a_b)
    timings = {"match": t1 - t0, "solve": t2 - t1, "total": time.perf_counter() - t0}
    return MergeResult(matching, est, merged, in_a, in_b, cfg, timings, jt)
