"""Mountain method, subtractive clustering and FCM estimators against brute-force and closed-form references."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from mountain_brute import brute_mountain, dist

from calgraph.estimation.errors import InputError
from calgraph.perception.mountain import (
    FuzzyCMeans,
    MountainClustering,
    SubtractiveClustering,
    fcm_memberships,
    fcm_objective,
)


def brute_mountain_method(points, nodes, alpha, beta, p, q, k):
    """Yager & Filev eqs. (1)-(2) with plain loops; ties: lowest node index (strictly greater wins)."""
    M = brute_mountain(points, nodes, alpha, p, q)
    centres, peaks = [], []
    for _ in range(k):
        best = 0
        for i in range(1, len(M)):
            if M[i] > M[best]:
                best = i
        centres.append(nodes[best])
        peaks.append(M[best])
        M = [max(M[i] - peaks[-1] * math.exp(-beta * dist(nodes[best], nodes[i], p) ** q), 0.0) for i in range(len(M))]
    return np.array(centres), np.array(peaks)


#: Ten points in [0, 1]^2. The coordinates of the paper's example could not be found in the
#: stored literature, so these were constructed: six points around (0.8, 0.4), four around (0.4, 0.8).
TEN_POINTS = np.array(
    [
        [0.78, 0.36],
        [0.84, 0.42],
        [0.76, 0.45],
        [0.86, 0.35],
        [0.80, 0.40],
        [0.72, 0.38],
        [0.36, 0.82],
        [0.44, 0.77],
        [0.41, 0.86],
        [0.37, 0.75],
    ]
)


def test_worked_example_ten_points_6x6_grid_alpha_beta_5_4():
    """The setting of Yager & Filev's worked example (10 points, 6 x 6 grid on [0,1]^2, alpha = beta = 5.4).

    The paper's 10 points were not available, so the expected centres come from an independent
    brute-force run of eqs. (1)-(2) (plain loops) on constructed points; the first two centres
    are the paper's (0.8, 0.4) then (0.4, 0.8).
    """
    model = MountainClustering(6, bounds=[[0, 1], [0, 1]], alpha=5.4, beta=5.4, delta=None, max_centers=3)
    model.fit(TEN_POINTS)
    nodes = [tuple(n) for n in itertools.product(np.linspace(0, 1, 6), repeat=2)]
    centres, peaks = brute_mountain_method(TEN_POINTS.tolist(), nodes, 5.4, 5.4, 2, 1, 3)
    np.testing.assert_allclose(model.cluster_centers_[:2], [[0.8, 0.4], [0.4, 0.8]], atol=1e-15)
    np.testing.assert_allclose(model.cluster_centers_, centres, atol=1e-15)
    np.testing.assert_allclose(model.peaks_, peaks, rtol=1e-12)
    # the mountain before step 2 is M_1 destroyed at the first centre, eq. (2), node by node
    M1, M2 = model.mountains_[0], model.mountains_[1]
    i1 = np.unravel_index(model.center_indices_[0], M1.shape)
    for i, j in itertools.product(range(6), repeat=2):
        d = math.hypot(model.grid_axes_[0][i] - model.grid_axes_[0][i1[0]], model.grid_axes_[1][j] - 0.4)
        assert M2[i, j] == pytest.approx(
            max(M1[i, j] - model.peaks_[0] * math.exp(-5.4 * d), 0.0), rel=1e-12, abs=1e-14
        )


def test_result_does_not_depend_on_point_order():
    rng = np.random.default_rng(6)
    X = np.vstack([rng.normal(c, 0.05, (150, 2)) for c in ([0.2, 0.2], [0.8, 0.3], [0.5, 0.8])])
    a = MountainClustering(15, delta=None, max_centers=4).fit(X)
    b = MountainClustering(15, delta=None, max_centers=4).fit(X[rng.permutation(len(X))])
    np.testing.assert_array_equal(a.cluster_centers_, b.cluster_centers_)
    np.testing.assert_allclose(a.peaks_, b.peaks_, rtol=1e-12)


def test_exact_ties_go_to_the_lowest_node_index_whatever_the_point_order():
    """Two mirror-image blobs: M(N) ties exactly between mirror nodes; the lexicographically smaller wins."""
    rng = np.random.default_rng(7)
    half = rng.normal([0.25, 0.5], 0.05, (50, 2))
    X = np.vstack([half, np.column_stack([1.0 - half[:, 0], half[:, 1]])])
    bounds = [[0, 1], [0, 1]]
    for perm in (np.arange(100), rng.permutation(100), rng.permutation(100)):
        m = MountainClustering(11, bounds=bounds, alpha=8.0, beta=8.0, delta=None, max_centers=2).fit(X[perm])
        assert m.cluster_centers_[0, 0] < 0.5 < m.cluster_centers_[1, 0]
        assert m.cluster_centers_[0, 1] == m.cluster_centers_[1, 1]
        assert m.cluster_centers_[0, 0] == pytest.approx(1.0 - m.cluster_centers_[1, 0], abs=1e-15)


def test_delta_stops_at_the_first_peak_ratio_above_delta():
    rng = np.random.default_rng(8)
    X = np.vstack([rng.normal(c, 0.03, (n, 2)) for c, n in (([0.2, 0.2], 300), ([0.8, 0.8], 150), ([0.8, 0.2], 40))])
    full = MountainClustering(20, alpha=20.0, beta=10.0, delta=None, max_centers=3).fit(X)
    ratios = full.peaks_[0] / full.peaks_
    delta = 0.5 * (ratios[1] + ratios[2])  # admits the second centre, not the third
    m = MountainClustering(20, alpha=20.0, beta=10.0, delta=delta, max_centers=10).fit(X)
    assert len(m.cluster_centers_) == 2 and m.stop_reason_ == "delta"
    np.testing.assert_array_equal(m.cluster_centers_, full.cluster_centers_[:2])


def test_candidate_set_equals_grid_when_the_candidates_are_the_grid_nodes():
    rng = np.random.default_rng(9)
    X = rng.random((200, 2))
    g = MountainClustering(8, alpha=5.0, beta=5.0, delta=None, max_centers=3).fit(X)
    c = MountainClustering(candidates=g.nodes_, alpha=5.0, beta=5.0, delta=None, max_centers=3).fit(X)
    np.testing.assert_array_equal(g.cluster_centers_, c.cluster_centers_)
    np.testing.assert_allclose(g.peaks_, c.peaks_, rtol=1e-12)


# ----------------------------------------------------------------------------- FCM


def test_fcm_memberships_and_objective_match_the_formula():
    rng = np.random.default_rng(11)
    X = rng.random((40, 3))
    V = rng.random((4, 3))
    m = 2.3
    U = fcm_memberships(X, V, m)
    for k in range(40):
        d = [math.dist(X[k], v) for v in V]
        for i in range(4):
            assert U[k, i] == pytest.approx(1.0 / sum((d[i] / d[j]) ** (2 / (m - 1)) for j in range(4)), rel=1e-12)
    J = sum(U[k, i] ** m * math.dist(X[k], V[i]) ** 2 for k in range(40) for i in range(4))
    assert fcm_objective(X, V, U, m) == pytest.approx(J, rel=1e-12)


def test_fcm_point_on_a_centre_belongs_to_it():
    X = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.1]])
    U = fcm_memberships(X, np.array([[0.0, 0.0], [1.0, 0.0]]))
    np.testing.assert_array_equal(U[:2], [[1.0, 0.0], [0.0, 1.0]])
    assert U[2].sum() == pytest.approx(1.0)


@pytest.mark.parametrize("init", ["random", "mountain"])
def test_fcm_objective_decreases_and_the_centres_are_stationary(init):
    rng = np.random.default_rng(12)
    X = np.vstack([rng.normal(c, 0.07, (100, 2)) for c in ([0.2, 0.2], [0.8, 0.3], [0.5, 0.8])])
    start = "random" if init == "random" else MountainClustering(12, delta=None, max_centers=3).fit(X).cluster_centers_
    f = FuzzyCMeans(3, init=start, tol=1e-10, max_iter=500, seed=3).fit(X)
    assert np.all(np.diff(f.objective_) <= 1e-12 * f.objective_[0])
    # at convergence V = sum u^m x / sum u^m with u from V (the FCM fixed point)
    U = fcm_memberships(X, f.cluster_centers_)
    V = (U**2).T @ X / (U**2).sum(axis=0)[:, None]
    np.testing.assert_allclose(V, f.cluster_centers_, atol=1e-7)
    truth = np.array([[0.2, 0.2], [0.8, 0.3], [0.5, 0.8]])
    assert np.linalg.norm(truth[:, None] - f.cluster_centers_[None], axis=2).min(axis=1).max() < 0.03


# ----------------------------------------------------------------------------- subtractive clustering


def test_subtractive_finds_well_separated_blob_centres_in_6d():
    rng = np.random.default_rng(13)
    truth = np.array([np.eye(6)[i] * 0.8 + 0.1 for i in range(4)])
    X = np.vstack([rng.normal(c, 0.03, (80, 6)) for c in truth])
    model = SubtractiveClustering(ra=0.5).fit(X)
    assert len(model.cluster_centers_) == 4
    d = np.linalg.norm(truth[:, None] - model.cluster_centers_[None], axis=2)
    assert d.min(axis=1).max() < 0.1  # a data point near each blob's centre
    assert np.all(np.diff(model.potentials_) <= 0)
    # the potential is Chiu's sum of Gaussians with a = 4 / ra^2 in the normalised box
    Z = (X - X.min(axis=0)) / (X.max(axis=0) - X.min(axis=0))
    i = model.center_indices_[0]
    assert model.potential_[i] == pytest.approx(np.exp(-16.0 * ((Z - Z[i]) ** 2).sum(axis=1)).sum(), rel=1e-12)


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "kwargs,X,field",
    [
        ({}, np.zeros((0, 2)), "points"),
        ({}, np.array([[0.0, 1.0], [np.nan, 0.0]]), "points"),
        ({"alpha": 0.0}, np.random.default_rng(0).random((10, 2)), "alpha"),
        ({"alpha": 1.0, "beta": -1.0}, np.random.default_rng(0).random((10, 2)), "beta"),
        ({"bounds": [[0, 1], [1, 0]]}, np.random.default_rng(0).random((10, 2)), "bounds"),
        ({"bounds": [[0, 1]]}, np.random.default_rng(0).random((10, 2)), "bounds"),
        ({"p": 3}, np.random.default_rng(0).random((10, 2)), "norm"),
    ],
)
def test_bad_input_raises_named_errors(kwargs, X, field):
    with pytest.raises(InputError) as exc:
        MountainClustering(5, **kwargs).fit(X)
    assert exc.value.field == field


def brute_subtractive(Z, ra, rb, up, lo):
    """Chiu (1994) with plain loops on normalised data Z: potentials, revision, accept/reject rules."""
    n = len(Z)
    P = [sum(math.exp(-4.0 / ra**2 * math.dist(Z[i], Z[j]) ** 2) for j in range(n)) for i in range(n)]
    chosen, first = [], None
    while True:
        i = max(range(n), key=lambda k: (P[k], -k))  # highest potential, lowest index on ties
        pk = P[i]
        if pk <= 0:
            break
        first = pk if first is None else first
        if pk > up * first:
            ok = True
        elif pk < lo * first:
            break
        else:
            dmin = min((math.dist(Z[i], Z[c]) for c in chosen), default=math.inf)
            ok = dmin / ra + pk / first >= 1.0
        if not ok:
            P[i] = 0.0
            continue
        chosen.append(i)
        P = [P[k] - pk * math.exp(-4.0 / rb**2 * math.dist(Z[k], Z[i]) ** 2) for k in range(n)]
        P[i] = 0.0
    return chosen


def test_subtractive_accept_reject_rules_match_a_brute_force_run():
    rng = np.random.default_rng(14)
    X = np.vstack([rng.normal(c, 0.08, (n, 2)) for c, n in (([0.2, 0.2], 40), ([0.7, 0.3], 25), ([0.5, 0.8], 12))])
    X = np.vstack([X, rng.random((15, 2))])
    Z = (X - X.min(axis=0)) / (X.max(axis=0) - X.min(axis=0))
    for ra in (0.25, 0.4):
        model = SubtractiveClustering(ra=ra).fit(X)
        ref = brute_subtractive(Z.tolist(), ra, 1.5 * ra, 0.5, 0.15)
        assert model.center_indices_.tolist() == ref
        assert len(ref) >= 2
