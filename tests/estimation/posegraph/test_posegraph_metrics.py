"""Trajectory metrics (ATE, RPE) and marginal covariances."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from calgraph.estimation.posegraph import (
    PoseGraph,
    ate,
    marginal_covariances,
    pose_matrix,
    rpe,
    solve_posegraph,
)

# ----------------------------------------------------------------------------- metrics


def test_ate_is_zero_after_alignment_and_rpe_ignores_a_global_motion():
    rng = np.random.default_rng(3)
    gt = []
    for _ in range(20):
        q = rng.normal(size=4)
        gt.append(np.concatenate([rng.normal(size=3) * 5, q / np.linalg.norm(q)]))
    G = np.stack([pose_matrix(p) for p in gt])
    T = gtsam.Pose3(gtsam.Rot3.RzRyRx(0.3, -0.5, 1.0), [4, -2, 1]).matrix()
    E = np.einsum("ab,nbc->nac", T, G)
    assert ate(E, G, align="se3").rmse == pytest.approx(0, abs=1e-9)
    assert ate(E, G, align="none").rmse > 1
    assert rpe(E, G).rmse == pytest.approx(0, abs=1e-9)
    S = E.copy()
    S[:, :3, 3] *= 2.5
    assert ate(S, G, align="sim3").rmse == pytest.approx(0, abs=1e-9)
    assert ate(S, G, align="se3").rmse > 0.1
    # a known error on one pose: RPE sees it in the two relative motions around it
    P = G.copy()
    P[7, :3, 3] += P[7, :3, :3] @ np.array([0.3, 0, 0])
    r = rpe(P, G)
    assert r.max == pytest.approx(0.3, rel=1e-9) and r.rmse == pytest.approx(0.3 * np.sqrt(2 / 19), rel=1e-9)


def test_marginal_of_a_chain_is_the_sum_of_covariances():
    info = np.diag([100.0, 400.0, 2500.0])
    g = PoseGraph(dim=2, poses={0: np.zeros(3), 1: np.array([1.0, 0, 0])})
    g.add_edge(0, 1, [1.0, 0, 0], info)
    sol = solve_posegraph(g)
    cov = marginal_covariances(sol.problem.graph, sol.values, [1])[1]
    # pose 0 is pinned by the gauge prior (sigma 1e-6), so pose 1 carries the edge's covariance
    np.testing.assert_allclose(cov, np.linalg.inv(info), rtol=1e-6, atol=1e-10)


# ----------------------------------------------------------------------------- evo's published formulas
# Independent transcriptions of the definitions evo documents (github.com/MichaelGrupp/evo, core/sync.py,
# core/filters.py, core/metrics.py), written as plain loops; evo itself is not a dependency.


def _evo_pairs(stamps_est, stamps_ref, max_diff, offset):
    """evo's associate_trajectories(ref, est, max_diff, offset): the shorter one queries the longer by argmin."""
    te = np.asarray(stamps_est, float) + offset
    tr = np.asarray(stamps_ref, float)
    query_is_est = len(te) <= len(tr)
    q, c = (te, tr) if query_is_est else (tr, te)
    out = []
    for i, t in enumerate(q):
        d = np.abs(c - t)
        j = int(np.argmin(d))
        if d[j] <= max_diff:
            out.append((i, j, d[j]))
    return [(i, j) if query_is_est else (j, i) for i, j, _ in out], out, query_is_est


def _one_to_one(pairs_with_diff, query_is_est):
    """Brute force: per partner keep the nearest query pair (the earlier on a tie)."""
    best = {}
    for i, j, d in pairs_with_diff:
        if j not in best or d < best[j][2]:
            best[j] = (i, j, d)
    kept = sorted(best.values())
    return [(i, j) if query_is_est else (j, i) for i, j, _ in kept]


def _random_walk(rng, n, step=1.0):
    P = [np.eye(4)]
    for _ in range(n - 1):
        rv = rng.normal(scale=0.2, size=3)
        T = gtsam.Pose3(gtsam.Rot3.Expmap(rv), rng.normal(scale=step, size=3)).matrix()
        P.append(P[-1] @ T)
    return np.stack(P)


def _perturb(rng, P, sigma_t, sigma_r):
    out = P.copy()
    for k in range(len(P)):
        out[k, :3, :3] = P[k, :3, :3] @ gtsam.Rot3.Expmap(rng.normal(scale=sigma_r, size=3)).matrix()
        out[k, :3, 3] += rng.normal(scale=sigma_t, size=3)
    return out


def _evo_rpe(Q, P, pairs):
    """E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j); translation norm and rotation angle (arccos of the trace)."""
    t, r = [], []
    for i, j in pairs:
        E = np.linalg.inv(np.linalg.inv(Q[i]) @ Q[j]) @ (np.linalg.inv(P[i]) @ P[j])
        t.append(np.linalg.norm(E[:3, 3]))
        r.append(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1)))
    return np.array(t), np.array(r)


@pytest.mark.parametrize("seed", range(6))
def test_association_equals_evo_on_jittered_missing_and_offset_stamps(seed):
    from calgraph.estimation.posegraph import associate

    rng = np.random.default_rng(seed)
    # ground truth at 100 Hz, estimate at 30 Hz (rates differ, so many reference stamps stay unpaired), both with
    # 2 ms jitter, 20 % of each dropped; the estimate's clock is 3.25 s behind, or equally long trajectories
    rate_est = 30.0 if seed % 2 else 100.0
    tr = np.arange(0, 10, 0.01) + rng.uniform(-0.002, 0.002, 1000)
    te = np.arange(0, 10, 1 / rate_est) + rng.uniform(-0.002, 0.002, int(10 * rate_est)) - 3.25
    tr = np.sort(tr[rng.random(tr.size) > 0.2])
    te = np.sort(te[rng.random(te.size) > 0.2])
    if seed >= 4:  # the estimate longer than the reference: evo then queries with the reference
        tr, te = te + 3.25, tr - 3.25
    for max_diff in (0.001, 0.003, 0.01):
        ie, ir = associate(te, tr, max_diff=max_diff, offset=3.25)
        evo, with_diff, query_is_est = _evo_pairs(te, tr, max_diff, 3.25)
        expected = _one_to_one(with_diff, query_is_est)
        assert list(zip(ie.tolist(), ir.tolist(), strict=True)) == expected
        assert len(set(ie.tolist())) == len(ie) and len(set(ir.tolist())) == len(ir)
        assert np.all(np.abs(te[ie] + 3.25 - tr[ir]) <= max_diff)
        if max_diff < 0.004:  # below half the smallest spacing the matching is one to one already: evo's pairs
            assert expected == evo
    assert len(associate(te, tr, offset=3.25)[0]) > 0.5 * min(len(te), len(tr))


def test_association_hand_made_duplicates_ties_and_offsets():
    from calgraph.estimation.errors import InputError
    from calgraph.estimation.posegraph import associate

    def pairs(te, tr, **kw):
        ie, ir = associate(te, tr, **kw)
        return list(zip(ie.tolist(), ir.tolist(), strict=True))

    # duplicate estimate stamps, the reference queries (it is shorter): argmin takes the first duplicate
    assert pairs([0, 1, 1, 2], [0, 1.004, 2]) == [(0, 0), (1, 1), (3, 2)]
    # duplicate reference stamps: the first of them
    assert pairs([0, 1.003, 2], [0, 1, 1, 2]) == [(0, 0), (1, 1), (2, 3)]
    # duplicates in the query both want reference 2: one to one keeps the earlier (evo would pair both)
    assert pairs([0, 1, 1, 2], [0, 0.5, 1.002, 2, 3]) == [(0, 0), (1, 2), (3, 3)]
    # a wide max_diff: three estimate stamps want reference 0; the nearest (0.1 vs 0.09) is kept
    assert pairs([0, 0.1, 0.2], [0.09, 0.5, 0.6, 1.0], max_diff=0.2) == [(1, 0)]
    # an exact tie between two reference stamps (binary fractions): the earlier, as np.argmin
    assert pairs([1.0], [0.75, 1.25], max_diff=0.25) == [(0, 0)]
    # the max difference is inclusive (evo: diff <= max_diff); 0.25 and 0.5 are exact in binary
    assert pairs([0.0], [0.25], max_diff=0.25) == [(0, 0)]
    with pytest.raises(InputError, match="within 0.125 s"):
        associate([0.0], [0.25], max_diff=0.125)
    # the offset is added to the estimate's stamps (evo's --t_offset)
    assert pairs([0, 1, 2], [10, 11, 12], offset=10) == [(0, 0), (1, 1), (2, 2)]
    with pytest.raises(InputError, match="no timestamps .* match within 0.01 s"):
        associate([0, 1, 2], [10, 11, 12])
    with pytest.raises(InputError, match="estimate timestamps decrease at pose 2"):
        associate([0, 2, 1], [0, 1, 2])
    with pytest.raises(InputError, match="ground_truth timestamps decrease at pose 1"):
        associate([0, 1], [1, 0])


def _brute_force_alignment(G, E, with_scale, rng):
    """min over (rotation vector, t, log s) of sum ||g - (s R e + t)||^2 by local searches from many starts."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    def res(x):
        s = np.exp(x[6]) if with_scale else 1.0
        return (G - (s * E @ Rotation.from_rotvec(x[:3]).as_matrix().T + x[3:6])).ravel()

    best = None
    for _ in range(30):
        x0 = np.concatenate([Rotation.random(random_state=rng.integers(1 << 31)).as_rotvec(), np.zeros(3), [0.0]])
        sol = least_squares(res, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
        if best is None or sol.cost < best.cost:
            best = sol
    return best


@pytest.mark.parametrize("align", ["se3", "sim3"])
def test_ate_is_evo_formula_and_umeyama_is_the_brute_force_minimum(align):
    from scipy.spatial.transform import Rotation

    from calgraph.estimation.posegraph import alignment

    rng = np.random.default_rng(11)
    G = _random_walk(rng, 40)
    T = gtsam.Pose3(gtsam.Rot3.RzRyRx(0.7, -0.2, 2.5), [3, -1, 4]).matrix()
    E = _perturb(rng, np.einsum("ab,nbc->nac", T, G), 0.2, 0.02)
    E[:, :3, 3] *= 0.37 if align == "sim3" else 1.0
    result = ate(E, G, align=align)
    # evo's ATE: sqrt(mean ||t_ref_i - (s R t_est_i + t)||^2) with the returned alignment
    R, t, s = result.T_gt_est[:3, :3], result.T_gt_est[:3, 3], result.scale
    err = G[:, :3, 3] - (s * E[:, :3, 3] @ R.T + t)
    assert result.rmse == pytest.approx(np.sqrt(np.mean(np.sum(err**2, axis=1))), rel=1e-12)
    assert result.count == 40
    # the alignment is the global least-squares optimum: a brute-force search finds no lower cost, and the same one
    bf = _brute_force_alignment(G[:, :3, 3], E[:, :3, 3], align == "sim3", rng)
    assert np.sqrt(2 * bf.cost / 40) == pytest.approx(result.rmse, rel=1e-9)
    np.testing.assert_allclose(Rotation.from_rotvec(bf.x[:3]).as_matrix(), R, atol=1e-7)
    np.testing.assert_allclose(bf.x[3:6], t, atol=1e-6)
    assert s == pytest.approx(np.exp(bf.x[6]) if align == "sim3" else 1.0, rel=1e-8)
    T2, s2 = alignment(E, G, align=align)
    np.testing.assert_array_equal(T2, result.T_gt_est)
    assert s2 == s
    # none: the raw positions
    raw = np.linalg.norm(G[:, :3, 3] - E[:, :3, 3], axis=1)
    assert ate(E, G, align="none").rmse == pytest.approx(np.sqrt(np.mean(raw**2)), rel=1e-12)


def test_rpe_in_frames_equals_evo_consecutive_and_all_pairs():
    from calgraph.estimation.posegraph import relative_pairs

    rng = np.random.default_rng(5)
    G = _random_walk(rng, 31)
    E = _perturb(rng, G, 0.05, 0.01)
    for delta in (1, 3, 7):
        consecutive = [(i, i + delta) for i in range(0, 31 - delta, delta)]  # evo: ids 0, d, 2d, ...; zip(ids, ids[1:])
        everything = [(i, i + delta) for i in range(31 - delta)]
        assert relative_pairs(E, delta) == consecutive
        assert relative_pairs(E, delta, all_pairs=True) == everything
        for pairs, all_pairs in ((consecutive, False), (everything, True)):
            t, r = _evo_rpe(G, E, pairs)
            res = rpe(E, G, delta=delta, all_pairs=all_pairs)
            assert res.count == len(pairs)
            assert res.rmse == pytest.approx(np.sqrt(np.mean(t**2)), rel=1e-12)
            assert (res.mean, res.median, res.max) == pytest.approx((t.mean(), np.median(t), t.max()), rel=1e-12)
            assert res.rot_rmse_rad == pytest.approx(np.sqrt(np.mean(r**2)), rel=1e-9)
    # 30 poses: the last consecutive pair of delta 7 is (21, 28); pose 30 is in no pair, as in evo
    assert relative_pairs(E, 7)[-1] == (21, 28)


def test_rpe_pairs_in_metres_follow_evo_path_rules_on_hand_made_positions():
    from calgraph.estimation.posegraph import relative_pairs

    # positions along x, in quarters of a metre (exact in binary): steps 0.25 0.5 0.75 0.5 0.5 0.75 0.25 1
    x = [0, 0.25, 0.75, 1.5, 2, 2.5, 3.25, 3.5, 4.5]
    P = np.tile(np.eye(4), (len(x), 1, 1))
    P[:, 0, 3] = x
    # consecutive: the path since the last chosen pose first reaches delta (the first choice is not pose 0)
    assert relative_pairs(P, 1.0, unit="m") == [(3, 5), (5, 7), (7, 8)]
    assert relative_pairs(P, 0.5, unit="m") == [(2, 3), (3, 4), (4, 5), (5, 6), (6, 8)]
    # all pairs: from each i the j whose path length from i is nearest delta, within 10 % of it
    assert relative_pairs(P, 0.5, unit="m", all_pairs=True) == [(1, 2), (3, 4), (4, 5)]
    assert relative_pairs(P, 1.25, unit="m", all_pairs=True) == [(1, 3), (2, 4), (4, 6), (6, 8)]
    # a path doubling back counts its length, not the displacement
    P2 = np.tile(np.eye(4), (5, 1, 1))
    P2[:, 0, 3] = [0, 1, 0, 1, 0]
    assert relative_pairs(P2, 2.0, unit="m") == [(2, 4)]
    # RPE over metre pairs: evo's formula on those pairs
    rng = np.random.default_rng(8)
    G = _random_walk(rng, 60, step=0.5)
    E = _perturb(rng, G, 0.03, 0.01)
    for all_pairs in (False, True):
        pairs = relative_pairs(E, 2.0, unit="m", all_pairs=all_pairs)
        assert len(pairs) > 5
        t, r = _evo_rpe(G, E, pairs)
        res = rpe(E, G, delta=2.0, delta_unit="m", all_pairs=all_pairs)
        assert res.rmse == pytest.approx(np.sqrt(np.mean(t**2)), rel=1e-12) and res.count == len(pairs)


def test_scale_corrected_rpe_scales_the_estimate_by_the_sim3_optimum():
    rng = np.random.default_rng(21)
    G = _random_walk(rng, 50)
    T = gtsam.Pose3(gtsam.Rot3.RzRyRx(-0.4, 0.9, 0.1), [1, 2, -3]).matrix()
    E = _perturb(rng, np.einsum("ab,nbc->nac", T, G), 0.02, 0.005)
    E[:, :3, 3] *= 0.25  # a monocular estimate: a quarter of the true scale
    plain = rpe(E, G)
    corrected = rpe(E, G, correct_scale=True)
    bf = _brute_force_alignment(G[:, :3, 3], E[:, :3, 3], True, rng)
    s = np.exp(bf.x[6])
    assert corrected.scale == pytest.approx(s, rel=1e-8) and corrected.scale == pytest.approx(4.0, rel=0.01)
    S = E.copy()
    S[:, :3, 3] *= s
    t, r = _evo_rpe(G, S, [(i, i + 1) for i in range(49)])
    assert corrected.rmse == pytest.approx(np.sqrt(np.mean(t**2)), rel=1e-7)
    assert corrected.rot_rmse_rad == pytest.approx(plain.rot_rmse_rad, rel=1e-12)  # scale leaves rotations alone
    assert corrected.rmse < 0.1 < 0.5 < plain.rmse
    # metre pairs are measured on the scaled estimate: delta 4 m needs about 4 true metres, not 16
    pairs_scaled = rpe(E, G, delta=4.0, delta_unit="m", correct_scale=True).count
    from calgraph.estimation.posegraph import relative_pairs

    assert pairs_scaled == len(relative_pairs(S, 4.0, unit="m"))
    assert pairs_scaled > len(relative_pairs(E, 4.0, unit="m"))


def test_metric_inputs_are_checked():
    from calgraph.estimation.errors import InputError

    G = np.tile(np.eye(4), (5, 1, 1))
    with pytest.raises(InputError, match="pair them first"):
        ate(G[:4], G)
    with pytest.raises(InputError, match="positive integer"):
        rpe(G, G, delta=1.5)
    with pytest.raises(InputError, match="no pose pairs 10 frames apart in 5 poses"):
        rpe(G, G, delta=10)
    with pytest.raises(InputError, match="unknown delta unit"):
        rpe(G, G, delta_unit="km")
