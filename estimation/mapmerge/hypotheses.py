"""Transform hypotheses from minimal sets (triplets; pairs for planar maps) pruned by distance invariants.

Each hypothesis keeps its mutual-nearest pairs (independent of the threshold, so the
freedom sweep reuses them); :func:`kabsch_batch` fits the many minimal sets at once.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from calgraph.estimation.errors import DegenerateError
from calgraph.estimation.geometry import as_transform
from calgraph.estimation.mapmerge.config import FloatArray, IntArray, MatchConfig
from calgraph.estimation.mapmerge.localmap import LocalMap, in_view_field
from calgraph.estimation.mapmerge.overlap import _apply, _lambda_max, _margins

__all__ = ["HypothesisSet", "generate_hypotheses", "kabsch_batch"]


def kabsch_batch(A: FloatArray, B: FloatArray) -> FloatArray:
    """Rigid transforms (H, 4, 4) taking minimal sets ``B`` (H, k, d) onto ``A`` (H, k, d), unweighted.

    The batched form of :func:`calgraph.estimation.geometry.umeyama` for the many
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
        T = kabsch_batch(PA[HA], map_b.points[:, : b.dim][HB])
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
