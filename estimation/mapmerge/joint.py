"""Joint-compatibility association of two maps: hypotheses, JCBB around the prior, and the joint acceptance test.

The transform is linearised at a point ``T`` with the *left* perturbation ``x``: ``R <- Exp(w) R``,
``t <- t + dt``. Three modes: ``"6dof"`` (``x = (w, dt)``, 6), ``"4dof"`` (levelled maps, rotation
about z only: ``x = (w_z, dt)``, 4) and ``"planar"`` (``x = (theta, dt_x, dt_y)``, 3). A pairing
``(i, j)`` predicts ``a_i = R b_j + t + J_ij x + noise(C_a_i + R C_b_j R^T)`` (``J_ij`` with the lever
arm ``R b_j``, as the perturbation rotates ``R`` only); a prior is
``x ~ N(e0, P)``. The *joint* Mahalanobis distance of a set of pairings (Neira & Tardos 2001),
``D^2 = r^T (C + J P J^T)^-1 r``, is computed in information form,
``D^2 = s - eta^T Lambda^-1 eta``, so that adding one pairing raises it by exactly the
innovation's ``nu^T S^-1 nu`` (:class:`JointState`).

- :func:`jcbb`: joint compatibility branch and bound (exact on small problems, node budget).
- :func:`associate`: the association used by :func:`~calgraph.estimation.mapmerge.pipeline.merge_maps`:
  JCBB around the prior when one is given; then seeds from pair-invariant votes grown into
  cliques of consistent pairings (:func:`_search_votes`); only if those find nothing acceptable,
  4-point minimal sets (3-point in 4-DOF and planar) drawn around spatially stratified anchors,
  ranked by the joint Mahalanobis distance of their pair-distance invariants *before* any Kabsch
  fit. Each hypothesis is extended by joint compatibility; the search stops early once one
  explains the overlap. The chosen one explains enough of its overlap (then the most pairings).
- :func:`joint_test`: the acceptance of a matching: the fit's chi-square, the consistency with the
  prior under the prior's and the estimate's covariances, and the share of the overlap explained.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree
from scipy.special import gammaincinv

from calgraph.estimation.errors import DegenerateError
from calgraph.estimation.geometry import so3_exp, so3_exp_batch, so3_log, transform_from_rt
from calgraph.estimation.mapmerge.config import FloatArray, IntArray, MatchConfig
from calgraph.estimation.mapmerge.localmap import LocalMap
from calgraph.estimation.mapmerge.overlap import _lambda_max, overlap_masks

__all__ = [
    "MODES",
    "JointState",
    "JointMatching",
    "JointTest",
    "associate",
    "jcbb",
    "joint_test",
    "prior_covariance_left",
]

MODES = ("6dof", "4dof", "planar")


def _npar(mode: str) -> int:
    return {"6dof": 6, "4dof": 4, "planar": 3}[mode]


def _dim(mode: str) -> int:
    return 2 if mode == "planar" else 3


def _jacobian(q: FloatArray, mode: str) -> FloatArray:
    """(n, dim, npar) derivative of the predicted point ``R b + t`` w.r.t. the left perturbation, given the
    rotated point ``q = R b`` (n, 3) (:func:`retract` rotates ``R`` only, so the lever arm excludes ``t``)."""
    n = len(q)
    x, y, z = q[:, 0], q[:, 1], q[:, 2]
    if mode == "planar":
        J = np.zeros((n, 2, 3))
        J[:, 0, 0], J[:, 1, 0] = -y, x
        J[:, :, 1:] = np.eye(2)
        return J
    if mode == "4dof":
        J = np.zeros((n, 3, 4))
        J[:, 0, 0], J[:, 1, 0] = -y, x
        J[:, :, 1:] = np.eye(3)
        return J
    J = np.zeros((n, 3, 6))
    J[:, 0, 1], J[:, 0, 2] = z, -y
    J[:, 1, 0], J[:, 1, 2] = -z, x
    J[:, 2, 0], J[:, 2, 1] = y, -x
    J[:, :, 3:] = np.eye(3)
    return J


def retract(T: FloatArray, x: FloatArray, mode: str) -> FloatArray:
    """``T`` moved by the left perturbation ``x`` (npar,)."""
    R, t = T[:3, :3], T[:3, 3]
    if mode == "6dof":
        w, dt = x[:3], x[3:]
    elif mode == "4dof":
        w, dt = np.array([0.0, 0.0, x[0]]), x[1:]
    else:
        w, dt = np.array([0.0, 0.0, x[0]]), np.array([x[1], x[2], 0.0])
    return transform_from_rt(so3_exp(w) @ R, t + dt)


def left_error(T_from: FloatArray, T_to: FloatArray, mode: str) -> FloatArray:
    """The left perturbation (npar,) taking ``T_from`` to ``T_to`` (rotation about z only in 4-DOF/planar)."""
    w = so3_log(T_to[:3, :3] @ T_from[:3, :3].T)
    dt = T_to[:3, 3] - T_from[:3, 3]
    if mode == "6dof":
        return np.concatenate([w, dt])
    if mode == "4dof":
        return np.concatenate([[w[2]], dt])
    return np.array([w[2], dt[0], dt[1]])


def prior_covariance_left(cov: FloatArray, T: FloatArray, mode: str) -> FloatArray:
    """A covariance in gtsam's tangent (Pose3 6x6 rotation then translation; Pose2 3x3 x, y, theta;
    right perturbation ``T Exp(xi)``) as the left perturbation of ``mode`` at ``T``."""
    R = T[:3, :3]
    C = np.asarray(cov, dtype=float)
    if C.shape == (3, 3):  # Pose2 (x, y, theta) -> (theta, dt_x, dt_y)
        G = np.zeros((3, 3))
        G[0, 2] = 1.0
        G[1:, :2] = R[:2, :2]
        Cl = G @ C @ G.T
        return Cl if mode == "planar" else _embed_planar(Cl, mode)
    G6 = np.zeros((6, 6))
    G6[:3, :3], G6[3:, 3:] = R, R
    C6 = G6 @ C @ G6.T
    if mode == "6dof":
        return C6
    if mode == "4dof":
        idx = [2, 3, 4, 5]
        return C6[np.ix_(idx, idx)]
    idx = [2, 3, 4]
    return C6[np.ix_(idx, idx)]


def _embed_planar(Cl: FloatArray, mode: str) -> FloatArray:
    big = 1e6  # unconstrained directions of a planar prior used in 3-D
    if mode == "4dof":
        out = np.diag([0.0, 0.0, 0.0, big])
        out[:3, :3] = Cl
        return out
    out = np.diag([big, big, 0.0, 0.0, 0.0, big])
    idx = [2, 3, 4]
    out[np.ix_(idx, idx)] = Cl
    return out


@dataclass
class _Maps:
    """The two maps' points, covariances (dim block) and kd-trees, in the mode's dimension."""

    a: LocalMap
    b: LocalMap
    Ca: FloatArray
    Cb: FloatArray
    mode: str
    tree_a: cKDTree
    sig_a: FloatArray
    sig_b: FloatArray

    @classmethod
    def make(cls, a: LocalMap, b: LocalMap, mode: str) -> _Maps:
        Ca, Cb = a.covariances(), b.covariances()
        d = _dim(mode)
        return cls(
            a,
            b,
            Ca,
            Cb,
            mode,
            cKDTree(a.points[:, :d]),
            np.sqrt(np.clip(_lambda_max(Ca[:, :d, :d]), 0, None)),
            np.sqrt(np.clip(_lambda_max(Cb[:, :d, :d]), 0, None)),
        )

    def pair_terms(self, T: FloatArray, i: IntArray, j: IntArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Residuals (n, dim), Jacobians (n, dim, npar) and covariances (n, dim, dim) of pairings at ``T``."""
        d = _dim(self.mode)
        R = T[:3, :3]
        q = self.b.points[j] @ R.T + T[:3, 3]
        r = (self.a.points[i] - q)[:, :d]
        C = (self.Ca[i] + np.einsum("ij,njk,lk->nil", R, self.Cb[j], R))[:, :d, :d]
        return r, _jacobian(q - T[:3, 3], self.mode), C


@dataclass
class JointState:
    """Information form of a set of pairings (and an optional prior) linearised at ``T``.

    ``Lam`` (p, p), ``eta`` (p,), ``s``: ``D^2 = s - eta^T Lam^-1 eta`` is the joint Mahalanobis
    distance; ``n`` pairings; ``dof`` of ``D^2`` (``dim n``, minus ``p`` without a prior).
    """

    T: FloatArray
    mode: str
    Lam: FloatArray
    eta: FloatArray
    s: float
    n: int
    has_prior: bool
    pairs: list[tuple[int, int]] = field(default_factory=list)

    @classmethod
    def empty(cls, T: FloatArray, mode: str, prior: tuple[FloatArray, FloatArray] | None = None) -> JointState:
        """A state at ``T``; ``prior = (T_prior, P)`` adds ``x ~ N(left_error(T, T_prior), P)``."""
        p = _npar(mode)
        if prior is None:
            return cls(T, mode, np.zeros((p, p)), np.zeros(p), 0.0, 0, False)
        e0 = left_error(T, prior[0], mode)
        Pi = np.linalg.inv(prior[1])
        return cls(T, mode, np.asarray(Pi, dtype=float), np.asarray(Pi @ e0, dtype=float), float(e0 @ Pi @ e0), 0, True)

    def copy(self) -> JointState:
        return JointState(
            self.T, self.mode, self.Lam.copy(), self.eta.copy(), self.s, self.n, self.has_prior, list(self.pairs)
        )

    def add(self, maps: _Maps, i: ArrayLike, j: ArrayLike) -> None:
        ii, jj = np.atleast_1d(np.asarray(i, dtype=np.int64)), np.atleast_1d(np.asarray(j, dtype=np.int64))
        r, J, C = maps.pair_terms(self.T, ii, jj)
        W = np.linalg.inv(C)
        self.Lam = self.Lam + np.einsum("nki,nkl,nlj->ij", J, W, J)
        self.eta = self.eta + np.einsum("nki,nkl,nl->i", J, W, r)
        self.s += float(np.einsum("ni,nij,nj->", r, W, r))
        self.n += len(ii)
        self.pairs += list(zip(ii.tolist(), jj.tolist(), strict=True))

    @property
    def dof(self) -> int:
        return _dim(self.mode) * self.n - (0 if self.has_prior else _npar(self.mode))

    def solvable(self) -> bool:
        return bool(np.linalg.cond(self.Lam) < 1e12) if self.n or self.has_prior else False

    def d2(self) -> float:
        return float(self.s - self.eta @ np.linalg.solve(self.Lam, self.eta))

    def estimate(self) -> tuple[FloatArray, FloatArray]:
        """The transform at the state's optimum (4, 4) and the covariance of ``x`` (p, p)."""
        cov = np.asarray(np.linalg.inv(self.Lam), dtype=float)
        return retract(self.T, cov @ self.eta, self.mode), cov

    def innovations(self, maps: _Maps, i: IntArray, j: IntArray) -> FloatArray:
        """Increase of ``D^2`` if each pairing (i[k], j[k]) alone were added (n,)."""
        cov = np.linalg.inv(self.Lam)
        xh = cov @ self.eta
        r, J, C = maps.pair_terms(self.T, i, j)
        nu = r - np.einsum("nij,j->ni", J, xh)
        S = C + np.einsum("nip,pq,njq->nij", J, cov, J)
        return np.einsum("ni,ni->n", nu, np.linalg.solve(S, nu[..., None])[..., 0])

    def relinearised(self, maps: _Maps, prior: tuple[FloatArray, FloatArray] | None) -> JointState:
        """The same pairings, linearised at the current optimum."""
        T, _ = self.estimate()
        st = JointState.empty(T, self.mode, prior)
        if self.pairs:
            P = np.asarray(self.pairs, dtype=np.int64)
            st.add(maps, P[:, 0], P[:, 1])
        return st


def _chi2_ppf(p: float, dof: int) -> float:
    """The chi-square quantile, ``scipy.stats.chi2.ppf(p, dof)`` bit for bit (its own formula), without
    importing scipy.stats (about 0.5 s, paid by every ``calgraph demo`` and ``calgraph mapmerge`` run)."""
    return float(2.0 * gammaincinv(0.5 * dof, p))


@lru_cache(maxsize=4096)
def _gate(dof: int, p: float) -> float:
    return _chi2_ppf(p, max(dof, 1)) if dof > 0 else 0.0


def _candidates(
    maps: _Maps, st: JointState, cfg: MatchConfig, obs: IntArray | None = None
) -> tuple[IntArray, IntArray]:
    """Pairings (i, j) individually compatible with the state (each B point's nearest few A points)."""
    T, cov = st.estimate()
    d = _dim(maps.mode)
    jj = np.arange(maps.b.n_points) if obs is None else obs
    q = maps.b.points[jj] @ T[:3, :3].T + T[:3, 3]
    J = _jacobian(q - T[:3, 3], maps.mode)
    spread = np.sqrt(np.clip(np.linalg.eigvalsh(np.einsum("nip,pq,njq->nij", J, cov, J))[:, -1], 0, None))
    g = np.sqrt(_gate(d, cfg.gate_probability))
    radius = g * (maps.sig_b[jj] + spread + float(np.max(maps.sig_a, initial=0.0)))
    k = min(6, maps.a.n_points)
    dist, idx = maps.tree_a.query(q[:, :d], k=k)
    dist, idx = dist.reshape(len(jj), -1), idx.reshape(len(jj), -1)
    ok = dist <= radius[:, None]
    rows, cols = np.nonzero(ok)
    i, j = idx[rows, cols].astype(np.int64), jj[rows].astype(np.int64)
    if len(i) == 0:
        return i, j
    m2 = st.innovations(maps, i, j)
    keep = m2 <= _gate(d, cfg.gate_probability)
    return i[keep], j[keep]


def _extend(maps: _Maps, st: JointState, cfg: MatchConfig, prior: tuple[FloatArray, FloatArray] | None) -> JointState:
    """Add pairings while the joint test holds: one at a time (smallest innovation first) while the
    transform is loosely known, then in one-to-one batches, relinearising between rounds."""
    d = _dim(maps.mode)
    p_joint = cfg.gate_probability
    for _round in range(8):
        if not st.solvable():
            return st
        used_a = {i for i, _ in st.pairs}
        used_b = {j for _, j in st.pairs}
        free_b = np.array([j for j in range(maps.b.n_points) if j not in used_b], dtype=np.int64)
        i, j = _candidates(maps, st, cfg, free_b)
        sel = np.array([ii not in used_a for ii in i.tolist()], dtype=bool)
        i, j = i[sel], j[sel]
        if len(i) == 0:
            break
        m2 = st.innovations(maps, i, j)
        order = np.argsort(m2, kind="stable")
        added = 0
        single = st.n < 6
        ua, ub = set(used_a), set(used_b)
        new_i: list[int] = []
        new_j: list[int] = []
        total = st.d2()
        for k in order:
            a_, b_ = int(i[k]), int(j[k])
            if a_ in ua or b_ in ub:
                continue
            if total + m2[k] > _gate(st.dof + d * (len(new_i) + 1), p_joint):
                continue
            ua.add(a_)
            ub.add(b_)
            new_i.append(a_)
            new_j.append(b_)
            total += float(m2[k])
            added += 1
            if single:
                break
        if not added:
            break
        trial = st.copy()
        trial.add(maps, new_i, new_j)
        trial = trial.relinearised(maps, prior)
        if trial.d2() > _gate(trial.dof, p_joint):
            if len(new_i) == 1:
                break
            # a batch that breaks joint compatibility: fall back to the single best pairing
            trial = st.copy()
            trial.add(maps, new_i[:1], new_j[:1])
            trial = trial.relinearised(maps, prior)
            if trial.d2() > _gate(trial.dof, p_joint):
                break
        st = trial
    return st


@dataclass
class _Best:
    n: int = 0
    d2: float = np.inf
    pairs: list[tuple[int, int]] = field(default_factory=list)


def _reassign(maps: _Maps, st: JointState, cfg: MatchConfig, prior: tuple[FloatArray, FloatArray] | None) -> JointState:
    """Redo the one-to-one assignment under the state's final transform (smallest Mahalanobis distance first,
    each pair gated with its points' and the transform's covariance), until it no longer changes: an early
    greedy choice between two close candidates is undone once the transform is known well."""
    d = _dim(maps.mode)
    gate = _gate(d, cfg.gate_probability)
    for _ in range(3):
        if not st.solvable() or st.n < 2:
            return st
        T, cov = st.estimate()
        base = JointState(T, st.mode, np.asarray(np.linalg.inv(cov), dtype=float), np.zeros(len(cov)), 0.0, st.n, True)
        i, j = _candidates(maps, base, cfg)
        if len(i) == 0:
            return st
        m2 = base.innovations(maps, i, j)
        ua: set[int] = set()
        ub: set[int] = set()
        pairs = []
        for k in np.argsort(m2, kind="stable"):
            if m2[k] > gate:
                break
            a_, b_ = int(i[k]), int(j[k])
            if a_ in ua or b_ in ub:
                continue
            ua.add(a_)
            ub.add(b_)
            pairs.append((a_, b_))
        if sorted(pairs) == sorted(st.pairs) or len(pairs) < st.n:
            return st
        P_ = np.asarray(pairs, dtype=np.int64)
        nxt = JointState.empty(T, st.mode, prior)
        nxt.add(maps, P_[:, 0], P_[:, 1])
        nxt = nxt.relinearised(maps, prior)
        if nxt.d2() > _gate(nxt.dof, cfg.gate_probability):
            return st
        st = nxt
    return st


def jcbb(
    maps: _Maps,
    state: JointState,
    observations: list[tuple[int, IntArray]],
    *,
    probability: float = 0.999,
    max_nodes: int = 100000,
    relinearise: tuple[FloatArray, FloatArray] | None = None,
) -> tuple[list[tuple[int, int]], float, bool]:
    """Joint compatibility branch and bound (Neira & Tardos 2001).

    ``observations``: for each B point ``j`` its candidate A points. Finds the one-to-one assignment
    with the most pairings whose joint Mahalanobis distance passes ``chi2(probability, dof)``, the
    smallest ``D^2`` among those with as many. Returns ``(pairs, D^2, exhaustive)``; ``exhaustive``
    is False when ``max_nodes`` cut the search (the best assignment found so far is returned).
    ``relinearise = (T_prior, P)``: relinearise the state at its optimum after each of the first
    four pairings (for a loose prior; the plain, linear JCBB when None).
    """
    d = _dim(state.mode)
    n_obs = len(observations)
    best = _Best()
    nodes = [0]

    def recurse(level: int, st: JointState, used: frozenset[int]) -> None:
        nodes[0] += 1
        if nodes[0] > max_nodes:
            return
        if level == n_obs:
            dd = st.d2() if st.n else 0.0
            if st.n > best.n or (st.n == best.n and dd < best.d2):
                best.n, best.d2, best.pairs = st.n, dd, list(st.pairs)
            return
        j, cand = observations[level]
        cand = np.array([c for c in cand.tolist() if c not in used], dtype=np.int64)
        base = st.d2() if st.n or st.has_prior else 0.0
        if len(cand) and st.solvable():
            m2 = st.innovations(maps, cand, np.full(len(cand), j, dtype=np.int64))
            ok = base + m2 <= _gate(st.dof + d, probability)
            for k in np.argsort(m2, kind="stable"):
                if not ok[k]:
                    continue
                nxt = st.copy()
                nxt.add(maps, [cand[k]], [j])
                if relinearise is not None and nxt.n <= 4:
                    nxt = nxt.relinearised(maps, relinearise)
                    if nxt.d2() > _gate(nxt.dof, probability):
                        continue
                recurse(level + 1, nxt, used | {int(cand[k])})
        # the null branch: only if the remaining observations can still match or beat the best
        remaining = n_obs - level - 1
        if st.n + remaining > best.n or (st.n + remaining == best.n and base < best.d2):
            recurse(level + 1, st, used)

    recurse(0, state.copy(), frozenset())
    return best.pairs, best.d2, nodes[0] <= max_nodes


# ------------------------------------------------------------------------------------------------ hypotheses


def _invariants(P: FloatArray, sets: IntArray, mode: str) -> tuple[FloatArray, FloatArray]:
    """Rigid-motion invariants of point sets (S, k) and their Jacobians (S, m, k*dimP).

    6-DOF and planar: the k(k-1)/2 pair distances; 4-DOF: the horizontal pair distances and the
    height differences to the set's first point.
    """
    S, k = sets.shape
    X = P[sets]  # (S, k, 3)
    pairs = [(u, v) for u in range(k) for v in range(u + 1, k)]
    cols = []
    jac = []
    dP = 2 if mode == "planar" else 3
    for u, v in pairs:
        dv = X[:, v] - X[:, u]
        if mode == "4dof":
            dv = dv * np.array([1.0, 1.0, 0.0])
        n = np.linalg.norm(dv, axis=1)
        un = dv / np.where(n > 0, n, 1.0)[:, None]
        G = np.zeros((S, k * dP))
        G[:, v * dP : (v + 1) * dP] = un[:, :dP]
        G[:, u * dP : (u + 1) * dP] = -un[:, :dP]
        cols.append(n)
        jac.append(G)
    if mode == "4dof":
        for v in range(1, k):
            G = np.zeros((S, k * dP))
            G[:, v * dP + 2] = 1.0
            G[:, 2] = -1.0
            cols.append(X[:, v, 2] - X[:, 0, 2])
            jac.append(G)
    return np.stack(cols, axis=1), np.stack(jac, axis=1)


def _block_cov(C: FloatArray, sets: IntArray, dP: int) -> FloatArray:
    S, k = sets.shape
    out = np.zeros((S, k * dP, k * dP))
    for u in range(k):
        out[:, u * dP : (u + 1) * dP, u * dP : (u + 1) * dP] = C[sets[:, u], :dP, :dP]
    return out


def _fit_batch(A: FloatArray, B: FloatArray, mode: str) -> FloatArray:
    """Transforms (H, 4, 4) taking point sets B (H, k, 3) onto A, in the mode's degrees of freedom."""
    from calgraph.estimation.mapmerge.hypotheses import kabsch_batch

    if mode == "6dof":
        return kabsch_batch(A, B)
    T = kabsch_batch(A[..., :2], B[..., :2])
    if mode == "4dof":
        T[:, 2, 3] = A[..., 2].mean(axis=1) - B[..., 2].mean(axis=1)
    return T


def _stratified_anchors(P: FloatArray, allowed: NDArray[np.bool_], cell: float, rng: np.random.Generator) -> IntArray:
    """Allowed points ordered round-robin over a voxel grid (one per cell, then the next), cells shuffled."""
    idx = np.flatnonzero(allowed)
    if len(idx) == 0:
        return idx
    keys = np.floor(P[idx] / cell).astype(np.int64)
    _, cell_of = np.unique(keys, axis=0, return_inverse=True)
    cell_of = cell_of.reshape(-1)
    order = rng.permutation(len(idx))
    rank = np.zeros(len(idx), dtype=np.int64)
    seen: dict[int, int] = {}
    for o in order:
        c = int(cell_of[o])
        rank[o] = seen.get(c, 0)
        seen[c] = rank[o] + 1
    cell_rank = rng.permutation(int(cell_of.max()) + 1)
    key = rank * (len(cell_rank) + 1) + cell_rank[cell_of]
    return idx[np.argsort(key, kind="stable")]


@dataclass(frozen=True)
class JointMatching:
    """Outcome of :func:`associate`: the transform, its covariance (left perturbation), the matches.

    ``T_a_b`` (4, 4); ``cov`` (p, p) of the left perturbation in ``mode``; ``matches`` (M, 2);
    ``d2`` their joint Mahalanobis distance (with the prior if one was used); ``n_hypotheses``
    extended; ``n_minimal_sets`` ranked; ``runner_up`` the matches of the best hypothesis not
    compatible with the chosen one (0 if none); ``timings_s``.
    """

    T_a_b: FloatArray
    cov: FloatArray
    matches: IntArray
    d2: float
    mode: str
    n_hypotheses: int
    n_minimal_sets: int
    runner_up: int
    stopped_early: bool
    timings_s: dict[str, float]


def _overlap_count(maps: _Maps, T: FloatArray) -> int:
    ov_a, ov_b = overlap_masks(maps.a, maps.b, T, margin=False)
    return int(min(np.count_nonzero(ov_a), np.count_nonzero(ov_b)))


def associate(
    map_a: LocalMap,
    map_b: LocalMap,
    cfg: MatchConfig,
    *,
    mode: str,
    prior_T_a_b: FloatArray | None = None,
    prior_cov_left: FloatArray | None = None,
) -> JointMatching:
    """Find the common points of two maps by joint compatibility (see the module docstring).

    ``prior_cov_left`` (p, p) is the prior's covariance as the left perturbation of ``mode``
    (:func:`prior_covariance_left`).
    """
    t0 = time.perf_counter()
    maps = _Maps.make(map_a, map_b, mode)
    _dim(mode)
    p = _npar(mode)
    need = cfg.min_matches if cfg.min_matches is not None else (3 if mode == "planar" else 4)
    rng = np.random.default_rng(cfg.seed)
    prior = None if prior_T_a_b is None or prior_cov_left is None else (prior_T_a_b, prior_cov_left)
    results: list[JointState] = []
    stop_share = cfg.stop_explained if prior is None else max(cfg.min_explained_prior, 0.5)

    def explains(st: JointState) -> bool:
        if st.n < max(need, 2 * need):
            return False
        T, _ = st.estimate()
        return st.n >= stop_share * max(_overlap_count(maps, T), 1)

    n_sets = 0
    stopped = False
    if prior is not None:
        st0 = JointState.empty(prior[0], mode, prior)
        ci, cj = _candidates(maps, st0, cfg)
        obs_all = [(int(j), ci[cj == j]) for j in np.unique(cj)]
        # JCBB on seeded random groups of the observations (all of them when few), each result
        # extended to all points
        obs_all = [obs_all[n] for n in rng.permutation(len(obs_all))]
        size = max(1, cfg.jcbb_max_observations)
        n_groups = min(cfg.jcbb_groups, max(1, int(np.ceil(len(obs_all) / size))))
        for g in range(n_groups):
            obs = obs_all[g * size : (g + 1) * size]
            if not obs:
                break
            obs.sort(key=lambda o: len(o[1]))
            pairs, _d2, _ex = jcbb(
                maps,
                st0,
                obs,
                probability=cfg.gate_probability,
                max_nodes=cfg.jcbb_max_nodes,
                relinearise=prior,
            )
            st = st0.copy()
            if pairs:
                P_ = np.asarray(pairs, dtype=np.int64)
                st.add(maps, P_[:, 0], P_[:, 1])
                st = st.relinearised(maps, prior)
            results.append(_extend(maps, st, cfg, prior))
            if explains(results[-1]):
                stopped = True
                break
    t_prior = time.perf_counter()
    if not stopped:
        n_sets, stopped = _search_votes(maps, cfg, prior, results, explains)

    def acceptable(r: JointState) -> bool:
        if r.n < (need if prior is not None else max(need, cfg.min_matches_no_prior)) or not r.solvable():
            return False
        share = r.n / max(_overlap_count(maps, r.estimate()[0]), 1)
        return share >= (cfg.min_explained if prior is None else cfg.min_explained_prior)

    def dominant() -> bool:
        # an acceptable hypothesis with at least twice the pairings of any that is not a variant of it
        ok = [r for r in results if acceptable(r)]
        if not ok:
            return False
        best = max(ok, key=lambda r: r.n)
        mine = set(best.pairs)
        rival = max((r.n for r in results if len(mine & set(r.pairs)) < 0.5 * r.n), default=0)
        return best.n >= 2 * rival

    # the minimal-set search only when the votes found no clear winner the acceptance test could take
    if not stopped and cfg.vote_fallback and not dominant():
        res, n_more, stopped = _search_sets(maps, cfg, prior, rng, results, explains)
        n_sets += n_more
    t_sets = time.perf_counter()
    good = [r for r in results if r.n >= 1 and r.solvable()]
    if not good:
        raise DegenerateError("the transform T_a_b", "no hypothesis: no congruent sets of points in the two maps")
    # the share of its own overlapping view field each hypothesis explains: those that explain enough
    # (the acceptance test's share) first, then the most pairings
    need_share = cfg.min_explained if prior is None else cfg.min_explained_prior
    need_n = need if prior is not None else max(need, cfg.min_matches_no_prior)
    share = {id(r): r.n / max(_overlap_count(maps, r.estimate()[0]), 1) for r in good}
    good.sort(key=lambda r: (share[id(r)] < need_share or r.n < need_n, -r.n, r.d2()))
    best = _reassign(maps, good[0], cfg, prior)
    T, cov = best.estimate()
    runner = 0
    mine = set(best.pairs)
    for r in good[1:]:
        # a rival: shares under half of its pairings with the chosen one, its transform differs, and it
        # explains at least half the share of its overlap that the chosen one does (or has 1.5x its pairings)
        if len(mine & set(r.pairs)) >= 0.5 * r.n or r.n <= runner:
            continue
        if share[id(r)] < 0.5 * share[id(good[0])] and r.n < 1.5 * good[0].n:
            continue
        Tr, _ = r.estimate()
        e = left_error(T, Tr, mode)
        if float(e @ np.linalg.solve(cov + np.linalg.inv(r.Lam), e)) > _gate(p, 0.9999):
            runner = r.n
    M = np.asarray(best.pairs, dtype=np.int64).reshape(-1, 2)
    M = M[np.argsort(M[:, 0])]
    return JointMatching(
        T,
        cov,
        M,
        best.d2(),
        mode,
        len(results),
        n_sets,
        runner,
        stopped,
        {"prior": t_prior - t0, "sets": t_sets - t_prior, "total": time.perf_counter() - t0},
    )


def _search_sets(
    maps: _Maps,
    cfg: MatchConfig,
    prior: tuple[FloatArray, FloatArray] | None,
    rng: np.random.Generator,
    results: list[JointState],
    explains: object,
) -> tuple[None, int, bool]:
    """Minimal sets around stratified anchors, ranked by the joint Mahalanobis distance of their invariants."""
    mode = maps.mode
    _dim(mode)
    p = _npar(mode)
    k = 4 if mode == "6dof" else 3
    a, b = maps.a, maps.b
    far = max(float(a.range_m[1]), float(b.range_m[1]))
    nn = float(np.median(cKDTree(a.points).query(a.points, k=2)[0][:, 1])) if a.n_points > 1 else 0.0
    smin = 0.05 * far if cfg.side_min_m is None else cfg.side_min_m
    smax = max(0.4 * far, 3.0 * nn) if cfg.side_max_m is None else cfg.side_max_m
    allowed_a = np.ones(a.n_points, dtype=bool)
    allowed_b = np.ones(b.n_points, dtype=bool)
    if prior is not None:
        # points that can lie in the overlap under any transform within 3 sigma of the prior
        sig = np.sqrt(np.clip(np.linalg.eigvalsh(prior[1]), 0, None))
        widen = 3.0 * (sig[-1] + sig[-1] * far)
        from calgraph.estimation.mapmerge.localmap import in_view_field
        from calgraph.estimation.mapmerge.overlap import _apply

        Vb = np.einsum("ij,njk->nik", prior[0], b.view_points)
        allowed_a = np.asarray(in_view_field(a.points, Vb, b.fov_deg, b.range_m, widen).any(axis=1), dtype=bool)
        allowed_b = np.asarray(
            in_view_field(_apply(prior[0], b.points), a.view_points, a.fov_deg, a.range_m, widen).any(axis=1),
            dtype=bool,
        )
    if cfg.precise_fraction < 1.0 and np.any(allowed_a):
        # A's sets from its precise points (tight windows); any point of B may answer them
        allowed_a &= maps.sig_a <= np.quantile(maps.sig_a[allowed_a], cfg.precise_fraction)
    sub_b = np.flatnonzero(allowed_b)
    if len(sub_b) > cfg.joint_set_points:
        sub_b = np.sort(rng.choice(sub_b, cfg.joint_set_points, replace=False))
    if len(sub_b) < k or np.count_nonzero(allowed_a) < k:
        return None, 0, False
    dP = 2 if mode == "planar" else 3
    PB = b.points[sub_b]
    CB = maps.Cb[sub_b]
    # pairwise invariants of B's set points and their (marginal) variances, for the windows
    ii, jj = np.meshgrid(np.arange(len(sub_b)), np.arange(len(sub_b)), indexing="ij")
    pair_sets = np.column_stack([ii.ravel(), jj.ravel()])
    inv_b, G_b = _invariants(PB, pair_sets, mode)
    var_b = np.einsum("smi,smi->sm", G_b @ _block_cov(CB, pair_sets, dP), G_b)
    nb = len(sub_b)
    inv_b = inv_b.reshape(nb, nb, -1)
    var_b = var_b.reshape(nb, nb, -1)
    anchors = _stratified_anchors(a.points[:, :dP], allowed_a, max(smax / 2.0, 1e-3), rng)[: cfg.max_anchors]
    # the budget of sets spread over the anchors there are (small maps: more sets per anchor)
    per_anchor = int(np.clip(np.ceil(cfg.max_sets / max(len(anchors), 1)), cfg.sets_per_anchor, 16))
    tree = cKDTree(a.points[allowed_a, :dP])
    allowed_idx = np.flatnonzero(allowed_a)
    gate_sets = _chi2_ppf(0.999, k * (k - 1) // 2 + (k - 1 if mode == "4dof" else 0))
    n_sets = 0
    batch = max(2, int(np.ceil(cfg.sets_per_round / per_anchor)))
    extended_T: list[FloatArray] = [r.estimate()[0] for r in results if r.solvable()]
    for start in range(0, len(anchors), batch):
        A_sets: list[IntArray] = []
        for i0 in anchors[start : start + batch]:
            nbh = allowed_idx[tree.query_ball_point(a.points[i0, :dP], smax)]
            dist = np.linalg.norm(a.points[nbh, :dP] - a.points[i0, :dP], axis=1)
            farp = nbh[dist >= smin]
            if len(farp) < k - 1:
                continue
            made = 0
            for _ in range(6 * per_anchor):
                if made >= per_anchor:
                    break
                s = np.concatenate([[i0], rng.choice(farp, k - 1, replace=False)])
                X = a.points[s, :dP]
                e1, e2 = X[1] - X[0], X[2] - X[0]
                if dP == 3:
                    e1h, e2h = (e1, e2) if mode == "6dof" else (e1 * [1, 1, 0], e2 * [1, 1, 0])
                    h = float(np.linalg.norm(np.cross(e1h, e2h))) / max(
                        float(np.linalg.norm(e1h)), float(np.linalg.norm(e2h)), 1e-9
                    )
                else:
                    h = abs(e1[0] * e2[1] - e1[1] * e2[0]) / max(np.linalg.norm(e1), np.linalg.norm(e2), 1e-9)
                if h < 0.5 * smin or np.linalg.norm(X[2] - X[1]) < smin:
                    continue
                A_sets.append(s)
                made += 1
        if not A_sets:
            continue
        SA = np.asarray(A_sets, dtype=np.int64)
        inv_a, G_a = _invariants(a.points, SA, mode)
        cov_a = G_a @ _block_cov(maps.Ca, SA, dP) @ np.swapaxes(G_a, 1, 2)
        HA, HB, score = [], [], []
        for n, s in enumerate(SA):
            tuples = _match_tuples(inv_a[n], np.diagonal(cov_a[n]), inv_b, var_b, k, mode, cfg.max_tuples_per_set)
            if len(tuples) == 0:
                continue
            SBn = sub_b[tuples]
            ib, Gb = _invariants(b.points, SBn, mode)
            cb = Gb @ _block_cov(maps.Cb, SBn, dP) @ np.swapaxes(Gb, 1, 2)
            Ctot = cov_a[n][None] + cb
            # a floor of a tenth of the mean variance: coplanar or collinear sets (walls, poles) make the
            # linearised covariance of their distances nearly singular, where second-order terms rule
            Ctot = Ctot + 0.1 * np.mean(np.diagonal(Ctot, axis1=1, axis2=2), axis=1)[:, None, None] * np.eye(
                len(Ctot[0])
            )
            delta = ib - inv_a[n][None]
            m2 = np.einsum("si,si->s", delta, np.linalg.solve(Ctot, delta[..., None])[..., 0])
            ok = m2 <= gate_sets
            if not np.any(ok):
                continue
            _sign, logdet = np.linalg.slogdet(Ctot[ok])
            HA.append(np.tile(s, (int(ok.sum()), 1)))
            HB.append(SBn[ok])
            score.append(m2[ok] + logdet)  # negative log-likelihood: precise and consistent sets first
        n_sets += len(SA)
        if not HA:
            continue
        HA_, HB_, sc = np.concatenate(HA), np.concatenate(HB), np.concatenate(score)
        order = np.argsort(sc, kind="stable")[: cfg.fits_per_round]
        HA_, HB_ = HA_[order], HB_[order]
        T = _fit_batch(a.points[HA_], b.points[HB_], mode)
        if prior is not None:
            Pi = np.linalg.inv(prior[1] * 4.0)  # the prior's gate, widened for the minimal set's own error
            e = np.array([left_error(prior[0], Th, mode) for Th in T])
            keep = np.einsum("hi,ij,hj->h", e, Pi, e) <= _chi2_ppf(0.9999, p)
            T, HA_, HB_ = T[keep], HA_[keep], HB_[keep]
        if len(T) == 0:
            continue
        hits = _preverify(maps, T)
        for h in np.argsort(-hits, kind="stable")[: cfg.extend_per_round]:
            if hits[h] < k:
                break
            if any(_close(Th, T[h]) for Th in extended_T):
                continue
            st = JointState.empty(T[h], mode, None)
            st.add(maps, HA_[h], HB_[h])
            if not st.solvable():
                continue
            st = st.relinearised(maps, None)
            if st.d2() > _gate(st.dof, cfg.gate_probability):
                continue
            if prior is not None:
                # continue with the prior as a factor (the joint test around the prior)
                st2 = st.relinearised(maps, prior)
                if st2.d2() > _gate(st2.dof, cfg.gate_probability):
                    continue
                st = st2
            st = _extend(maps, st, cfg, prior)
            results.append(st)
            extended_T.append(st.estimate()[0])
            if explains(st):  # type: ignore[operator]
                return None, n_sets, True
    return None, n_sets, False


def _preverify_m(maps: _Maps, T: FloatArray, probability: float) -> FloatArray:
    """For each hypothesis (H, 4, 4), how many B points (up to 300 of them) have their nearest A point
    within the Mahalanobis gate of both covariances (doubled, plus 2 cm: the fit's own error), one-to-one."""
    d = _dim(maps.mode)
    nb = maps.b.n_points
    sub = np.arange(nb) if nb <= 300 else np.linspace(0, nb - 1, 300).astype(np.int64)
    q = np.einsum("hij,nj->hni", T[:, :3, :3], maps.b.points[sub]) + T[:, None, :3, 3]
    _dist, idx = maps.tree_a.query(q[..., :d].reshape(-1, d))
    idx = idx.reshape(len(T), -1)
    r = (maps.a.points[idx] - q)[..., :d]
    R_ = T[:, :3, :3]
    C = maps.Ca[idx] + np.einsum("hij,njk,hlk->hnil", R_, maps.Cb[sub], R_)
    C = 2.0 * C[..., :d, :d] + (0.02**2) * np.eye(d)
    m2 = np.einsum("hni,hni->hn", r, np.linalg.solve(C, r[..., None])[..., 0])
    ok = m2 <= _gate(d, probability)
    # one-to-one: a point of A explains one point of B
    out = np.zeros(len(T))
    for h in range(len(T)):
        out[h] = len(np.unique(idx[h][ok[h]]))
    return out


def _near_any(Ts: FloatArray, T: FloatArray) -> bool:
    """``T`` (4, 4) is one hypothesis with one of ``Ts`` (H, 4, 4): within 2 deg and 0.25 m (a fit's spread)."""
    dt = np.linalg.norm(Ts[:, :3, 3] - T[:3, 3], axis=1)
    c = (np.einsum("hij,ij->h", Ts[:, :3, :3], T[:3, :3]) - 1.0) / 2.0
    ang = np.arccos(np.clip(c, -1.0, 1.0))
    return bool(np.any((ang < np.deg2rad(2.0)) & (dt < 0.25)))


def _close(T1: FloatArray, T2: FloatArray) -> bool:
    dR = np.linalg.norm(so3_log(T1[:3, :3] @ T2[:3, :3].T))
    return bool(dR < np.deg2rad(1.0) and np.linalg.norm(T1[:3, 3] - T2[:3, 3]) < 0.05)


def _preverify(maps: _Maps, T: FloatArray) -> FloatArray:
    """For each hypothesis, how many B points have an A point within 3 sigma (a cheap ranking)."""
    d = _dim(maps.mode)
    nb = maps.b.n_points
    sub = np.arange(nb) if nb <= 200 else np.linspace(0, nb - 1, 200).astype(np.int64)
    q = np.einsum("hij,nj->hni", T[:, :3, :3], maps.b.points[sub]) + T[:, None, :3, 3]
    dist, _ = maps.tree_a.query(q[..., :d].reshape(-1, d))
    tol = 3.0 * np.sqrt(2.0) * maps.sig_b[sub] + 0.05
    return np.sum(dist.reshape(len(T), -1) <= tol[None], axis=1).astype(float)


def _match_tuples(
    inv_a: FloatArray, var_a: FloatArray, inv_b: FloatArray, var_b: FloatArray, k: int, mode: str, cap: int
) -> IntArray:
    """Index tuples (S, k) into B's set points whose pair invariants agree with A's set within 3 sigma each.

    ``inv_b``, ``var_b`` (nb, nb, m): B's pair invariants (distance; 4-DOF: horizontal distance and
    height difference) and their variances. A set congruent to more than ``cap`` tuples (e.g.
    along repeated structure) is uninformative: none is returned for it.
    """
    pairs = [(u, v) for u in range(k) for v in range(u + 1, k)]
    col = {pv: n for n, pv in enumerate(pairs)}
    base = len(pairs)

    def window(u: int, v: int) -> NDArray[np.bool_]:
        c = col[(u, v)]
        good = (inv_b[..., 0] - inv_a[c]) ** 2 <= 9.0 * (var_b[..., 0] + var_a[c])
        if mode == "4dof":
            # height difference of the pair: columns base.. hold the differences to the set's first point
            dza = (inv_a[base + v - 1] if v > 0 else 0.0) - (inv_a[base + u - 1] if u > 0 else 0.0)
            vza = (var_a[base + v - 1] if v > 0 else 0.0) + (var_a[base + u - 1] if u > 0 else 0.0)
            good &= (inv_b[..., 1] - dza) ** 2 <= 9.0 * (var_b[..., 1] + vza) + 1e-12
        np.fill_diagonal(good, False)
        return good

    T = np.argwhere(window(0, 1))
    for v in range(2, k):
        if len(T) == 0:
            return T.reshape(0, k)
        if len(T) > 20 * cap:
            return np.zeros((0, k), dtype=np.int64)  # an uninformative set: congruent to too many places
        good = window(0, v)[T[:, 0]]
        for u in range(1, v):
            good &= window(u, v)[T[:, u]]
        r, jv = np.nonzero(good)
        T = np.column_stack([T[r], jv])
    if len(T) > cap:
        return np.zeros((0, k), dtype=np.int64)
    return T.astype(np.int64)


@dataclass(frozen=True)
class JointTest:
    """The acceptance test of a matching: each part's statistic, its gate, and the verdict.

    ``fit_chi2`` / ``fit_gate`` (dof ``dim M - p``), ``prior_d2`` / ``prior_gate`` (``p`` dof,
    under the prior's plus the estimate's covariance; None without a prior), ``explained`` the
    share of the overlap matched and ``min_explained``; ``reasons`` why it failed (empty: accepted).
    """

    T_a_b: FloatArray
    cov: FloatArray
    fit_chi2: float
    fit_gate: float
    prior_d2: float | None
    prior_gate: float | None
    explained: float
    min_explained: float
    n_overlap: int
    reasons: tuple[str, ...]

    @property
    def accepted(self) -> bool:
        return not self.reasons


def gls_fit(
    maps: _Maps, matches: IntArray, T0: FloatArray, iterations: int = 6
) -> tuple[FloatArray, FloatArray, float]:
    """Generalised least squares ``T`` of the matches (no prior): transform, covariance (left), chi-square."""
    st = JointState.empty(T0, maps.mode, None)
    st.add(maps, matches[:, 0], matches[:, 1])
    for _ in range(iterations):
        if not st.solvable():
            raise DegenerateError("the transform T_a_b", "the matched points do not constrain it")
        nxt = st.relinearised(maps, None)
        done = np.linalg.norm(left_error(st.T, nxt.T, maps.mode)) < 1e-10
        st = nxt
        if done:
            break
    T, cov = st.estimate()
    return T, cov, st.d2()


def joint_test(
    map_a: LocalMap,
    map_b: LocalMap,
    matches: IntArray,
    T0: FloatArray,
    cfg: MatchConfig,
    *,
    mode: str,
    prior_T_a_b: FloatArray | None = None,
    prior_cov_left: FloatArray | None = None,
) -> JointTest:
    """Accept or refuse a matching: fit chi-square, prior consistency (both covariances), share explained."""
    maps = _Maps.make(map_a, map_b, mode)
    M = np.asarray(matches, dtype=np.int64).reshape(-1, 2)
    d, p = _dim(mode), _npar(mode)
    T, cov, c2 = gls_fit(maps, M, T0)
    dof = d * len(M) - p
    fit_gate = _gate(dof, cfg.fit_probability)
    reasons = []
    if dof > 0 and c2 > fit_gate:
        reasons.append(
            f"the fit's chi-square {c2:.1f} exceeds its {cfg.fit_probability} gate {fit_gate:.1f} ({dof} dof)"
        )
    pd2 = pg = None
    if prior_T_a_b is not None and prior_cov_left is not None:
        e = left_error(T, prior_T_a_b, mode)
        pd2 = float(e @ np.linalg.solve(prior_cov_left + cov, e))
        pg = _gate(p, cfg.fit_probability)
        if pd2 > pg:
            reasons.append(
                f"the estimate is {np.sqrt(pd2):.1f} sigma from the prior (prior's and estimate's covariance; "
                f"gate {np.sqrt(pg):.1f})"
            )
    n_ov = _overlap_count(maps, T)
    share = len(M) / max(n_ov, 1)
    need = cfg.min_explained if pd2 is None else cfg.min_explained_prior
    if share < need:
        reasons.append(
            f"ambiguous: only {len(M)} of the {n_ov} points in the overlapping view field are matched "
            f"(under {need:.0%}; a shifted match along repeated structure?)"
        )
    return JointTest(T, cov, c2, fit_gate, pd2, pg, share, need, n_ov, tuple(reasons))


# ------------------------------------------------------------------------------------------------ pair votes


def _pair_invariants(
    P: FloatArray, C: FloatArray, i: IntArray, j: IntArray, mode: str
) -> tuple[FloatArray, FloatArray]:
    """Invariants of ordered point pairs (n, m) and their variances (n, m) under both points' covariances.

    6-DOF: the distance (m = 1); 4-DOF: the horizontal distance and the signed height difference
    ``z_j - z_i`` (m = 2); planar: the distance in the plane (m = 1).
    """
    dv = P[j] - P[i]
    Cs = C[i] + C[j]
    if mode == "planar":
        dv, Cs = dv[:, :2], Cs[:, :2, :2]
    elif mode == "4dof":
        h = dv * np.array([1.0, 1.0, 0.0])
        n = np.linalg.norm(h, axis=1)
        u = h / np.where(n > 0, n, 1.0)[:, None]
        vh = np.einsum("ni,nij,nj->n", u, Cs, u)
        return np.column_stack([n, dv[:, 2]]), np.column_stack([vh, Cs[:, 2, 2]])
    n = np.linalg.norm(dv, axis=1)
    u = dv / np.where(n > 0, n, 1.0)[:, None]
    return n[:, None], np.einsum("ni,nij,nj->n", u, Cs, u)[:, None]


def _vote_tuples(
    P: FloatArray, C: FloatArray, mode: str, k: int, rmax: float, rmin: float
) -> tuple[IntArray, FloatArray, FloatArray]:
    """The tuples that vote: ordered pairs ``(i, u)`` (T, 2) of a point and one of its ``k`` nearest
    neighbours, their invariants (T, m) and variances (T, m) (:func:`_pair_invariants`)."""
    i, j = _knn_pairs(P[:, : _dim(mode)], k, rmax, rmin)
    inv, var = _pair_invariants(P, C, i, j, mode)
    return np.column_stack([i, j]), inv, var


def _knn_pairs(P: FloatArray, k: int, rmax: float, rmin: float) -> tuple[IntArray, IntArray]:
    """Ordered pairs (i, j): j among the k nearest neighbours of i, at a distance within [rmin, rmax]."""
    n = len(P)
    kk = min(k + 1, n)
    dist, idx = cKDTree(P).query(P, k=kk)
    dist, idx = dist.reshape(n, kk)[:, 1:], idx.reshape(n, kk)[:, 1:]
    ok = (dist <= rmax) & (dist >= rmin) & (idx < n)
    rows, cols = np.nonzero(ok)
    return rows.astype(np.int64), idx[rows, cols].astype(np.int64)


def _match_pairs(
    inv_a: FloatArray, var_a: FloatArray, inv_b: FloatArray, var_b: FloatArray, g2: float, cap: int
) -> tuple[IntArray, IntArray]:
    """Index pairs (ka, kb) of A's and B's pairs whose invariants agree within ``sqrt(g2)`` sigma each.

    Windows on the first invariant by a sorted index over B's pairs, split into precision classes
    (each class's window uses its own largest variance), then the exact test on every invariant, in
    chunks of A's pairs. Raises ``_TooMany`` past ``cap`` agreeing matches (uninformative invariants).
    """
    out_a, out_b = [], []
    sb = np.sqrt(np.max(var_b, axis=1))
    edges = np.quantile(sb, [0.0, 0.3, 0.5, 0.7, 0.85, 0.95, 1.0]) if len(sb) else np.zeros(1)
    cls = np.clip(np.searchsorted(edges[1:-1], sb, side="right"), 0, len(edges) - 2)
    sa = np.sqrt(np.max(var_a, axis=1))
    edges_a = np.quantile(sa, [0.0, 0.3, 0.5, 0.7, 0.85, 0.95, 1.0]) if len(sa) else np.zeros(1)
    cls_a = np.clip(np.searchsorted(edges_a[1:-1], sa, side="right"), 0, len(edges_a) - 2)
    total = 0
    chunk_target = 2_000_000
    for c in range(len(edges) - 1):
        members = np.flatnonzero(cls == c)
        if len(members) == 0:
            continue
        if inv_a.shape[1] > 1:
            # several invariants: per precision class of A too, a box join of two kd-trees over the
            # invariants scaled by the classes' largest sigmas
            scale_b = np.sqrt(np.max(var_b[members], axis=0))
            for ca in range(len(edges_a) - 1):
                ma = np.flatnonzero(cls_a == ca)
                if len(ma) == 0:
                    continue
                sc = np.sqrt(np.max(var_a[ma], axis=0) + scale_b**2)
                sc = np.where(sc > 0, sc, 1.0)
                pairs = cKDTree(inv_a[ma] / sc).sparse_distance_matrix(
                    cKDTree(inv_b[members] / sc), np.sqrt(g2), p=np.inf, output_type="ndarray"
                )
                if len(pairs) > 4 * cap:
                    raise _TooMany
                ka = ma[pairs["i"].astype(np.int64)]
                kb = members[pairs["j"].astype(np.int64)]
                ok = np.all((inv_a[ka] - inv_b[kb]) ** 2 <= g2 * (var_a[ka] + var_b[kb]), axis=1)
                out_a.append(ka[ok])
                out_b.append(kb[ok])
                total += int(ok.sum())
                if total > cap:
                    raise _TooMany
            continue
        order = members[np.argsort(inv_b[members, 0], kind="stable")]
        key = inv_b[order, 0]
        vmax = float(np.max(var_b[members, 0]))
        w = np.sqrt(g2 * (var_a[:, 0] + vmax))
        lo = np.searchsorted(key, inv_a[:, 0] - w, side="left")
        hi = np.searchsorted(key, inv_a[:, 0] + w, side="right")
        cnt = hi - lo
        csum = np.cumsum(cnt)
        s0 = 0
        while s0 < len(cnt):
            base = csum[s0 - 1] if s0 else 0
            s1 = max(int(np.searchsorted(csum, base + chunk_target, side="right")), s0 + 1)
            c_ = cnt[s0:s1]
            ka = np.repeat(np.arange(s0, s1), c_)
            kb = order[np.repeat(lo[s0:s1] - (np.cumsum(c_) - c_), c_) + np.arange(len(ka))]
            ok = np.all((inv_a[ka] - inv_b[kb]) ** 2 <= g2 * (var_a[ka] + var_b[kb]), axis=1)
            out_a.append(ka[ok])
            out_b.append(kb[ok])
            total += int(ok.sum())
            if total > cap:
                raise _TooMany
            s0 = s1
    if not out_a:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(out_a), np.concatenate(out_b)


def _selective(
    inv_a: FloatArray, var_a: FloatArray, inv_b: FloatArray, var_b: FloatArray, g2: float, budget: int
) -> IntArray:
    """The pairs of A to match (indices): all, or the most selective ones (fewest B pairs in their
    window on the first invariant, counted with a sorted index) while the windows hold ``budget``
    candidates in all (dense maps: short, imprecise pairs agree with everything and say little)."""
    key = np.sort(inv_b[:, 0])
    w = np.sqrt(g2 * (var_a[:, 0] + np.median(var_b[:, 0])))
    cnt = np.searchsorted(key, inv_a[:, 0] + w, side="right") - np.searchsorted(key, inv_a[:, 0] - w, side="left")
    if int(cnt.sum()) <= budget:
        return np.arange(len(inv_a))
    order = np.argsort(cnt, kind="stable")
    n = int(np.searchsorted(np.cumsum(cnt[order]), budget, side="right"))
    return np.sort(order[: max(n, 1)])


class _TooMany(Exception):
    """More candidate pair matches than the budget (uninformative invariants)."""


def _retract_batch(T: FloatArray, x: FloatArray, mode: str) -> FloatArray:
    """:func:`retract` of (H, 4, 4) transforms by (H, npar) left perturbations."""
    H = len(T)
    w = np.zeros((H, 3))
    dt = np.zeros((H, 3))
    if mode == "6dof":
        w, dt = x[:, :3], x[:, 3:]
    elif mode == "4dof":
        w[:, 2], dt = x[:, 0], x[:, 1:]
    else:
        w[:, 2], dt[:, :2] = x[:, 0], x[:, 1:]
    out = T.copy()
    out[:, :3, :3] = so3_exp_batch(w) @ T[:, :3, :3]
    out[:, :3, 3] = T[:, :3, 3] + dt
    return out


def _trimmed_batch(
    maps: _Maps, T: FloatArray, I: IntArray, Jb: IntArray, mask: NDArray[np.bool_], probability: float
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
    """For H candidate sets of pairings (I, Jb, mask: (H, M)), the generalised least-squares transform
    from ``T`` (H, 4, 4) (Gauss-Newton, batched), the pairing with the largest Mahalanobis residual
    dropped until the joint test (``chi2(probability)`` on the residuals at the fit) passes.

    Returns the transforms (H, 4, 4), the kept pairings (H, M) and ``D^2`` (H,) (inf: below 3 pairings
    or unsolvable).
    """
    mode = maps.mode
    d, p = _dim(mode), _npar(mode)
    H, M = I.shape
    mask = mask.copy()
    T = T.copy()
    d2 = np.full(H, np.inf)
    active = np.ones(H, dtype=bool)
    Ca, Cb = maps.Ca[I], maps.Cb[Jb]
    for _round in range(M + 1):
        act = np.flatnonzero(active & (mask.sum(axis=1) >= 3))
        active[:] = False
        if len(act) == 0:
            break
        Ta, Ia, Ja, ma = T[act], I[act], Jb[act], mask[act]
        for _it in range(3):
            R = Ta[:, :3, :3]
            q = np.einsum("hij,hmj->hmi", R, maps.b.points[Ja]) + Ta[:, None, :3, 3]
            r = (maps.a.points[Ia] - q)[..., :d]
            C = (Ca[act] + np.einsum("hij,hmjk,hlk->hmil", R, Cb[act], R))[..., :d, :d]
            W = np.linalg.inv(C) * ma[..., None, None]
            Jm = _jacobian((q - Ta[:, None, :3, 3]).reshape(-1, 3), mode).reshape(len(act), M, d, p)
            Lam0 = np.einsum("hmki,hmkl,hmlj->hij", Jm, W, Jm)
            Lam = Lam0 + 1e-9 * (np.trace(Lam0, axis1=1, axis2=2) / p)[:, None, None] * np.eye(p) + 1e-12 * np.eye(p)
            eta = np.einsum("hmki,hmkl,hml->hi", Jm, W, r)
            x = np.linalg.solve(Lam, eta[..., None])[..., 0]
            Ta = _retract_batch(Ta, x, mode)
        R = Ta[:, :3, :3]
        q = np.einsum("hij,hmj->hmi", R, maps.b.points[Ja]) + Ta[:, None, :3, 3]
        r = (maps.a.points[Ia] - q)[..., :d]
        C = (Ca[act] + np.einsum("hij,hmjk,hlk->hmil", R, Cb[act], R))[..., :d, :d]
        m2 = np.einsum("hmi,hmi->hm", r, np.linalg.solve(C, r[..., None])[..., 0]) * ma
        tot = m2.sum(axis=1)
        n = ma.sum(axis=1)
        gates = np.array([_gate(int(d * k - p), probability) for k in n.tolist()])
        T[act] = Ta
        ok = (tot <= gates) & (np.linalg.cond(Lam0) < 1e12)
        d2[act[ok]] = tot[ok]
        bad = act[~ok]
        worst = np.argmax(np.where(ma, m2, -1.0)[~ok], axis=1)
        mask[bad, worst] = False
        active[bad] = True
    keep = np.isfinite(d2)
    mask[~keep] = False
    return T, mask, d2


def _greedy_cliques(A: NDArray[np.bool_], w: FloatArray, starts: int) -> list[list[int]]:
    """Greedy cliques of the agreement graph ``A`` (m, m): one grown from each of the ``starts`` nodes
    with the most neighbours (ties by the weights ``w``), always adding the node with the most
    neighbours among those left. Distinct cliques, as lists of node indices."""
    m = len(A)
    if m == 0:
        return []
    deg0 = A.sum(axis=1) + 1e-3 * w
    out: list[list[int]] = []
    for first in np.argsort(-deg0, kind="stable")[:starts].tolist():
        alive = A[first].copy()
        chosen = [int(first)]
        while np.any(alive):
            idx = np.flatnonzero(alive)
            deg = A[np.ix_(idx, idx)].sum(axis=1) + 1e-3 * w[idx]
            k = int(idx[int(np.argmax(deg))])
            chosen.append(k)
            alive &= A[k]
            alive[k] = False
        if sorted(chosen) not in [sorted(c) for c in out]:
            out.append(chosen)
    return out


def _fit_batch_masked(A: FloatArray, B: FloatArray, mask: NDArray[np.bool_], mode: str) -> FloatArray:
    """:func:`_fit_batch` of padded point sets (H, M, 3) where ``mask`` (H, M) marks the real points."""
    w = mask.astype(float)
    n = np.maximum(w.sum(axis=1), 1.0)[:, None]
    dP = 3 if mode == "6dof" else 2
    ca, cb = (A * w[..., None]).sum(axis=1) / n, (B * w[..., None]).sum(axis=1) / n
    X, Y = (A - ca[:, None]) * w[..., None], (B - cb[:, None]) * w[..., None]
    Mx = np.einsum("hki,hkj->hij", X[..., :dP], Y[..., :dP])
    U, _, Vt = np.linalg.svd(Mx)
    sgn = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    D = np.tile(np.eye(dP), (len(A), 1, 1))
    D[:, dP - 1, dP - 1] = sgn
    R = U @ D @ Vt
    T = np.tile(np.eye(4), (len(A), 1, 1))
    T[:, :dP, :dP] = R
    T[:, :dP, 3] = ca[:, :dP] - np.einsum("hij,hj->hi", R, cb[:, :dP])
    if mode != "6dof":
        T[:, 2, 3] = ca[:, 2] - cb[:, 2] if mode == "4dof" else 0.0
    return T


def _search_votes(
    maps: _Maps,
    cfg: MatchConfig,
    prior: tuple[FloatArray, FloatArray] | None,
    results: list[JointState],
    explains: object,
) -> tuple[int, bool]:
    """Seeds from pair-invariant votes, grown into consistent cliques, fitted with trimming, ranked, extended.

    Every point's ``vote_neighbours`` nearest neighbours form ordered pairs in each map; a pair of A
    and a pair of B whose invariants (distance; 4-DOF: horizontal distance and height difference)
    agree within 3 sigma of both points' covariances vote for the correspondence of their first
    points, weighted by ``-log`` of the chance of that agreement (agreeing pairs per point of the
    other map), minus what each point collects by chance. The best-voted correspondences are the
    seeds (at most 3 per point). Each seed's supporters whose pair invariants agree among themselves
    form greedy cliques (several starts); each clique's rigid fit collects the seed's supporters it
    explains; all candidates are fitted at once by generalised least squares, dropping the worst
    pairing until the joint test passes (:func:`_trimmed_batch`), ranked by how many points of the
    whole map they explain (:func:`_preverify_m`: a shift along repeated structure explains fewer),
    and the best are extended by joint compatibility (:func:`_extend`) until one explains the
    overlap. Returns (seeds tried, stopped early).
    """
    mode = maps.mode
    d = _dim(mode)
    a, b = maps.a, maps.b
    far = max(float(a.range_m[1]), float(b.range_m[1]))
    g2 = 9.0
    rmax = 0.6 * far
    rmin = 0.02 * far
    ta, inv_a, var_a = _vote_tuples(a.points, maps.Ca, mode, cfg.vote_neighbours, rmax, rmin)
    tb, inv_b, var_b = _vote_tuples(b.points, maps.Cb, mode, cfg.vote_neighbours, rmax, rmin)
    if len(ta) == 0 or len(tb) == 0:
        return 0, False
    use = _selective(inv_a, var_a, inv_b, var_b, g2, cfg.vote_budget)
    ta, inv_a, var_a = ta[use], inv_a[use], var_a[use]
    try:
        ka, kb = _match_pairs(inv_a, var_a, inv_b, var_b, g2, 4 * cfg.vote_budget)
    except _TooMany:
        return 0, False
    if len(ka) == 0:
        return 0, False
    # the weight of a vote: -log of the chance that the tuple finds an agreeing one at a random point
    nb = b.n_points
    p_a = np.bincount(ka, minlength=len(ta)) / max(nb, 1)  # agreeing B tuples per B point, per tuple of A
    p_b = np.bincount(kb, minlength=len(tb)) / max(a.n_points, 1)
    w_match = -np.log(np.clip(np.maximum(p_a[ka], p_b[kb]), 1e-3, 1.0))
    ns = ta.shape[1] - 1
    seed_key = np.repeat(ta[ka, 0] * nb + tb[kb, 0], ns)
    sup_key = (ta[ka, 1:] * nb + tb[kb, 1:]).reshape(-1)
    w_match = np.repeat(w_match, ns)
    wv = w_match  # each (seed, supporter) comes from one pair of A and one of B: no vote counts twice
    score = np.bincount(seed_key, weights=wv, minlength=a.n_points * nb)
    # minus what a point collects by chance: its pairs' chance agreements times their weights
    e_a = ns * np.bincount(
        ta[:, 0], weights=np.minimum(p_a, 1.0) * -np.log(np.clip(p_a, 1e-3, 1.0)), minlength=a.n_points
    )
    e_b = ns * np.bincount(tb[:, 0], weights=np.minimum(p_b, 1.0) * -np.log(np.clip(p_b, 1e-3, 1.0)), minlength=nb)
    score = score - np.maximum(e_a[:, None], e_b[None, :]).reshape(-1)
    order = np.argsort(-score, kind="stable")
    seeds: list[int] = []
    per_a = np.zeros(a.n_points, dtype=np.int64)
    per_b = np.zeros(nb, dtype=np.int64)
    for key in order:
        if len(seeds) >= cfg.vote_seeds:
            break
        i0, j0 = divmod(int(key), nb)
        if per_a[i0] >= 3 or per_b[j0] >= 3:
            continue
        per_a[i0] += 1
        per_b[j0] += 1
        seeds.append(int(key))
    # each seed's supporters (the most informative ones), padded to (S, Ms)
    is_seed = np.zeros(a.n_points * nb, dtype=bool)
    is_seed[seeds] = True
    mine = np.flatnonzero(is_seed[seed_key])
    srt = mine[np.argsort(seed_key[mine], kind="stable")]
    seed_sorted = seed_key[srt]
    min_pts = 3
    Ms = cfg.vote_supporters
    S = len(seeds)
    s0 = np.array([divmod(k, nb) for k in seeds], dtype=np.int64).reshape(-1, 2)
    SI = np.zeros((S, Ms), dtype=np.int64)
    SJ = np.zeros((S, Ms), dtype=np.int64)
    SW = np.full((S, Ms), -np.inf)
    for row, key in enumerate(seeds):
        lo, hi = np.searchsorted(seed_sorted, [key, key + 1])
        sel = srt[lo:hi]
        si, sj = np.divmod(sup_key[sel], nb)
        keep = (si != s0[row, 0]) & (sj != s0[row, 1])
        si, sj, ws = si[keep], sj[keep], wv[sel][keep]
        top = np.argsort(-ws, kind="stable")[:Ms]
        SI[row, : len(top)], SJ[row, : len(top)], SW[row, : len(top)] = si[top], sj[top], ws[top]
    valid = np.isfinite(SW)
    # the supporters that agree pairwise, all seeds at once: (S, Ms, Ms)
    ua, ub = np.triu_indices(Ms, 1)
    ia, va = _pair_invariants(a.points, maps.Ca, SI[:, ua].ravel(), SI[:, ub].ravel(), mode)
    ib, vb = _pair_invariants(b.points, maps.Cb, SJ[:, ua].ravel(), SJ[:, ub].ravel(), mode)
    agree = np.all((ia - ib) ** 2 <= g2 * (va + vb), axis=1).reshape(S, -1)
    agree &= (SI[:, ua] != SI[:, ub]) & (SJ[:, ua] != SJ[:, ub]) & valid[:, ua] & valid[:, ub]
    Agr = np.zeros((S, Ms, Ms), dtype=bool)
    Agr[:, ua, ub] = agree
    Agr |= np.swapaxes(Agr, 1, 2)
    cl_rows: list[int] = []
    cl_sets: list[list[int]] = []
    for row in range(S):
        m = int(valid[row].sum())
        for c in _greedy_cliques(Agr[row, :m, :m], np.where(valid[row, :m], SW[row, :m], 0.0), cfg.vote_cliques):
            if len(c) + 1 >= min_pts:
                cl_rows.append(row)
                cl_sets.append(c)
    if not cl_sets:
        return len(seeds), False
    # each clique's rigid fit (with its seed), grown by the seed's supporters it explains
    H = len(cl_sets)
    Mc = max(len(c) for c in cl_sets) + 1
    CI = np.zeros((H, Mc), dtype=np.int64)
    CJ = np.zeros((H, Mc), dtype=np.int64)
    CM = np.zeros((H, Mc), dtype=bool)
    rows = np.asarray(cl_rows, dtype=np.int64)
    for h, (row, c) in enumerate(zip(cl_rows, cl_sets, strict=True)):
        CI[h, 0], CJ[h, 0] = s0[row]
        CI[h, 1 : len(c) + 1], CJ[h, 1 : len(c) + 1] = SI[row, c], SJ[row, c]
        CM[h, : len(c) + 1] = True
    TC = _fit_batch_masked(a.points[CI], b.points[CJ], CM, mode)
    Si, Sj = SI[rows], SJ[rows]
    R_ = TC[:, :3, :3]
    q = np.einsum("hij,hmj->hmi", R_, b.points[Sj]) + TC[:, None, :3, 3]
    r = (a.points[Si] - q)[..., :d]
    lever = np.linalg.norm(b.points[Sj] - b.points[s0[rows, 1]][:, None], axis=2)
    Cq = maps.Ca[Si] + np.einsum("hij,hmjk,hlk->hmil", R_, maps.Cb[Sj], R_)
    Cq = 4.0 * Cq[..., :d, :d] + ((0.05 + 0.02 * lever) ** 2)[..., None, None] * np.eye(d)
    m2 = np.einsum("hmi,hmi->hm", r, np.linalg.solve(Cq, r[..., None])[..., 0])
    inl = valid[rows] & (m2 <= _gate(d, cfg.gate_probability))
    kept: list[FloatArray] = []
    cands: list[IntArray] = []
    seen_sets: set[frozenset[tuple[int, int]]] = set()
    for h in range(H):
        row, c = cl_rows[h], cl_sets[h]
        # one-to-one: the seed and its clique first, then the other inliers
        ua_: set[int] = {int(s0[row, 0])}
        ub_: set[int] = {int(s0[row, 1])}
        pq = [(int(s0[row, 0]), int(s0[row, 1]))]
        cs = set(c)
        for k in c + [k for k in np.flatnonzero(inl[h]).tolist() if k not in cs]:
            x, y = int(SI[row, k]), int(SJ[row, k])
            if x in ua_ or y in ub_:
                continue
            ua_.add(x)
            ub_.add(y)
            pq.append((x, y))
        fs = frozenset(pq)
        if len(pq) < min_pts or fs in seen_sets:
            continue
        seen_sets.add(fs)
        kept.append(TC[h])
        cands.append(np.asarray(pq, dtype=np.int64))
    states: list[JointState] = []
    if not cands:
        return len(seeds), False
    # rank by the points of the whole map each explains (a shift along repeated structure explains fewer):
    # first loosely under the seed's rigid fit, then the best ones fitted with trimming and ranked again
    Mx = max(len(c) for c in cands)
    I = np.zeros((len(cands), Mx), dtype=np.int64)
    Jb = np.zeros((len(cands), Mx), dtype=np.int64)
    mask = np.zeros((len(cands), Mx), dtype=bool)
    for h, cnd in enumerate(cands):
        I[h, : len(cnd)], Jb[h, : len(cnd)], mask[h, : len(cnd)] = cnd[:, 0], cnd[:, 1], True
    Tt, mask, d2 = _trimmed_batch(maps, np.stack(kept), I, Jb, mask, cfg.gate_probability)
    good_h = np.flatnonzero(np.isfinite(d2))
    if len(good_h) == 0:
        return len(seeds), False
    glob_all = _preverify_m(maps, Tt[good_h], cfg.gate_probability)
    fitted: list[FloatArray] = []
    for h in good_h[np.argsort(-glob_all, kind="stable")].tolist():
        if len(states) >= cfg.vote_fits:
            break
        # one hypothesis per transform (repeated structure gives many seeds of one shifted match)
        if fitted and _near_any(np.stack(fitted), Tt[h]):
            continue
        fitted.append(Tt[h])
        st = JointState.empty(Tt[h], mode, None)
        st.add(maps, I[h][mask[h]], Jb[h][mask[h]])
        if st.solvable():
            states.append(st.relinearised(maps, None))
    if not states:
        return len(seeds), False
    glob = _preverify_m(maps, np.stack([st.estimate()[0] for st in states]), cfg.gate_probability)
    ranked = sorted(range(len(states)), key=lambda k: (-glob[k], -states[k].n))
    extended_T: list[FloatArray] = [r.estimate()[0] for r in results if r.solvable()]
    n_ext = 0
    best_n = max((r.n for r in results), default=0)
    for k in ranked:
        # the whole map's support bounds what extension can reach: past 0.7x the best so far, no
        # hypothesis can win or be a rival (the ambiguity test counts rivals with >= 0.8x the pairings)
        if n_ext >= cfg.vote_extend or glob[k] < 0.7 * best_n:
            break
        st = states[k]
        if any(_close(Th, st.estimate()[0]) for Th in extended_T):
            continue
        if prior is not None:
            st2 = st.relinearised(maps, prior)
            if st2.d2() > _gate(st2.dof, cfg.gate_probability):
                continue
            st = st2
        n_ext += 1
        st = _extend(maps, st, cfg, prior)
        results.append(st)
        best_n = max(best_n, st.n)
        extended_T.append(st.estimate()[0])
        if explains(st):  # type: ignore[operator]
            return len(seeds), True
    return len(seeds), False
