"""Joint-compatibility association: JCBB against brute force, the joint acceptance test, 4-DOF, the new scenes."""

import itertools
import json

import numpy as np
import pytest
from scipy.stats import chi2

from calgraph.datasets.mapmerge_json import read_mapmerge_json, write_mapmerge_json
from calgraph.datasets.mapmerge_scenes import make_merge_scene
from calgraph.estimation import mapmerge as mm
from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import pose_error
from calgraph.estimation.mapmerge import joint as J


def _brute_force(maps, T0, P, obs):
    """Every one-to-one assignment of the observations: the most pairings whose joint Mahalanobis distance
    ``r^T (C + J P J^T)^-1 r`` (stacked, formed directly) passes the 0.999 gate; ties by the smallest."""
    best = (0, 0.0, [])
    for choice in itertools.product(*[[-1, *c.tolist()] for _, c in obs]):
        pairs = [(i, j) for (j, _), i in zip(obs, choice, strict=True) if i >= 0]
        if len({i for i, _ in pairs}) < len(pairs):
            continue
        if not pairs:
            continue
        P_ = np.asarray(pairs)
        r, Jm, C = maps.pair_terms(T0, P_[:, 0], P_[:, 1])
        n, d = r.shape
        Jst = Jm.reshape(n * d, -1)
        S = Jst @ P @ Jst.T
        for k in range(n):
            S[k * d : (k + 1) * d, k * d : (k + 1) * d] += C[k]
        rv = r.reshape(-1)
        d2 = float(rv @ np.linalg.solve(S, rv))
        if d2 > chi2.ppf(0.999, n * d):
            continue
        if len(pairs) > best[0] or (len(pairs) == best[0] and d2 < best[1]):
            best = (len(pairs), d2, sorted(pairs))
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jcbb_finds_the_brute_force_best_jointly_compatible_assignment(seed):
    sc = make_merge_scene(seed, n_common=12, clutter=10, prior_sigma_rot_deg=3.0, prior_sigma_trans_m=0.3)
    p = sc.pair
    mode = "4dof" if p.gravity_aligned else "6dof"
    P = J.prior_covariance_left(p.prior_cov, p.prior_T_a_b, mode)
    maps = J._Maps.make(p.map_a, p.map_b, mode)
    st0 = J.JointState.empty(p.prior_T_a_b, mode, (p.prior_T_a_b, P))
    ci, cj = J._candidates(maps, st0, mm.MatchConfig())
    rng = np.random.default_rng(seed)
    js = rng.permutation(np.unique(cj))[:6]
    obs = [(int(j), ci[cj == j][:3]) for j in js]
    assert sum(len(c) for _, c in obs) > len(obs)  # some observations have several candidates
    pairs, d2, exhaustive = J.jcbb(maps, st0, obs, probability=0.999)
    n_ref, d2_ref, pairs_ref = _brute_force(maps, p.prior_T_a_b, P, obs)
    assert exhaustive
    assert sorted(pairs) == pairs_ref and len(pairs) == n_ref
    assert d2 == pytest.approx(d2_ref, rel=1e-6, abs=1e-9)


def test_joint_distance_in_information_form_equals_the_stacked_formula():
    p = make_merge_scene(3, n_common=10).pair
    P = J.prior_covariance_left(p.prior_cov, p.prior_T_a_b, "6dof")
    maps = J._Maps.make(p.map_a, p.map_b, "6dof")
    st = J.JointState.empty(p.prior_T_a_b, "6dof", (p.prior_T_a_b, P))
    M = p.true_matches[:5]
    st.add(maps, M[:, 0], M[:, 1])
    r, Jm, C = maps.pair_terms(p.prior_T_a_b, M[:, 0], M[:, 1])
    Jst = Jm.reshape(15, 6)
    S = Jst @ P @ Jst.T
    for k in range(5):
        S[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] += C[k]
    assert st.d2() == pytest.approx(float(r.reshape(-1) @ np.linalg.solve(S, r.reshape(-1))), rel=1e-9)
    # one more pairing raises it by exactly that pairing's innovation
    before, m2 = st.d2(), st.innovations(maps, p.true_matches[5:6, 0], p.true_matches[5:6, 1])[0]
    st.add(maps, p.true_matches[5:6, 0], p.true_matches[5:6, 1])
    assert st.d2() == pytest.approx(before + m2, rel=1e-9)


def test_a_shift_along_repeated_structure_is_refused_without_a_prior_and_resolved_with_it():
    # corridor with a repeated row: a transform 10 m along the corridor matches more points (22) than the
    # truth (20); without a prior the two are incompatible rivals and the merge is refused as ambiguous
    sc = make_merge_scene(19)
    p = sc.pair
    assert sc.params["layout"] == "corridor" and sc.params["repeated"]
    cfg = mm.MatchConfig(gravity_aligned=p.gravity_aligned)
    with pytest.raises(DegenerateError, match="ambiguous"):
        mm.merge_maps(p.map_a, p.map_b, cfg)
    # the prior (within its stated 3 sigma) is joint evidence: the truth is found and accepted
    r = mm.merge_maps(p.map_a, p.map_b, cfg, prior_T_a_b=p.prior_T_a_b, prior_cov=p.prior_cov)
    assert mm.is_true_matching(r.matches, p.true_matches)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_repeated_structure_scenes_merge_truly_or_are_refused(seed):
    sc = make_merge_scene(seed, layout="corridor", repeated=True, n_common=int(10 + 5 * seed), clutter=8)
    p = sc.pair
    cfg = mm.MatchConfig(gravity_aligned=p.gravity_aligned)
    true_test = J.joint_test(
        p.map_a, p.map_b, p.true_matches, p.true_T_a_b, cfg, mode="4dof" if p.gravity_aligned else "6dof"
    )
    assert true_test.accepted, true_test.reasons
    try:
        r = mm.merge_maps(p.map_a, p.map_b, cfg)
    except DegenerateError:
        return
    assert mm.is_true_matching(r.matches, p.true_matches)


def test_prior_consistency_uses_the_prior_and_the_estimate_covariance():
    p = make_merge_scene(5, n_common=15, clutter=0).pair
    cfg = mm.MatchConfig()
    base = J.joint_test(p.map_a, p.map_b, p.true_matches, p.true_T_a_b, cfg, mode="6dof")
    cov = base.cov
    w, V = np.linalg.eigh(cov)
    e = 3.0 * np.sqrt(w[-1]) * V[:, -1]  # 3 sigma of the estimate along its weakest direction
    prior = J.retract(base.T_a_b, e, "6dof")
    P = cov / 4.0  # a prior that claims to be twice as precise as the estimate
    gate = chi2.ppf(cfg.fit_probability, 6)
    assert e @ np.linalg.solve(P, e) > gate  # the prior's covariance alone would refuse the truth
    ok = J.joint_test(
        p.map_a, p.map_b, p.true_matches, p.true_T_a_b, cfg, mode="6dof", prior_T_a_b=prior, prior_cov_left=P
    )
    assert ok.accepted and ok.prior_d2 == pytest.approx(float(e @ np.linalg.solve(P + cov, e)), rel=1e-3)
    # a prior 20 sigma (its own and the estimate's) away is refused
    far = J.retract(base.T_a_b, 20.0 * np.sqrt(w[-1] * 1.25) * V[:, -1], "6dof")
    bad = J.joint_test(
        p.map_a, p.map_b, p.true_matches, p.true_T_a_b, cfg, mode="6dof", prior_T_a_b=far, prior_cov_left=P
    )
    assert not bad.accepted and "from the prior" in bad.reasons[0]


def test_a_prior_far_outside_its_stated_covariance_never_gives_a_wrong_merge():
    p = make_merge_scene(7, n_common=20).pair
    off = p.true_T_a_b.copy()
    off[:3, 3] += off[:3, :3] @ np.array([3.0, 0.0, 0.0])  # 3 m off, stated sigma 5 cm
    tight = np.diag([np.deg2rad(0.5)] * 3 + [0.05] * 3) ** 2
    cfg = mm.MatchConfig(gravity_aligned=p.gravity_aligned)
    with pytest.raises(DegenerateError):
        mm.merge_maps(p.map_a, p.map_b, cfg, prior_T_a_b=off, prior_cov=tight)
    # the same prior with a covariance that covers its error: merged, the true matching
    loose = np.diag([np.deg2rad(3.0)] * 3 + [1.5] * 3) ** 2
    r = mm.merge_maps(p.map_a, p.map_b, cfg, prior_T_a_b=off, prior_cov=loose)
    assert mm.is_true_matching(r.matches, p.true_matches)


@pytest.mark.parametrize("seed", [1, 3, 5])
def test_merge_equals_the_oracle_on_generated_scenes(seed):
    sc = make_merge_scene(seed)
    p = sc.pair
    cfg = mm.MatchConfig(gravity_aligned=p.gravity_aligned)
    r = mm.merge_maps(p.map_a, p.map_b, cfg, prior_T_a_b=p.prior_T_a_b, prior_cov=p.prior_cov)
    assert mm.is_true_matching(r.matches, p.true_matches)
    oracle = mm.estimate_transform(p.map_a, p.map_b, p.true_matches, p.true_T_a_b, robust="none")
    rot, tr = pose_error(r.T_a_b, oracle.T_a_b)
    assert np.rad2deg(rot) < 0.05 * oracle.sigma_rot_deg and tr < 0.05 * oracle.sigma_trans_m
    assert r.joint is not None and r.joint.accepted


def test_gravity_aligned_search_is_4dof_and_finds_the_truth():
    sc = make_merge_scene(11, gravity_aligned=True, n_common=14, clutter=6)
    p = sc.pair
    T = p.true_T_a_b
    assert abs(T[2, 2] - 1.0) < 1e-12  # levelled frames: a rotation about z only
    r = mm.merge_maps(p.map_a, p.map_b, mm.MatchConfig(gravity_aligned=True))
    assert mm.is_true_matching(r.matches, p.true_matches)
    jt = r.joint
    assert jt is not None and jt.cov.shape == (4, 4)


def test_gravity_aligned_json_key(tmp_path):
    p = make_merge_scene(1, gravity_aligned=True).pair
    f = tmp_path / "g.json"
    write_mapmerge_json(f, p)
    assert json.loads(f.read_text())["gravity_aligned"] is True
    assert read_mapmerge_json(f).gravity_aligned
    doc = json.loads(f.read_text())
    doc["gravity_aligned"] = "yes"
    f.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="gravity_aligned"):
        read_mapmerge_json(f)
    doc["gravity_aligned"] = False
    doc["maps"][0]["gravity_aligned"] = True
    f.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="top level"):
        read_mapmerge_json(f)


def test_invariant_jacobians_match_finite_differences():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(4, 3))
    for mode in ("6dof", "4dof"):
        v, G = J._invariants(P, np.array([[0, 1, 2, 3]]), mode)
        num = np.zeros_like(G[0])
        for k in range(12):
            d = np.zeros(12)
            d[k] = 1e-7
            vp, _ = J._invariants(P + d.reshape(4, 3), np.array([[0, 1, 2, 3]]), mode)
            num[:, k] = (vp[0] - v[0]) / 1e-7
        assert np.allclose(G[0], num, atol=1e-5)


@pytest.mark.parametrize("mode", ["6dof", "4dof", "planar"])
def test_pair_jacobian_matches_finite_differences_of_retract(mode):
    """The linearisation of a pairing is the derivative of ``R b + t`` under :func:`retract` (numerically)."""
    p = make_merge_scene(4, n_common=10).pair
    maps = J._Maps.make(p.map_a, p.map_b, mode)
    T = p.true_T_a_b.copy()
    T[:3, 3] += [3.0, -2.0, 1.0]  # a large translation: the lever arm must not include it
    i, j = p.true_matches[:4, 0], p.true_matches[:4, 1]
    r0, Jm, _ = maps.pair_terms(T, i, j)
    npar = Jm.shape[2]
    for k in range(npar):
        x = np.zeros(npar)
        x[k] = 1e-6
        r1, _, _ = maps.pair_terms(J.retract(T, x, mode), i, j)
        # r = a - (R b + t): its derivative is minus the prediction's
        assert np.allclose(-(r1 - r0) / 1e-6, Jm[:, :, k], atol=1e-4)


def test_batched_trimmed_fit_equals_generalised_least_squares_and_drops_the_outliers():
    p = make_merge_scene(9, n_common=20).pair
    maps = J._Maps.make(p.map_a, p.map_b, "6dof")
    M = p.true_matches[:12]
    T_ref, _cov, c2 = J.gls_fit(maps, M, p.true_T_a_b)
    # the same pairings plus three wrong ones (B points paired with far A points)
    rng = np.random.default_rng(0)
    wrong = np.column_stack([rng.choice(p.map_a.n_points, 3, replace=False), p.true_matches[12:15, 1]])
    P = np.vstack([M, wrong])
    T0 = J._fit_batch(p.map_a.points[M[:, 0]][None], p.map_b.points[M[:, 1]][None], "6dof")
    T, mask, d2 = J._trimmed_batch(maps, T0, P[None, :, 0], P[None, :, 1], np.ones((1, len(P)), bool), 0.999)
    assert mask[0].tolist() == [True] * 12 + [False] * 3
    rot, tr = pose_error(T[0], T_ref)
    # far below the estimate's own 1-sigma (about 0.02 deg / 5 mm here): the same optimum
    assert np.rad2deg(rot) < 1e-4 and tr < 1e-5
    # its D^2 is the residual chi-square at the fit, as the reference GLS reports it
    assert d2[0] == pytest.approx(c2, rel=1e-4)


def test_pair_matches_equal_brute_force_and_selection_keeps_the_most_selective():
    rng = np.random.default_rng(3)
    inv_a, inv_b = rng.uniform(0, 5, (300, 2)), rng.uniform(0, 5, (400, 2))
    var_a, var_b = rng.uniform(1e-4, 0.02, (300, 2)), rng.uniform(1e-4, 0.02, (400, 2))
    for m in (1, 2):
        ka, kb = J._match_pairs(inv_a[:, :m], var_a[:, :m], inv_b[:, :m], var_b[:, :m], 9.0, 10**9)
        ok = np.all(
            (inv_a[:, None, :m] - inv_b[None, :, :m]) ** 2 <= 9.0 * (var_a[:, None, :m] + var_b[None, :, :m]), axis=2
        )
        assert sorted(zip(ka.tolist(), kb.tolist(), strict=True)) == sorted(map(tuple, np.argwhere(ok).tolist()))
    use = J._selective(inv_a[:, :1], var_a[:, :1], inv_b[:, :1], var_b[:, :1], 9.0, 2000)
    w = np.sqrt(9.0 * (var_a[:, 0] + np.median(var_b[:, 0])))
    cnt = np.array([np.sum(np.abs(inv_b[:, 0] - a) <= wi) for a, wi in zip(inv_a[:, 0], w, strict=True)])
    assert cnt[use].sum() <= 2000 and cnt[use].max() <= np.sort(cnt)[len(use)]


def test_greedy_cliques_are_maximal_cliques():
    rng = np.random.default_rng(5)
    A = rng.uniform(size=(30, 30)) < 0.3
    A = np.triu(A, 1)
    A = A | A.T
    for c in J._greedy_cliques(A, rng.uniform(size=30), 4):
        assert all(A[u, v] for u in c for v in c if u != v)
        others = [v for v in range(30) if v not in c]
        assert not any(all(A[v, u] for u in c) for v in others)  # nothing can be added


def test_masked_batch_fit_equals_umeyama_on_the_real_points():
    from calgraph.estimation.geometry import umeyama

    rng = np.random.default_rng(2)
    A = rng.normal(size=(2, 7, 3))
    B = rng.normal(size=(2, 7, 3))
    mask = np.ones((2, 7), bool)
    mask[1, 5:] = False
    T = J._fit_batch_masked(A, B, mask, "6dof")
    for h in range(2):
        ref = umeyama(A[h][mask[h]], B[h][mask[h]]).T_a_b
        assert np.allclose(T[h], ref, atol=1e-9)


@pytest.mark.slow
def test_without_a_prior_the_first_scenes_merge_truly_and_never_wrongly():
    """Seeds 0-9 of the generator (not chosen): every merge is the true matching; those with >= 10 common
    points merge (9 of them; measured 9/9, 30/37 over the first 40 seeds)."""
    ok = 0
    target = 0
    for seed in range(10):
        sc = make_merge_scene(seed)
        p = sc.pair
        target += sc.n_common >= 10
        try:
            r = mm.merge_maps(p.map_a, p.map_b, mm.MatchConfig(gravity_aligned=p.gravity_aligned))
        except DegenerateError:
            continue
        assert mm.is_true_matching(r.matches, p.true_matches), seed
        ok += sc.n_common >= 10
    assert target == 9 and ok >= 8
