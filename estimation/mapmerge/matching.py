"""Evaluation of the hypotheses (fixed / gradual, fixed / variable threshold) and the final matching.

The best hypotheses are refined (match, weighted Umeyama, repeat); the final matching is either the
pairs within the threshold or a chi-square gate on the Mahalanobis distance after a GLS refit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import DegenerateError
from calgraph.estimation.geometry import transform_from_rt, umeyama
from calgraph.estimation.mapmerge.config import FloatArray, IntArray, MatchConfig
from calgraph.estimation.mapmerge.hypotheses import (
    HypothesisSet,
    _in_any_field,
    _MapData,
    _mutual_pairs,
    _prep,
    generate_hypotheses,
)
from calgraph.estimation.mapmerge.localmap import LocalMap
from calgraph.estimation.mapmerge.overlap import _apply, _lambda_max

__all__ = ["Matching", "select_matching", "match_maps", "threshold_cap", "matching_from_transform"]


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
    cap = threshold_cap(cfg, map_a, map_b)
    hyps = generate_hypotheses(map_a, map_b, cfg, prior_T_a_b=prior_T_a_b, cap_m=cap)
    return select_matching(hyps, map_a, map_b, cfg, cap_m=cap)


def threshold_cap(cfg: MatchConfig, map_a: LocalMap, map_b: LocalMap) -> float:
    """The largest pair distance (m) any point pair of the two maps can be accepted at under ``cfg``'s threshold.

    ``eps0`` for the fixed threshold; for the variable one the threshold at the larger far
    range, ``eps0 (r_max / r0)^2``. Pairs farther apart never count, so hypotheses keep only
    pairs within it (``cap_m`` of :func:`generate_hypotheses`).
    """
    if cfg.threshold == "fixed":
        return float(cfg.eps0_m)
    rmax = max(float(map_a.range_m[1]), float(map_b.range_m[1]))
    return float(cfg.eps0_m * (rmax / cfg.r0_m) ** 2)


def matching_from_transform(
    map_a: LocalMap,
    map_b: LocalMap,
    T_a_b: FloatArray,
    cfg: MatchConfig | None = None,
    *,
    cap_m: float,
    planar: bool = False,
) -> tuple[FloatArray, IntArray]:
    """The final matching of ``cfg`` under one given hypothesis ``T_a_b`` (e.g. from another search).

    Pairs within the threshold under ``T_a_b`` (mutual nearest within ``cap_m``, m), then the
    chi-square gate on the Mahalanobis distance with the GLS refit of ``T_a_b`` until stable.

    Returns
    -------
    (T_a_b, matches): the refitted transform (4, 4) mapping B's frame to A's, and (M, 2) index
    pairs ``(i in A, j in B)``.
    """
    cfg = cfg or MatchConfig()
    a, b = _prep(map_a, planar), _prep(map_b, planar)
    m, _v = _match_under(T_a_b, a, b, cfg, cap_m)
    return _gate_matching(T_a_b, m, a, b, cfg, planar)
