"""Integration of two adjacent small-area maps through their view fields, estimated as a factor graph.

Method (after the IEEE SMC paper on integrating two adjacent small-area stereo
maps with view-field information):

1. **Overlapping view field.** Under a hypothesis ``T_a_b``, a point of map A
   is a candidate common point when it also lies in a view field of a view
   point of map B (moved into A's frame), and vice versa
   (:func:`overlap_masks`, vectorised point-in-frustum tests). ``search="all"``
   uses the whole area instead.
2. **Correspondence search.** Hypotheses come from minimal sets of points
   (triplets in 3-D, pairs for planar maps): a local triplet of A is paired
   with every triplet of B whose pairwise distances agree within a tolerance
   from the measurement covariances (distances are invariant under rigid
   motion), then pre-verified by a few neighbours of the triplet. With a rough
   prior ``T_a_b`` (odometry) only points in the prior's overlap are used and
   hypotheses far from the prior are dropped.
3. **Evaluation.** Each hypothesis is scored over its mutual-nearest pairs
   ``d_ij`` (one-to-one): ``fixed`` counts pairs with ``d < eps``;
   ``gradual`` adds ``1 - (d / eps)^2`` (decreasing gradually, truncated at
   ``eps``). The threshold is ``fixed`` (``eps = eps0``) or ``variable`` with the
   distance ``r`` from view point to object point following the stereo error
   model (depth sigma grows with ``r^2``): ``eps = eps0 * sqrt(((r_i/r0)^4 + (r_j/r0)^4) / 2)``.
   The best hypotheses are refined (match, weighted Umeyama fit, repeat); the
   best refined one gives the matching.
4. **Estimation.** ``T_a_b`` (Pose3, or Pose2 for planar maps) and one landmark
   per common point (in A's frame) with each map's full 3x3 (2x2) measurement
   covariance, a robust kernel against wrong matches, solved with
   :func:`estimation.solve.optimize`; the marginal covariance of ``T_a_b`` is
   reported. :func:`cross_check_casadi` re-solves the same objective in CasADi.
5. **Merged map.** Every point of both maps, common points fused by
   information weighting, with provenance.

Quality measure: the *freedom of threshold*, the ratio of the largest to the
smallest ``eps0`` that still yields the true matching (:func:`threshold_sweep`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from calgraph.datasets.localmap import LocalMap, in_view_field
from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import as_transform, pose_error, transform_from_rt, umeyama
from calgraph.estimation.robust import robust_noise
from calgraph.estimation.solve import SolveResult, optimize

__all__ = [
    "EVALUATIONS",
    "THRESHOLDS",
    "SEARCHES",
    "MatchConfig",
    "Matching",
    "TransformEstimate",
    "MergedMap",
    "MergeResult",
    "SweepResult",
    "overlap_masks",
    "HypothesisSet",
    "generate_hypotheses",
    "match_maps",
    "estimate_transform",
    "cross_check_casadi",
    "fuse_maps",
    "merge_maps",
    "threshold_sweep",
    "freedom_from_success",
    "is_true_matching",
    "select_matching",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
EVALUATIONS = ("fixed", "gradual")
THRESHOLDS = ("fixed", "variable")
SEARCHES = ("overlap", "all")
ROBUST_KERNELS = ("huber", "cauchy", "none")
FINALS = ("gate", "threshold")


@dataclass(frozen=True)
class MatchConfig:
    """Settings of the correspondence search.

    Attributes
    ----------
    evaluation
        "fixed" (0/1 within the threshold) or "gradual" (``1 - (d/eps)^2``, truncated at eps).
    threshold
        "fixed" (``eps = eps0``) or "variable" (``eps0 * (r / r0)^2`` on both points' ranges).
    eps0_m
        Threshold (m); for "variable" the threshold at range ``r0_m``.
    r0_m
        Reference range of the variable threshold (m).
    search
        "overlap" (only points in the overlapping view field count) or "all" (whole area).
    use_prior
        Use the rough prior ``T_a_b`` when one is given.
    prior_gate_rot_deg, prior_gate_trans_m
        Hypotheses further than this from the prior are dropped.
    side_min_m, side_max_m
        Side lengths of the minimal sets (m); default 5 % of the larger far range, and the larger
        of 40 % of it and three times A's median nearest-neighbour spacing.
    sets_per_anchor
        Minimal sets drawn around each anchor point.
    max_anchors
        Anchors (points of A) used at most (subsampled with ``seed``).
    refine_top
        Best hypotheses refined by matching and refitting.
    max_set_points
        At most this many points of each map (a seeded random subset of the precise ones) form minimal sets.
    max_hypotheses
        Hypotheses kept after pre-verification (those with the most verified neighbours).
    final
        How the final matching is decided under the best (refined) hypothesis:
        "gate" keeps mutual-nearest pairs whose Mahalanobis distance under the
        two points' covariances passes a chi-square gate (the threshold then
        only steers the search); "threshold" keeps the pairs within the
        threshold (the paper's rule).
    gate_probability
        Chi-square probability of the gate (3 dof; 2 for planar maps).
    precise_fraction
        Minimal sets are drawn from this fraction of each map's points with the
        smallest covariance (long axis): precise points give precise hypotheses
        and tight distance tolerances.
    min_matches
        Fewest common points accepted (default 4 in 3-D, 3 planar).
    min_explained
        The matches must cover at least this fraction of the points that lie in the
        overlapping view field under the final ``T_a_b`` (of the map with fewer such
        points); otherwise the matching is ambiguous (e.g. a shift along repeated
        structure) and :func:`merge_maps` refuses it.
    seed
        Seed of the anchor subsampling and set drawing.
    """

    evaluation: str = "gradual"
    threshold: str = "variable"
    eps0_m: float = 0.3
    r0_m: float = 4.0
    search: str = "overlap"
    use_prior: bool = True
    prior_gate_rot_deg: float = 30.0
    prior_gate_trans_m: float = 3.0
    side_min_m: float | None = None
    side_max_m: float | None = None
    sets_per_anchor: int = 4
    max_anchors: int = 200
    refine_top: int = 4
    final: str = "gate"
    gate_probability: float = 0.999
    precise_fraction: float = 0.8
    max_set_points: int = 150
    max_hypotheses: int = 2000
    min_matches: int | None = None
    min_explained: float = 0.5
    seed: int = 0

    def validate(self) -> MatchConfig:
        """Raise :class:`InputError` naming the bad field."""
        if self.evaluation not in EVALUATIONS:
            raise InputError(f"expected one of {EVALUATIONS}, got {self.evaluation!r}", field="--evaluation")
        if self.threshold not in THRESHOLDS:
            raise InputError(f"expected one of {THRESHOLDS}, got {self.threshold!r}", field="--threshold")
        if self.search not in SEARCHES:
            raise InputError(f"expected one of {SEARCHES}, got {self.search!r}", field="--search")
        if not (np.isfinite(self.eps0_m) and self.eps0_m > 0):
            raise InputError(f"threshold must be a positive number of metres, got {self.eps0_m}", field="--eps0")
        if self.final not in FINALS:
            raise InputError(f"expected one of {FINALS}, got {self.final!r}", field="--final")
        if not (np.isfinite(self.r0_m) and self.r0_m > 0):
            raise InputError(f"reference range must be positive, got {self.r0_m}", field="r0_m")
        return self


# ----------------------------------------------------------------------------------------------
# Geometry helpers


def _apply(T: FloatArray, p: FloatArray) -> FloatArray:
    return p @ T[:3, :3].T + T[:3, 3]


def _lambda_max(C: FloatArray) -> FloatArray:
    return np.asarray(np.linalg.eigvalsh(C)[..., -1], dtype=float)


def _margins(m: LocalMap, cov: FloatArray) -> FloatArray:
    """Per-point widening (m) of view fields for noisy points: 3 sigma along the long axis."""
    return 3.0 * np.sqrt(np.clip(_lambda_max(cov), 0.0, None))


def overlap_masks(
    map_a: LocalMap, map_b: LocalMap, T_a_b: ArrayLike, *, margin: bool = True
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Which points lie in the overlapping view field under ``T_a_b``.

    Returns ``(in_a, in_b)``: (N_A,) points of A inside a view field of a view
    point of B (B's view points moved into A's frame), and (N_B,) points of B
    inside a view field of A. With ``margin`` each field is widened by 3 sigma
    of the point's covariance (long axis).
    """
    T = as_transform(T_a_b, field="T_a_b")
    Ca, Cb = map_a.covariances(), map_b.covariances()
    ma = _margins(map_a, Ca) if margin else 0.0
    mb = _margins(map_b, Cb) if margin else 0.0
    Vb_in_a = np.einsum("ij,njk->nik", T, map_b.view_points)
    in_a = in_view_field(map_a.points, Vb_in_a, map_b.fov_deg, map_b.range_m, ma).any(axis=1)
    in_b = in_view_field(_apply(T, map_b.points), map_a.view_points, map_a.fov_deg, map_a.range_m, mb).any(axis=1)
    return np.asarray(in_a, dtype=bool), np.asarray(in_b, dtype=bool)


def _kabsch_batch(A: FloatArray, B: FloatArray) -> FloatArray:
    """Rigid transforms (H, 4, 4) taking minimal sets ``B`` (H, k, d) onto ``A`` (H, k, d), unweighted.

    The batched form of :func:`estimation.alignment.umeyama` for the many
    minimal-set hypotheses (tested against it); degenerate sets are the
    caller's to avoid.
    """
    ca, cb = A.mean(axis=1), B.mean(axis=1)
    M = np.einsum("hki,hkj->hij", A - ca[:, None], B - cb[:, None])
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    D = np.zeros_like(M)
    dim = A.shape[2]
    idx = np.arange(dim)
    D[:, idx, idx] = 1.0
    D[:, dim - 1, dim - 1] = d
    R = U @ D @ Vt
    t = ca - np.einsum("hij,hj->hi", R, cb)
    T = np.tile(np.eye(4), (len(A), 1, 1))
    T[:, :dim, :dim] = R
    T[:, :dim, 3] = t
    return T


# ----------------------------------------------------------------------------------------------
# Hypotheses


@dataclass
class _MapData:
    m: LocalMap
    cov: FloatArray
    ranges: FloatArray
    margin: FloatArray
    tree: Any
    dim: int


def _prep(m: LocalMap, planar: bool) -> _MapData:
    cov = m.covariances()
    return _MapData(m, cov, m.ranges(), _margins(m, cov), cKDTree(m.points), 2 if planar else 3)


@dataclass
class HypothesisSet:
    """Transform hypotheses with their mutual-nearest pairs (eps-independent, reused by the sweep).

    ``T`` (H, 4, 4) candidate ``T_a_b``; pairs flattened over hypotheses:
    ``pair_h``, ``pair_i`` (into A), ``pair_j`` (into B), ``pair_d`` (m),
    ``pair_overlap`` (both points in the overlapping view field under that hypothesis).
    """

    T: FloatArray
    pair_h: IntArray
    pair_i: IntArray
    pair_j: IntArray
    pair_d: FloatArray
    pair_overlap: NDArray[np.bool_]
    planar: bool
    n_minimal_sets: int
    time_s: float


def _mutual_pairs(
    Ts: FloatArray, a: _MapData, b: _MapData, cap_m: float
) -> tuple[IntArray, IntArray, IntArray, FloatArray, NDArray[np.bool_]]:
    """Mutual-nearest pairs within ``cap_m`` for each hypothesis, with overlap flags."""
    out_h, out_i, out_j, out_d, out_o = [], [], [], [], []
    na, nb = a.m.n_points, b.m.n_points
    chunk = max(1, 400000 // max(na, nb, 1))
    for s in range(0, len(Ts), chunk):
        T = Ts[s : s + chunk]
        R, t = T[:, :3, :3], T[:, :3, 3]
        qb = np.einsum("hij,nj->hni", R, b.m.points) + t[:, None, :]  # B in A's frame
        pa = np.einsum("hji,hnj->hni", R, a.m.points[None] - t[:, None, :])  # A in B's frame
        dB, iB = a.tree.query(qb.reshape(-1, 3), distance_upper_bound=cap_m)
        _, iA = b.tree.query(pa.reshape(-1, 3), distance_upper_bound=cap_m)
        iB = iB.reshape(len(T), nb)
        iA = iA.reshape(len(T), na)
        dB = dB.reshape(len(T), nb)
        hh, jj = np.nonzero(iB < na)
        ii = iB[hh, jj]
        ok = iA[hh, ii] == jj
        hh, jj, ii = hh[ok], jj[ok], ii[ok]
        # overlap: a_i in a view field of B (tested in B's frame), T b_j in a view field of A
        in_b_field = _in_any_field(pa[hh, ii], b.m, a.margin[ii])
        in_a_field = _in_any_field(qb[hh, jj], a.m, b.margin[jj])
        out_h.append(hh + s)
        out_i.append(ii)
        out_j.append(jj)
        out_d.append(dB[hh, jj])
        out_o.append(in_b_field & in_a_field)
    cat = np.concatenate
    if not out_h:
        e = np.zeros(0, dtype=np.int64)
        return e, e, e, np.zeros(0), np.zeros(0, dtype=bool)
    return (
        cat(out_h).astype(np.int64),
        cat(out_i).astype(np.int64),
        cat(out_j).astype(np.int64),
        cat(out_d),
        cat(out_o),
    )


def _in_any_field(p: FloatArray, m: LocalMap, margin: FloatArray) -> NDArray[np.bool_]:
    if len(p) == 0:
        return np.zeros(0, dtype=bool)
    out = np.zeros(len(p), dtype=bool)
    step = max(1, 200000 // len(m.view_points))
    for s in range(0, len(p), step):
        out[s : s + step] = in_view_field(
            p[s : s + step], m.view_points, m.fov_deg, m.range_m, margin[s : s + step]
        ).any(axis=1)
    return out


def _distance_variance(P: FloatArray, C: FloatArray, i: IntArray, j: IntArray) -> tuple[FloatArray, FloatArray]:
    """Distances between points i and j and their variance ``u^T (C_i + C_j) u`` (u the unit direction)."""
    d = P[j] - P[i]
    n = np.linalg.norm(d, axis=-1)
    u = d / np.where(n > 0, n, 1.0)[..., None]
    v = np.einsum("...i,...ij,...j->...", u, C[i] + C[j], u)
    return n, v


def _minimal_sets_a(
    a: _MapData, allowed: NDArray[np.bool_], cfg: MatchConfig, k: int, rng: np.random.Generator
) -> tuple[IntArray, list[IntArray]]:
    """Local minimal sets (S, k) of A around anchors, and each set's verification neighbours."""
    P = a.m.points[:, : a.dim]
    smin, smax = float(cfg.side_min_m or 0.0), float(cfg.side_max_m or np.inf)
    idx = np.flatnonzero(allowed)
    if len(idx) > cfg.max_anchors:
        idx = np.sort(rng.choice(idx, cfg.max_anchors, replace=False))
    tree = cKDTree(P[allowed]) if np.any(allowed) else None
    allowed_idx = np.flatnonzero(allowed)
    sets: list[list[int]] = []
    verify: list[IntArray] = []
    if tree is None:
        return np.zeros((0, k), dtype=np.int64), verify
    for i0 in idx:
        nb = allowed_idx[tree.query_ball_point(P[i0], smax)]
        dist = np.linalg.norm(P[nb] - P[i0], axis=1)
        far = nb[dist >= smin]
        if len(far) < k - 1:
            continue
        near_all = nb[nb != i0]
        made = 0
        for _ in range(6 * cfg.sets_per_anchor):
            if made >= cfg.sets_per_anchor:
                break
            pick = rng.choice(far, k - 1, replace=False)
            s = np.concatenate([[i0], pick])
            if k == 3:
                e1, e2 = P[s[1]] - P[s[0]], P[s[2]] - P[s[0]]
                d12 = np.linalg.norm(P[s[1]] - P[s[2]])
                area2 = np.linalg.norm(np.cross(e1, e2))
                longest = max(np.linalg.norm(e1), np.linalg.norm(e2), d12)
                if d12 < smin or area2 / longest < 0.5 * smin:  # height of the triangle
                    continue
            sets.append(s.tolist())
            rest = np.setdiff1d(near_all, s)
            verify.append(rng.permutation(rest)[:8])
            made += 1
    return np.asarray(sets, dtype=np.int64).reshape(-1, k), verify


def generate_hypotheses(
    map_a: LocalMap,
    map_b: LocalMap,
    cfg: MatchConfig | None = None,
    *,
    prior_T_a_b: ArrayLike | None = None,
    planar: bool | None = None,
    cap_m: float = 6.0,
) -> HypothesisSet:
    """Transform hypotheses from minimal sets pruned by distance invariants, with their mutual-nearest pairs.

    Parameters
    ----------
    map_a, map_b
        The two maps (each in its own frame).
    cfg
        Search settings (:class:`MatchConfig`); only the eps-independent fields are used here.
    prior_T_a_b
        Rough prior (4, 4); restricts minimal sets to its (widened) overlap and gates the hypotheses.
    planar
        Use pairs and 2-D fits (default: both maps planar).
    cap_m
        Pairs farther apart than this are not kept (an upper bound of any threshold used later).
    """
    cfg = (cfg or MatchConfig()).validate()
    t0 = time.perf_counter()
    far = max(float(map_a.range_m[1]), float(map_b.range_m[1]))
    nn = float(np.median(cKDTree(map_a.points).query(map_a.points, k=2)[0][:, 1])) if map_a.n_points > 1 else 0.0
    cfg = replace(
        cfg,
        side_min_m=0.05 * far if cfg.side_min_m is None else cfg.side_min_m,
        side_max_m=max(0.4 * far, 3.0 * nn) if cfg.side_max_m is None else cfg.side_max_m,
    )
    planar = bool(map_a.planar and map_b.planar) if planar is None else planar
    a, b = _prep(map_a, planar), _prep(map_b, planar)
    k = 2 if planar else 3
    rng = np.random.default_rng(cfg.seed)
    allowed_a: NDArray[np.bool_] = np.ones(map_a.n_points, dtype=bool)
    allowed_b: NDArray[np.bool_] = np.ones(map_b.n_points, dtype=bool)
    prior = None
    if prior_T_a_b is not None and cfg.use_prior:
        prior = as_transform(prior_T_a_b, field="prior_T_a_b")
        widen = cfg.prior_gate_trans_m + np.deg2rad(cfg.prior_gate_rot_deg) * float(map_b.range_m[1])
        Vb_in_a = np.einsum("ij,njk->nik", prior, map_b.view_points)
        allowed_a = np.asarray(
            in_view_field(map_a.points, Vb_in_a, map_b.fov_deg, map_b.range_m, widen).any(axis=1), dtype=bool
        )
        allowed_b = np.asarray(
            in_view_field(_apply(prior, map_b.points), map_a.view_points, map_a.fov_deg, map_a.range_m, widen).any(
                axis=1
            ),
            dtype=bool,
        )
        if not (np.any(allowed_a) and np.any(allowed_b)):
            raise DegenerateError("the transform T_a_b", "the maps have no overlapping view field under the prior")
    if cfg.precise_fraction < 1.0:
        la, lb = _lambda_max(a.cov), _lambda_max(b.cov)
        allowed_a &= la <= np.quantile(la, cfg.precise_fraction)
        allowed_b &= lb <= np.quantile(lb, cfg.precise_fraction)
    for allowed in (allowed_a, allowed_b):
        if np.count_nonzero(allowed) > cfg.max_set_points:
            idx = np.flatnonzero(allowed)
            allowed[rng.choice(idx, len(idx) - cfg.max_set_points, replace=False)] = False
    sets, verify = _minimal_sets_a(a, allowed_a, cfg, k, rng)
    sub_b = np.flatnonzero(allowed_b)  # distance invariants only among B's set points
    PB = map_b.points[sub_b, : b.dim]
    jb = sub_b
    DB = np.linalg.norm(PB[:, None, :] - PB[None, :, :], axis=2)
    u = (PB[None, :, :] - PB[:, None, :]) / np.where(DB > 0, DB, 1.0)[..., None]
    Cb = b.cov[sub_b, : b.dim, : b.dim]
    ub = np.einsum("ijk,ikl->ijl", u, Cb)  # u^T C_i for each i
    VB = np.einsum("ijk,ijk->ij", ub, u) + np.einsum("ijk,jkl,ijl->ij", u, Cb, u)
    pair_ok = ~np.eye(len(sub_b), dtype=bool)
    PA = map_a.points[:, : a.dim]
    Ca = a.cov[:, : a.dim, : a.dim]
    hyp_a: list[IntArray] = []
    hyp_b: list[IntArray] = []
    for s in sets:
        d01, v01 = _distance_variance(PA, Ca, s[[0]], s[[1]])
        ok01 = pair_ok & (np.abs(DB - d01[0]) <= 3.0 * np.sqrt(v01[0] + VB))
        j0, j1 = np.nonzero(ok01)
        if len(j0) == 0:
            continue
        if k == 2:
            hyp_a.append(np.tile(s, (len(j0), 1)))
            hyp_b.append(np.column_stack([jb[j0], jb[j1]]))
            continue
        d02, v02 = _distance_variance(PA, Ca, s[[0]], s[[2]])
        d12, v12 = _distance_variance(PA, Ca, s[[1]], s[[2]])
        ok2 = (
            pair_ok[j0]
            & pair_ok[j1]
            & (np.abs(DB[j0] - d02[0]) <= 3.0 * np.sqrt(v02[0] + VB[j0]))
            & (np.abs(DB[j1] - d12[0]) <= 3.0 * np.sqrt(v12[0] + VB[j1]))
        )
        p, j2 = np.nonzero(ok2)
        if len(p) == 0:
            continue
        hyp_a.append(np.tile(s, (len(p), 1)))
        hyp_b.append(np.column_stack([jb[j0[p]], jb[j1[p]], jb[j2]]))
    Ts: list[FloatArray] = []
    if hyp_a:
        HA = np.concatenate(hyp_a)
        HB = np.concatenate(hyp_b)
        # which minimal set each hypothesis came from (for verification)
        owner = np.concatenate(
            [np.full(len(h), n, dtype=np.int64) for n, h in zip(_owners(sets, hyp_a), hyp_a, strict=True)]
        )
        T = _kabsch_batch(PA[HA], map_b.points[:, : b.dim][HB])
        if planar:
            T[:, 2, 3] = 0.0
        if prior is not None:
            near = _near_prior(T, prior, cfg)
            T, owner = T[near], owner[near]
        hits = _preverify(T, owner, verify, a, b)
        keep = np.flatnonzero(hits >= 0)
        if len(keep) > cfg.max_hypotheses:
            keep = keep[np.argsort(-hits[keep], kind="stable")[: cfg.max_hypotheses]]
        Ts.append(T[np.sort(keep)])
    if prior is not None:
        Ts.append(prior[None])
    T_all = np.concatenate(Ts) if Ts else np.zeros((0, 4, 4))
    h, i, j, d, o = _mutual_pairs(T_all, a, b, cap_m)
    return HypothesisSet(T_all, h, i, j, d, o, planar, len(sets), time.perf_counter() - t0)


def _owners(sets: IntArray, hyp_a: list[IntArray]) -> list[int]:
    """Index of the minimal set of each block of hypotheses (blocks are appended in set order)."""
    out = []
    row = {tuple(s): n for n, s in enumerate(sets.tolist())}
    for h in hyp_a:
        out.append(row[tuple(h[0].tolist())])
    return out


def _preverify(T: FloatArray, owner: IntArray, verify: list[IntArray], a: _MapData, b: _MapData) -> FloatArray:
    """Fraction of the set's neighbours in A with a B point nearby under each hypothesis; -1 below a third."""
    nv = np.array([len(v) for v in verify])
    if len(T) == 0 or nv.max(initial=0) == 0:
        return np.zeros(len(T))
    width = int(nv.max())
    V = np.full((len(verify), width), -1, dtype=np.int64)
    for n, v in enumerate(verify):
        V[n, : len(v)] = v
    idx = V[owner]  # (H, width)
    valid = idx >= 0
    pts = a.m.points[np.where(valid, idx, 0)]
    R, t = T[:, :3, :3], T[:, :3, 3]
    pb = np.einsum("hji,hnj->hni", R, pts - t[:, None, :])
    dist, _ = b.tree.query(pb.reshape(-1, 3))
    dist = dist.reshape(idx.shape)
    tol = (
        3.0 * np.sqrt(2.0 * _lambda_max(a.cov)[np.where(valid, idx, 0)])
        + 0.05
        + 0.03 * np.linalg.norm(pts - pts.mean(axis=1, keepdims=True), axis=2)
    )
    hits = np.sum((dist <= tol) & valid, axis=1)
    nvalid = np.sum(valid, axis=1)
    frac = hits / np.maximum(nvalid, 1)
    return np.where(hits >= np.ceil(nvalid / 3.0), frac, -1.0)


def _near_prior(T: FloatArray, prior: FloatArray, cfg: MatchConfig) -> NDArray[np.bool_]:
    E = np.einsum("ji,njk->nik", prior[:3, :3], T[:, :3, :3])
    c = np.clip((np.trace(E, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    rot = np.arccos(c)
    trans = np.linalg.norm(T[:, :3, 3] - prior[:3, 3], axis=1)
    return (rot <= np.deg2rad(cfg.prior_gate_rot_deg)) & (trans <= cfg.prior_gate_trans_m)


# ----------------------------------------------------------------------------------------------
# Evaluation and matching


def _threshold_factor(cfg: MatchConfig, r_i: FloatArray, r_j: FloatArray) -> FloatArray:
    if cfg.threshold == "fixed":
        return np.ones_like(r_i)
    return np.sqrt(((r_i / cfg.r0_m) ** 4 + (r_j / cfg.r0_m) ** 4) / 2.0)


def _pair_values(cfg: MatchConfig, d: FloatArray, eps: FloatArray, overlap: NDArray[np.bool_]) -> FloatArray:
    inside = d < eps
    if cfg.search == "overlap":
        inside &= overlap
    if cfg.evaluation == "fixed":
        return inside.astype(float)
    return np.where(inside, 1.0 - (d / eps) ** 2, 0.0)


@dataclass(frozen=True)
class Matching:
    """The best hypothesis and its one-to-one matching.

    ``T_a_b`` (4, 4) from the refined best hypothesis (weighted Umeyama on the
    matches); ``matches`` (M, 2) pairs ``(i in A, j in B)``; ``score`` its
    evaluation; ``n_hypotheses`` scored.
    """

    T_a_b: FloatArray
    matches: IntArray
    score: float
    n_hypotheses: int


def _match_under(
    T: FloatArray, a: _MapData, b: _MapData, cfg: MatchConfig, cap_m: float
) -> tuple[IntArray, FloatArray]:
    h, i, j, d, o = _mutual_pairs(T[None], a, b, cap_m)
    eps = cfg.eps0_m * _threshold_factor(cfg, a.ranges[i], b.ranges[j])
    val = _pair_values(cfg, d, eps, o)
    keep = val > 0 if cfg.evaluation == "gradual" else val > 0.5
    return np.column_stack([i[keep], j[keep]]).astype(np.int64), val[keep]


def _refine(
    T: FloatArray, a: _MapData, b: _MapData, cfg: MatchConfig, cap_m: float, planar: bool, iterations: int = 4
) -> tuple[FloatArray, IntArray, float]:
    matches, val = _match_under(T, a, b, cfg, cap_m)
    best = (T, matches, float(val.sum()))
    dim = 2 if planar else 3
    for _ in range(iterations):
        if len(matches) < dim + 1:
            break
        R = T[:3, :3]
        C = a.cov[matches[:, 0]] + np.einsum("ij,njk,lk->nil", R, b.cov[matches[:, 1]], R)
        w = 1.0 / np.trace(C[:, :dim, :dim], axis1=1, axis2=2)
        try:
            al = umeyama(a.m.points[matches[:, 0], :dim], b.m.points[matches[:, 1], :dim], weights=w)
        except DegenerateError:
            break
        T_new = al.T_a_b
        m_new, v_new = _match_under(T_new, a, b, cfg, cap_m)
        if float(v_new.sum()) < best[2] - 1e-12:
            break
        best = (T_new, m_new, float(v_new.sum()))
        if np.array_equal(m_new, matches):
            T = T_new
            break
        T, matches = T_new, m_new
    return best


def select_matching(
    hyps: HypothesisSet,
    map_a: LocalMap,
    map_b: LocalMap,
    cfg: MatchConfig,
    *,
    cap_m: float = 6.0,
    _prepared: tuple[_MapData, _MapData] | None = None,
) -> Matching:
    """Score every hypothesis with ``cfg``'s evaluation and threshold, refine the best few, return the matching."""
    cfg = cfg.validate()
    a, b = _prepared or (_prep(map_a, hyps.planar), _prep(map_b, hyps.planar))
    H = len(hyps.T)
    if H == 0:
        raise DegenerateError("the transform T_a_b", "no hypothesis: no congruent sets of points in the two maps")
    eps = cfg.eps0_m * _threshold_factor(cfg, a.ranges[hyps.pair_i], b.ranges[hyps.pair_j])
    val = _pair_values(cfg, hyps.pair_d, eps, hyps.pair_overlap)
    scores = np.bincount(hyps.pair_h, weights=val, minlength=H)
    order = np.argsort(-scores, kind="stable")[: cfg.refine_top]
    order = order[scores[order] > 0]
    if len(order) == 0:
        raise DegenerateError(
            "the transform T_a_b", "no hypothesis has a common point within the threshold in the overlapping view field"
        )
    best: tuple[FloatArray, IntArray, float] | None = None
    best_key: tuple[int, float] | None = None
    for h in order:
        r = _refine(hyps.T[h], a, b, cfg, cap_m, hyps.planar)
        if cfg.final == "gate":
            # the gate decides among the refined candidates: most pairs consistent with the covariances wins
            Tg, mg = _gate_matching(r[0], r[1][np.argsort(r[1][:, 0])], a, b, cfg, hyps.planar)
            key = (len(mg), r[2])
            if best_key is None or key > best_key:
                best_key, best = key, (Tg, mg, r[2])
        elif best is None or r[2] > best[2] + 1e-9:
            best = r
    assert best is not None
    T, matches, score = best
    return Matching(T, matches[np.argsort(matches[:, 0])], score, H)


def _gls_refine(
    T: FloatArray, pa: FloatArray, pb: FloatArray, Ca: FloatArray, Cb: FloatArray, planar: bool, iterations: int = 3
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Gauss-Newton on ``sum r^T (C_a + R C_b R^T)^-1 r`` with ``r = a - (R b + t)`` (landmarks eliminated).

    Left perturbation ``R <- Exp(w) R``, ``t <- t + dt``. Returns the refined
    ``T`` (4, 4), the covariance of ``(w, dt)`` (6x6; planar: ``(theta, tx, ty)`` 3x3)
    and the Jacobians (M, d, p) of the predicted points, for gating.
    """
    dim = 2 if planar else 3
    npar = 3 if planar else 6
    for _ in range(iterations + 1):
        R, t = T[:3, :3], T[:3, 3]
        Rb = pb @ R.T
        r = (pa - Rb - t)[:, :dim]
        C = (Ca + np.einsum("ij,njk,lk->nil", R, Cb, R))[:, :dim, :dim]
        W = np.linalg.inv(C)
        J = np.zeros((len(pa), dim, npar))
        if planar:
            J[:, 0, 0], J[:, 1, 0] = -Rb[:, 1], Rb[:, 0]
            J[:, :, 1:] = np.eye(2)
        else:
            x, y, z = Rb[:, 0], Rb[:, 1], Rb[:, 2]
            J[:, 0, 1], J[:, 0, 2] = z, -y
            J[:, 1, 0], J[:, 1, 2] = -z, x
            J[:, 2, 0], J[:, 2, 1] = y, -x
            J[:, :, 3:] = np.eye(3)
        A = np.einsum("nki,nkl,nlj->ij", J, W, J)
        g = np.einsum("nki,nkl,nl->i", J, W, r)
        try:
            cov = np.linalg.inv(A)
        except np.linalg.LinAlgError:
            raise DegenerateError("the transform T_a_b", "the matched points do not constrain it") from None
        if _ == iterations:
            break
        dlt = cov @ g
        if planar:
            c, s_ = np.cos(dlt[0]), np.sin(dlt[0])
            Rz = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1.0]])
            T = transform_from_rt(Rz @ R, t + np.array([dlt[1], dlt[2], 0.0]))
        else:
            w = dlt[:3]
            th = float(np.linalg.norm(w))
            K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
            E = np.eye(3) if th < 1e-15 else np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K
            T = transform_from_rt(E @ R, t + dlt[3:])
    return T, cov, J


def _gated_pairs(
    T: FloatArray, cov_T: FloatArray | None, a: _MapData, b: _MapData, cfg: MatchConfig, planar: bool
) -> IntArray:
    """One-to-one pairs whose Mahalanobis distance (points and ``T``'s uncertainty) passes the chi-square gate.

    Each B point's four nearest A points are candidates; pairs are taken
    greedily by increasing Mahalanobis distance.
    """
    from scipy.stats import chi2

    dim = 2 if planar else 3
    gate = float(chi2.ppf(cfg.gate_probability, dim))
    sig = np.sqrt(max(_lambda_max(a.cov).max(), _lambda_max(b.cov).max()))
    if cov_T is not None:
        sig += float(np.sqrt(np.trace(cov_T))) * (1.0 + float(max(a.m.range_m[1], b.m.range_m[1])))
    cap = float(2.0 * np.sqrt(gate) * sig)
    qb = _apply(T, b.m.points)
    dist, idx = a.tree.query(qb, k=min(4, a.m.n_points), distance_upper_bound=cap)
    dist, idx = dist.reshape(len(qb), -1), idx.reshape(len(qb), -1)
    jj, kk = np.nonzero(idx < a.m.n_points)
    i, j = idx[jj, kk].astype(np.int64), jj.astype(np.int64)
    if cfg.search == "overlap":
        pa_b = (a.m.points[i] - T[:3, 3]) @ T[:3, :3]
        o = _in_any_field(pa_b, b.m, a.margin[i]) & _in_any_field(qb[j], a.m, b.margin[j])
        i, j = i[o], j[o]
    R = T[:3, :3]
    C = (a.cov[i] + np.einsum("ij,njk,lk->nil", R, b.cov[j], R))[:, :dim, :dim]
    if cov_T is not None:
        _, _, J = _gls_refine(T, a.m.points[i], b.m.points[j], a.cov[i], b.cov[j], planar, iterations=0)
        C = C + np.einsum("nip,pq,njq->nij", J, cov_T, J)
    r = (a.m.points[i] - qb[j])[:, :dim]
    m2 = np.einsum("ni,ni->n", r, np.linalg.solve(C, r[..., None])[..., 0])
    # one-to-one: greedy by increasing Mahalanobis distance
    order = np.argsort(m2, kind="stable")
    used_a: set[int] = set()
    used_b: set[int] = set()
    out = []
    for n in order:
        if m2[n] > gate:
            break
        if int(i[n]) in used_a or int(j[n]) in used_b:
            continue
        used_a.add(int(i[n]))
        used_b.add(int(j[n]))
        out.append((int(i[n]), int(j[n])))
    res = np.array(out, dtype=np.int64).reshape(-1, 2)
    return res[np.argsort(res[:, 0])] if len(res) else res


def _gate_matching(
    T: FloatArray, matches: IntArray, a: _MapData, b: _MapData, cfg: MatchConfig, planar: bool
) -> tuple[FloatArray, IntArray]:
    """Final matching by a chi-square gate on the Mahalanobis distance, refitting ``T`` (GLS) until stable."""
    dim = 2 if planar else 3
    if len(matches) >= dim + 1:
        # gate first at the hypothesis itself (wrong pairs must not pull T), then refine on the gated pairs
        i, j = matches[:, 0], matches[:, 1]
        _, cov_T, _J = _gls_refine(T, a.m.points[i], b.m.points[j], a.cov[i], b.cov[j], planar, iterations=0)
        matches = _gated_pairs(T, cov_T, a, b, cfg, planar)
    for _ in range(4):
        if len(matches) < dim + 1:
            break
        i, j = matches[:, 0], matches[:, 1]
        T, cov_T, _J = _gls_refine(T, a.m.points[i], b.m.points[j], a.cov[i], b.cov[j], planar)
        m_new = _gated_pairs(T, cov_T, a, b, cfg, planar)
        if np.array_equal(m_new, matches):
            break
        matches = m_new
    return T, matches


def match_maps(
    map_a: LocalMap, map_b: LocalMap, cfg: MatchConfig | None = None, *, prior_T_a_b: ArrayLike | None = None
) -> Matching:
    """Find the common points of two maps: hypotheses (:func:`generate_hypotheses`) then evaluation."""
    cfg = (cfg or MatchConfig()).validate()
    cap = _cap_for(cfg, map_a, map_b)
    hyps = generate_hypotheses(map_a, map_b, cfg, prior_T_a_b=prior_T_a_b, cap_m=cap)
    return select_matching(hyps, map_a, map_b, cfg, cap_m=cap)


def _cap_for(cfg: MatchConfig, map_a: LocalMap, map_b: LocalMap) -> float:
    if cfg.threshold == "fixed":
        return float(cfg.eps0_m)
    rmax = max(float(map_a.range_m[1]), float(map_b.range_m[1]))
    return float(cfg.eps0_m * (rmax / cfg.r0_m) ** 2)


# ----------------------------------------------------------------------------------------------
# Factor graph


@dataclass(frozen=True)
class TransformEstimate:
    """Factor-graph estimate of ``T_a_b`` and of the common points (landmarks, in A's frame).

    ``covariance`` is the marginal of ``T_a_b`` in gtsam's tangent space
    (Pose3: rotation rad then translation m, 6x6; Pose2: x, y m then theta rad, 3x3);
    ``sigma_rot_deg`` / ``sigma_trans_m`` are the 1-sigma of its largest rotation /
    translation axis. ``landmarks`` (M, 3), ``landmark_covariances`` (M, 3, 3).
    """

    T_a_b: FloatArray
    covariance: FloatArray
    sigma_rot_deg: float
    sigma_trans_m: float
    landmarks: FloatArray
    landmark_covariances: FloatArray
    solve: SolveResult
    planar: bool
    robust: str


def _noise(C: FloatArray, robust: str, k: float) -> Any:
    return robust_noise(gtsam.noiseModel.Gaussian.Covariance(np.ascontiguousarray(C)), robust, k)


def _pose_point_error(meas: FloatArray, planar: bool, this: Any, values: Any, H: Any) -> FloatArray:
    """Residual ``T_a_b^{-1} L - b`` of a map-B point (gtsam ``transformTo`` with its Jacobians)."""
    k0, k1 = this.keys()[0], this.keys()[1]
    if planar:
        pose, pt = values.atPose2(k0), values.atPoint2(k1)
        H1, H2 = np.zeros((2, 3), order="F"), np.zeros((2, 2), order="F")
    else:
        pose, pt = values.atPose3(k0), values.atPoint3(k1)
        H1, H2 = np.zeros((3, 6), order="F"), np.zeros((3, 3), order="F")
    e = pose.transformTo(pt, H1, H2) - meas
    if H is not None:
        H[0] = H1
        H[1] = H2
    return e


def _build_graph(
    map_a: LocalMap,
    map_b: LocalMap,
    matches: IntArray,
    planar: bool,
    robust: str,
    k: float,
    Ca: FloatArray,
    Cb: FloatArray,
) -> Any:
    X = gtsam.symbol_shorthand.X(0)
    L = gtsam.symbol_shorthand.L
    dim = 2 if planar else 3
    graph = gtsam.NonlinearFactorGraph()
    for n, (i, j) in enumerate(matches):
        pa = map_a.points[i, :dim].copy()
        pb = map_b.points[j, :dim].copy()
        if planar:
            graph.add(gtsam.PriorFactorPoint2(L(n), pa, _noise(Ca[i, :2, :2], robust, k)))
        else:
            graph.add(gtsam.PriorFactorPoint3(L(n), pa, _noise(Ca[i], robust, k)))
        graph.add(
            gtsam.CustomFactor(_noise(Cb[j, :dim, :dim], robust, k), [X, L(n)], partial(_pose_point_error, pb, planar))
        )
    return graph


def estimate_transform(
    map_a: LocalMap,
    map_b: LocalMap,
    matches: ArrayLike,
    T_init: ArrayLike,
    *,
    robust: str = "huber",
    robust_k: float = 3.0,
    planar: bool | None = None,
    method: str = "lm",
) -> TransformEstimate:
    """Least-squares ``T_a_b`` and landmarks from matched points, as a factor graph.

    For each match ``(i, j)`` a landmark ``L`` in A's frame has the factors
    ``a_i - L ~ N(0, C_a_i)`` and ``T_a_b^{-1} L - b_j ~ N(0, C_b_j)`` with the
    maps' full stereo covariances, each wrapped in a robust kernel (Huber or
    Cauchy with threshold ``robust_k`` on the whitened residual norm).

    Raises
    ------
    DegenerateError
        Fewer than 3 (planar: 2) matches, or collinear common points.
    """
    M = np.asarray(matches, dtype=np.int64).reshape(-1, 2)
    planar = bool(map_a.planar and map_b.planar) if planar is None else planar
    if robust not in ROBUST_KERNELS:
        raise InputError(f"expected one of {ROBUST_KERNELS}, got {robust!r}", field="robust")
    dim = 2 if planar else 3
    if len(M) < dim + (0 if planar else 0) or len(M) < 2:
        raise DegenerateError("the transform T_a_b", f"too few common points ({len(M)}; at least {dim} needed)")
    _check_not_collinear(map_a.points[M[:, 0], :dim])
    T0 = as_transform(T_init, field="T_init")
    Ca, Cb = map_a.covariances(), map_b.covariances()
    graph = _build_graph(map_a, map_b, M, planar, robust, robust_k, Ca, Cb)
    X = gtsam.symbol_shorthand.X(0)
    L = gtsam.symbol_shorthand.L
    init = gtsam.Values()
    if planar:
        init.insert(X, gtsam.Pose2(float(T0[0, 3]), float(T0[1, 3]), float(np.arctan2(T0[1, 0], T0[0, 0]))))
    else:
        init.insert(X, gtsam.Pose3(T0))
    for n, (i, _j) in enumerate(M):
        if planar:
            init.insert(L(n), map_a.points[i, :2].copy())
        else:
            init.insert(L(n), map_a.points[i].copy())
    res = optimize(graph, init, method=method)
    marg = gtsam.Marginals(graph, res.values)
    cov = np.asarray(marg.marginalCovariance(X))
    if planar:
        p = res.values.atPose2(X)
        T = transform_from_rt(
            np.array(
                [[np.cos(p.theta()), -np.sin(p.theta()), 0], [np.sin(p.theta()), np.cos(p.theta()), 0], [0, 0, 1.0]]
            ),
            [p.x(), p.y(), 0.0],
        )
        s_rot = float(np.rad2deg(np.sqrt(cov[2, 2])))
        s_tr = float(np.sqrt(_lambda_max(cov[:2, :2])))
        lms = np.array([np.append(res.values.atPoint2(L(n)), 0.0) for n in range(len(M))])
        lcov = np.zeros((len(M), 3, 3))
        for n in range(len(M)):
            lcov[n, :2, :2] = marg.marginalCovariance(L(n))
    else:
        T = np.asarray(res.values.atPose3(X).matrix())
        s_rot = float(np.rad2deg(np.sqrt(_lambda_max(cov[:3, :3]))))
        s_tr = float(np.sqrt(_lambda_max(cov[3:, 3:])))
        lms = np.array([res.values.atPoint3(L(n)) for n in range(len(M))])
        lcov = np.array([marg.marginalCovariance(L(n)) for n in range(len(M))])
    return TransformEstimate(T, cov, s_rot, s_tr, lms, lcov, res, planar, robust)


def _check_not_collinear(P: FloatArray) -> None:
    c = P - P.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    if len(s) < 2 or s[1] <= 1e-6 * max(s[0], 1e-12) or s[1] < 1e-6:
        raise DegenerateError("the rotation of T_a_b", "the common points are collinear (or coincide)")


def cross_check_casadi(
    map_a: LocalMap,
    map_b: LocalMap,
    matches: ArrayLike,
    est: TransformEstimate,
    T_init: ArrayLike,
    *,
    robust_k: float = 3.0,
) -> dict[str, float]:
    """Re-solve the factor graph's objective with CasADi/IPOPT from ``T_init`` and compare with ``est``.

    Objective: ``sum rho(||W_a (a_i - L)||) + rho(||W_b (T^{-1} L - b_j)||)``
    with ``W = chol(C)^{-1}`` and gtsam's Huber / Cauchy ``rho`` (or
    ``e^2 / 2``). Poses are perturbed as gtsam retracts them
    (:func:`estimation.casadi_lie.perturbed_pose`; ``(x, y, theta)`` for Pose2).

    Returns ``rot_diff_deg``, ``trans_diff_m`` (CasADi vs gtsam), ``landmark_diff_m``,
    ``cost_casadi``, ``cost_gtsam`` (gtsam's ``graph.error`` at its optimum).
    """
    import casadi as ca

    from calgraph.estimation.casadi_lie import minimize, perturbed_pose
    from calgraph.estimation.robust import casadi_cost

    M = np.asarray(matches, dtype=np.int64).reshape(-1, 2)
    planar = est.planar
    dim = 2 if planar else 3
    T0 = as_transform(T_init, field="T_init")
    Ca, Cb = map_a.covariances(), map_b.covariances()
    npose = 3 if planar else 6
    n = npose + dim * len(M)
    x = ca.MX.sym("x", n)
    if planar:
        th = float(np.arctan2(T0[1, 0], T0[0, 0])) + x[2]
        R = ca.vertcat(ca.horzcat(ca.cos(th), -ca.sin(th)), ca.horzcat(ca.sin(th), ca.cos(th)))
        t = ca.vertcat(T0[0, 3] + x[0], T0[1, 3] + x[1])
    else:
        R, t = perturbed_pose(T0, x[0:6])

    f = 0
    for m, (i, j) in enumerate(M):
        L0 = map_a.points[i, :dim]
        Lm = ca.DM(L0) + x[npose + dim * m : npose + dim * (m + 1)]
        Wa = np.linalg.inv(np.linalg.cholesky(Ca[i, :dim, :dim]))
        Wb = np.linalg.inv(np.linalg.cholesky(Cb[j, :dim, :dim]))
        ra = ca.DM(Wa) @ (ca.DM(map_a.points[i, :dim]) - Lm)
        rb = ca.DM(Wb) @ (R.T @ (Lm - t) - ca.DM(map_b.points[j, :dim]))
        f += casadi_cost(ca.dot(ra, ra), est.robust, robust_k) + casadi_cost(ca.dot(rb, rb), est.robust, robust_k)
    sol = minimize(x, f, name="the map-merge cost", max_iterations=500, tolerance=1e-12)
    xs = sol.x
    if planar:
        thv = float(np.arctan2(T0[1, 0], T0[0, 0])) + xs[2]
        Tc = transform_from_rt(
            np.array([[np.cos(thv), -np.sin(thv), 0], [np.sin(thv), np.cos(thv), 0], [0, 0, 1.0]]),
            [T0[0, 3] + xs[0], T0[1, 3] + xs[1], 0.0],
        )
    else:
        Rv, tv = perturbed_pose(T0, ca.DM(xs[:6]))
        Tc = transform_from_rt(np.asarray(ca.evalf(Rv)), np.asarray(ca.evalf(tv)).reshape(3))
    L = np.array([map_a.points[i, :dim] + xs[npose + dim * m : npose + dim * (m + 1)] for m, (i, _j) in enumerate(M)])
    rot, tr = pose_error(Tc, est.T_a_b)
    return {
        "rot_diff_deg": float(np.rad2deg(rot)),
        "trans_diff_m": tr,
        "landmark_diff_m": float(np.abs(L - est.landmarks[:, :dim]).max()),
        "cost_casadi": sol.cost,
        "cost_gtsam": float(est.solve.final_error),
    }


# ----------------------------------------------------------------------------------------------
# Merged map


@dataclass(frozen=True)
class MergedMap:
    """Every point of both maps in A's frame.

    ``points`` (P, 3) m, ``covariances`` (P, 3, 3) m^2, ``from_a`` / ``from_b``
    (P,) index of the source point in map A / B or -1 (a common point has both).
    """

    points: FloatArray
    covariances: FloatArray
    from_a: IntArray
    from_b: IntArray

    @property
    def n_common(self) -> int:
        return int(np.count_nonzero((self.from_a >= 0) & (self.from_b >= 0)))


def fuse_maps(map_a: LocalMap, map_b: LocalMap, T_a_b: ArrayLike, matches: ArrayLike) -> MergedMap:
    """Merge two maps into A's frame, fusing common points by information weighting.

    A common point ``(i, j)`` becomes ``C (C_a^-1 a_i + C_b'^-1 b_j')`` with
    ``C = (C_a^-1 + C_b'^-1)^-1``, where ``b_j' = T_a_b b_j`` and
    ``C_b' = R C_b R^T`` (the uncertainty of ``T_a_b`` itself is left out). Every
    other point is kept as it is (B's moved into A's frame).
    """
    T = as_transform(T_a_b, field="T_a_b")
    M = np.asarray(matches, dtype=np.int64).reshape(-1, 2)
    R = T[:3, :3]
    Ca = map_a.covariances()
    Cb = np.einsum("ij,njk,lk->nil", R, map_b.covariances(), R)
    pb = _apply(T, map_b.points)
    pts_out, cov_out, fa, fb = [], [], [], []
    matched_b = set(M[:, 1].tolist())
    partner = {int(i): int(j) for i, j in M}
    for i in range(map_a.n_points):
        if i in partner:
            j = partner[i]
            if map_a.planar and map_b.planar:
                Ia = np.linalg.inv(Ca[i, :2, :2])
                Ib = np.linalg.inv(Cb[j, :2, :2])
                C2 = np.linalg.inv(Ia + Ib)
                p = np.append(C2 @ (Ia @ map_a.points[i, :2] + Ib @ pb[j, :2]), 0.0)
                C = np.zeros((3, 3))
                C[:2, :2] = C2
                C[2, 2] = min(Ca[i, 2, 2], Cb[j, 2, 2])
            else:
                Ia, Ib = np.linalg.inv(Ca[i]), np.linalg.inv(Cb[j])
                C = np.linalg.inv(Ia + Ib)
                p = C @ (Ia @ map_a.points[i] + Ib @ pb[j])
            pts_out.append(p)
            cov_out.append(0.5 * (C + C.T))
            fa.append(i)
            fb.append(j)
        else:
            pts_out.append(map_a.points[i])
            cov_out.append(Ca[i])
            fa.append(i)
            fb.append(-1)
    for j in range(map_b.n_points):
        if j not in matched_b:
            pts_out.append(pb[j])
            cov_out.append(Cb[j])
            fa.append(-1)
            fb.append(j)
    return MergedMap(
        np.array(pts_out).reshape(-1, 3),
        np.array(cov_out).reshape(-1, 3, 3),
        np.array(fa, dtype=np.int64),
        np.array(fb, dtype=np.int64),
    )


# ----------------------------------------------------------------------------------------------
# The whole pipeline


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
    robust: str = "huber",
    robust_k: float = 3.0,
) -> MergeResult:
    """Merge two adjacent local maps: find the common points, estimate ``T_a_b``, fuse.

    Parameters
    ----------
    map_a, map_b
        :class:`datasets.localmap.LocalMap` (each in its own frame; build them
        with :func:`datasets.localmap.observe_points` from world points and view points).
    cfg
        :class:`MatchConfig` (evaluation, threshold, eps0, search, ...).
    prior_T_a_b
        Optional rough prior (4, 4) mapping B's frame to A's (odometry).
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


# ----------------------------------------------------------------------------------------------
# Freedom of threshold


@dataclass(frozen=True)
class SweepResult:
    """Outcome of a threshold sweep: the grid (m), which thresholds gave the true matching, the range and freedom.

    ``threshold_range_m`` is ``[lo, hi]`` of the longest run of consecutive
    successes on the grid (None if none); ``freedom = hi / lo`` (0 if none).
    """

    eps_grid_m: FloatArray
    success: NDArray[np.bool_]
    threshold_range_m: tuple[float, float] | None
    freedom: float


def freedom_from_success(eps_grid: ArrayLike, success: ArrayLike) -> tuple[tuple[float, float] | None, float]:
    """The longest run of consecutive successes on a sorted grid: ``([lo, hi], hi / lo)``, or ``(None, 0)``."""
    g = np.asarray(eps_grid, dtype=float)
    s = np.asarray(success, dtype=bool)
    best: tuple[int, int] | None = None
    start = None
    for k in range(len(s) + 1):
        if k < len(s) and s[k]:
            start = k if start is None else start
        elif start is not None:
            if best is None or (k - 1 - start) > (best[1] - best[0]):
                best = (start, k - 1)
            start = None
    if best is None:
        return None, 0.0
    lo, hi = float(g[best[0]]), float(g[best[1]])
    return (lo, hi), hi / lo


def is_true_matching(matches: ArrayLike, truth: ArrayLike) -> bool:
    """Both match lists hold the same set of ``(i, j)`` pairs."""
    a = {tuple(r) for r in np.asarray(matches, dtype=np.int64).reshape(-1, 2).tolist()}
    b = {tuple(r) for r in np.asarray(truth, dtype=np.int64).reshape(-1, 2).tolist()}
    return a == b


def threshold_sweep(
    map_a: LocalMap,
    map_b: LocalMap,
    true_matches: ArrayLike,
    cfg: MatchConfig | None = None,
    *,
    eps_grid_m: ArrayLike | None = None,
    prior_T_a_b: ArrayLike | None = None,
    hypotheses: HypothesisSet | None = None,
) -> SweepResult:
    """Sweep ``eps0`` over a log grid; report where the search still returns exactly ``true_matches``.

    The hypotheses (and their mutual-nearest pairs) do not depend on the
    threshold, so they are generated once (or passed in, to share them between
    configurations) and only the evaluation and refinement run per threshold.
    """
    cfg = (cfg or MatchConfig()).validate()
    grid = np.geomspace(0.01, 3.0, 33) if eps_grid_m is None else np.sort(np.asarray(eps_grid_m, dtype=float))
    cap = _cap_for(replace(cfg, eps0_m=float(grid[-1])), map_a, map_b)
    hyps = hypotheses or generate_hypotheses(map_a, map_b, cfg, prior_T_a_b=prior_T_a_b, cap_m=cap)
    prepared = (_prep(map_a, hyps.planar), _prep(map_b, hyps.planar))
    ok = np.zeros(len(grid), dtype=bool)
    for k, eps in enumerate(grid):
        c = replace(cfg, eps0_m=float(eps))
        try:
            m = select_matching(hyps, map_a, map_b, c, cap_m=cap, _prepared=prepared)
        except DegenerateError:
            continue
        ok[k] = is_true_matching(m.matches, true_matches)
    rng_, fr = freedom_from_success(grid, ok)
    return SweepResult(grid, ok, rng_, fr)
