import json
from dataclasses import replace

import numpy as np
import pytest

from calgraph.datasets.gtsam_data import gtsam_data_dir
from calgraph.datasets.localmap import LocalMap, MapPair, write_mapmerge_json
from calgraph.datasets.mapmerge_synth import camera_pose, make_scene
from calgraph.estimation import mapmerge as mm
from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import pose_error, umeyama
from calgraph.estimation.state.rerun_sink import read_entity_rows


@pytest.fixture(scope="module")
def noisy_scene():
    return make_scene(1)


def test_batched_kabsch_equals_umeyama():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(20, 3, 3))
    B = rng.normal(size=(20, 3, 3))
    T = mm._kabsch_batch(A, B)
    for h in range(20):
        assert np.allclose(T[h], umeyama(A[h], B[h]).T_a_b, atol=1e-10)


@pytest.mark.parametrize("use_prior", [False, True])
def test_noise_free_scene_recovers_transform_and_true_matching(use_prior):
    p = make_scene(4, noise=False)
    r = mm.merge_maps(p.map_a, p.map_b, prior_T_a_b=p.prior_T_a_b if use_prior else None)
    assert mm.is_true_matching(r.matches, p.true_matches)
    rot, tr = pose_error(r.T_a_b, p.true_T_a_b)
    assert rot < 1e-8 and tr < 1e-8


def test_noisy_scene_true_matching_and_accuracy(noisy_scene):
    p = noisy_scene
    r = mm.merge_maps(p.map_a, p.map_b)
    assert mm.is_true_matching(r.matches, p.true_matches)
    rot, tr = pose_error(r.T_a_b, p.true_T_a_b)
    # within 4 sigma of the reported marginal covariance
    assert np.rad2deg(rot) < 4 * r.estimate.sigma_rot_deg * np.sqrt(3)
    assert tr < 4 * r.estimate.sigma_trans_m * np.sqrt(3)


def test_factor_graph_equals_casadi_optimum(noisy_scene):
    p = noisy_scene
    m = mm.match_maps(p.map_a, p.map_b)
    T0 = m.T_a_b @ np.array([[1, -0.01, 0, 0.05], [0.01, 1, 0, -0.03], [0, 0, 1, 0.02], [0, 0, 0, 1.0]])
    T0[:3, :3] = np.linalg.svd(T0[:3, :3])[0] @ np.linalg.svd(T0[:3, :3])[2]
    for robust in ("huber", "none"):
        est = mm.estimate_transform(p.map_a, p.map_b, m.matches, T0, robust=robust)
        c = mm.cross_check_casadi(p.map_a, p.map_b, m.matches, est, T0)
        assert c["rot_diff_deg"] < 1e-6 and c["trans_diff_m"] < 1e-7 and c["landmark_diff_m"] < 1e-6
        assert c["cost_casadi"] == pytest.approx(c["cost_gtsam"], rel=1e-6)


def test_marginal_rotation_sigma_agrees_with_gls_information(noisy_scene):
    p = noisy_scene
    M = p.true_matches
    est = mm.estimate_transform(p.map_a, p.map_b, M, p.true_T_a_b, robust="none")
    i, j = M[:, 0], M[:, 1]
    _, cov, _ = mm._gls_refine(
        est.T_a_b,
        p.map_a.points[i],
        p.map_b.points[j],
        p.map_a.covariances()[i],
        p.map_b.covariances()[j],
        False,
        iterations=0,
    )
    # a left rotation perturbation is R times the right one: same eigenvalues
    assert np.sqrt(np.linalg.eigvalsh(cov[:3, :3])[-1]) == pytest.approx(np.deg2rad(est.sigma_rot_deg), rel=0.02)


def test_covariance_weighting_beats_unweighted_umeyama():
    err_fg, err_un = [], []
    for seed in range(6):
        p = make_scene(seed)
        a = p.map_a.points[p.true_matches[:, 0]]
        b = p.map_b.points[p.true_matches[:, 1]]
        est = mm.estimate_transform(p.map_a, p.map_b, p.true_matches, umeyama(a, b).T_a_b, robust="none")
        err_fg.append(pose_error(est.T_a_b, p.true_T_a_b)[0])
        err_un.append(pose_error(umeyama(a, b).T_a_b, p.true_T_a_b)[0])
    assert np.median(err_fg) < 0.5 * np.median(err_un)
    assert sum(f < u for f, u in zip(err_fg, err_un, strict=True)) >= 5


def test_merged_map_keeps_every_point_with_provenance(noisy_scene):
    p = noisy_scene
    r = mm.merge_maps(p.map_a, p.map_b)
    mg = r.merged
    n_a, n_b, n_m = p.map_a.n_points, p.map_b.n_points, len(r.matches)
    assert len(mg.points) == n_a + n_b - n_m and mg.n_common == n_m
    assert sorted(mg.from_a[mg.from_a >= 0].tolist()) == list(range(n_a))
    assert sorted(mg.from_b[mg.from_b >= 0].tolist()) == list(range(n_b))
    T = r.T_a_b
    for k in range(len(mg.points)):
        i, j = mg.from_a[k], mg.from_b[k]
        if i >= 0 and j < 0:
            assert np.allclose(mg.points[k], p.map_a.points[i])
        if j >= 0 and i < 0:
            assert np.allclose(mg.points[k], T[:3, :3] @ p.map_b.points[j] + T[:3, 3])
        if i >= 0 and j >= 0:  # fused: more certain than either source
            Ca = p.map_a.covariances()[i]
            assert np.all(np.linalg.eigvalsh(Ca - mg.covariances[k]) > -1e-15)
    # information-weighted fusion is what the factor graph's landmarks are (given T)
    fused = mm.fuse_maps(p.map_a, p.map_b, T, r.matches)
    common = (fused.from_a >= 0) & (fused.from_b >= 0)
    assert np.abs(fused.points[common] - mg.points[common]).max() < 2e-3


def test_freedom_from_success_closed_form():
    g = np.array([0.1, 0.2, 0.4, 0.8, 1.6, 3.2])
    assert mm.freedom_from_success(g, [0, 1, 1, 1, 0, 1]) == ((0.2, 0.8), pytest.approx(4.0))
    assert mm.freedom_from_success(g, [0, 0, 0, 0, 0, 0]) == (None, 0.0)
    assert mm.freedom_from_success(g, [1, 1, 1, 1, 1, 1])[1] == pytest.approx(32.0)


@pytest.mark.parametrize("final", ["threshold", "gate"])
def test_sweep_equals_brute_force_sweep(final):
    p = make_scene(2, n_points=150)
    grid = np.geomspace(0.02, 3.0, 7)
    cfg = mm.MatchConfig(final=final, evaluation="gradual", threshold="variable")
    sw = mm.threshold_sweep(p.map_a, p.map_b, p.true_matches, cfg, eps_grid_m=grid)
    brute = []
    for eps in grid:
        try:
            m = mm.match_maps(p.map_a, p.map_b, replace(cfg, eps0_m=float(eps)))
            brute.append(mm.is_true_matching(m.matches, p.true_matches))
        except DegenerateError:
            brute.append(False)
    assert sw.success.tolist() == brute
    assert any(brute)
    assert (sw.threshold_range_m, sw.freedom) == mm.freedom_from_success(grid, brute)


def test_overlap_masks_under_true_transform_cover_the_common_points(noisy_scene):
    p = noisy_scene
    in_a, in_b = mm.overlap_masks(p.map_a, p.map_b, p.true_T_a_b)
    assert np.all(in_a[p.true_matches[:, 0]]) and np.all(in_b[p.true_matches[:, 1]])
    assert np.count_nonzero(in_a) < p.map_a.n_points


def _shifted(m: LocalMap, dx: float) -> LocalMap:
    T = np.eye(4)
    T[0, 3] = dx
    return replace(m, points=m.points + [dx, 0, 0], view_points=np.einsum("ij,njk->nik", T, m.view_points))


def test_no_overlap_is_a_named_error():
    p = make_scene(0)
    far_b = _shifted(p.map_b, 500.0)  # B's points and view points moved far away; T_a_b truth = identity prior
    with pytest.raises(DegenerateError, match="overlap"):
        mm.merge_maps(p.map_a, far_b, prior_T_a_b=np.eye(4))
    rng = np.random.default_rng(0)
    # unrelated random maps without a prior: no consistent common points
    V = np.stack([camera_pose([0, 0, 0], 0.0)])
    pts = rng.uniform([-3, -2, 2], [3, 2, 7], (30, 3))
    ma = LocalMap(pts, np.zeros(30, dtype=np.int64), V, np.array([90.0, 70]), np.array([0.5, 8.0]))
    mb = replace(ma, points=rng.uniform([-3, -2, 2], [3, 2, 7], (30, 3)))
    with pytest.raises(DegenerateError):
        mm.merge_maps(ma, mb, mm.MatchConfig(final="threshold", eps0_m=0.01, threshold="fixed"))


def test_too_few_and_collinear_common_points_are_named_errors(noisy_scene):
    p = noisy_scene
    with pytest.raises(DegenerateError, match="too few"):
        mm.estimate_transform(p.map_a, p.map_b, p.true_matches[:2], p.true_T_a_b)
    V = np.stack([camera_pose([0, 0, 0], 0.0)])
    line = np.column_stack([np.linspace(-1, 1, 6), np.zeros(6), np.full(6, 4.0)])
    ma = LocalMap(line, np.zeros(6, dtype=np.int64), V, np.array([90.0, 70]), np.array([0.5, 8.0]))
    with pytest.raises(DegenerateError, match="collinear"):
        mm.estimate_transform(ma, ma, np.column_stack([np.arange(6), np.arange(6)]), np.eye(4))
    with pytest.raises(DegenerateError):
        mm.merge_maps(ma, ma)


def test_nan_and_bad_settings_are_input_errors(noisy_scene):
    p = noisy_scene
    bad = replace(p.map_a, points=np.where(np.arange(p.map_a.n_points)[:, None] == 3, np.nan, p.map_a.points))
    with pytest.raises(InputError, match="NaN"):
        mm.merge_maps(bad, p.map_b)
    with pytest.raises(InputError, match="--evaluation"):
        mm.merge_maps(p.map_a, p.map_b, mm.MatchConfig(evaluation="soft"))
    with pytest.raises(InputError, match="--eps0"):
        mm.merge_maps(p.map_a, p.map_b, mm.MatchConfig(eps0_m=-1.0))


def test_cli_json_recording_and_exit_codes(cli, tmp_path, noisy_scene):
    f = tmp_path / "maps.json"
    write_mapmerge_json(f, noisy_scene)
    out = tmp_path / "mm.rrd"
    r = cli("mapmerge", "--input", str(f), "--cross-check", "--out", str(out), "--json")
    assert r.code == 0, r.stderr
    j = r.json
    assert np.array(j["T_a_b"]).shape == (4, 4)
    got = {tuple(m) for m in j["matches"]}
    assert got == {tuple(m) for m in noisy_scene.true_matches.tolist()}
    assert j["sigma_rot_deg"] > 0 and j["sigma_trans_m"] > 0
    assert j["cross_check"]["rot_diff_deg"] < 1e-6
    rows = read_entity_rows(out)
    for e in (
        "/mapmerge/map_a/points",
        "/mapmerge/map_b/view_fields",
        "/mapmerge/matches",
        "/mapmerge/overlap",
        "/mapmerge/merged/covariances",
        "/mapmerge/merged/points",
    ):
        assert rows.get(e, 0) >= 1, e
    # NaN in the file: exit 2; degenerate (collinear) maps: exit 3
    d = json.loads(f.read_text())
    d["maps"][0]["points"][0][0] = None
    (tmp_path / "nan.json").write_text(json.dumps(d))
    assert cli("mapmerge", "--input", str(tmp_path / "nan.json"), "--json").code == 2
    line = {
        "points": [[x, 0.0, 4.0] for x in np.linspace(-1, 1, 6)],
        "point_view": [0] * 6,
        "view_points": [np.eye(4).tolist()],
        "fov_deg": [90, 70],
        "range_m": [0.5, 8],
    }
    (tmp_path / "line.json").write_text(json.dumps({"maps": [line, line]}))
    r = cli("mapmerge", "--input", str(tmp_path / "line.json"), "--json")
    assert r.code == 3 and "error" in r.json
    assert cli("mapmerge", "--dataset", "nonexistent").code == 2


def test_cli_sweep_reports_freedom(cli):
    r = cli("mapmerge", "--dataset", "mapmerge_rooms", "--scene-seed", "2", "--sweep", "--json")
    assert r.code == 0, r.stderr
    j = r.json
    lo, hi = j["threshold_range_m"]
    assert j["freedom_of_threshold"] == pytest.approx(hi / lo) and hi > lo


@pytest.mark.skipif(
    gtsam_data_dir() is None or not (gtsam_data_dir() / "victoriaPark_reduced_1k.g2o").exists(),
    reason="gtsam Data/ not shipped",
)
def test_victoria_park_split_planar_merge():
    from calgraph import datasets

    p: MapPair = datasets.load("victoria_split")
    assert p.map_a.planar and p.map_b.planar and len(p.true_matches) >= 10
    r = mm.merge_maps(p.map_a, p.map_b)  # the odometry prior is far off (drift); search without it
    assert mm.is_true_matching(r.matches, p.true_matches)
    rot, tr = pose_error(r.T_a_b, p.true_T_a_b)
    assert np.rad2deg(rot) < 1.0 and tr < 0.5
    assert r.estimate.covariance.shape == (3, 3)
    est = r.estimate
    c = mm.cross_check_casadi(p.map_a, p.map_b, r.matches, est, r.matching.T_a_b)
    assert c["rot_diff_deg"] < 1e-6 and c["trans_diff_m"] < 1e-6


def test_evaluation_functions_and_variable_threshold_closed_form():
    d = np.array([0.0, 0.1, 0.2, 0.3, 0.5])
    eps = np.full(5, 0.3)
    ov = np.array([True, True, True, True, False])
    fixed = mm._pair_values(mm.MatchConfig(evaluation="fixed", search="all"), d, eps, ov)
    gradual = mm._pair_values(mm.MatchConfig(evaluation="gradual", search="all"), d, eps, ov)
    assert fixed.tolist() == [1.0, 1.0, 1.0, 0.0, 0.0]
    assert np.allclose(gradual, [1.0, 1 - 1 / 9, 1 - 4 / 9, 0.0, 0.0])
    in_overlap = mm._pair_values(mm.MatchConfig(evaluation="fixed", search="overlap"), d, np.full(5, 1.0), ov)
    assert in_overlap.tolist() == [1.0, 1.0, 1.0, 1.0, 0.0]
    cfg = mm.MatchConfig(threshold="variable", r0_m=4.0)
    # both points at r0: factor 1; both at 2 r0: factor 4 (depth sigma grows with r^2)
    assert np.allclose(mm._threshold_factor(cfg, np.array([4.0, 8.0]), np.array([4.0, 8.0])), [1.0, 4.0])
    assert np.allclose(mm._threshold_factor(replace(cfg, threshold="fixed"), np.array([8.0]), np.array([2.0])), 1.0)


def test_shifted_match_along_repeated_structure_is_refused():
    # seed 19: the best hypothesis explains only a fifth of its own overlap (pillars every 1.5 m)
    p = make_scene(19, clutter=10, repeated=True)
    m = mm.match_maps(p.map_a, p.map_b)
    assert pose_error(m.T_a_b, p.true_T_a_b)[0] > np.deg2rad(10)  # the search alone is fooled
    with pytest.raises(DegenerateError, match="ambiguous"):
        mm.merge_maps(p.map_a, p.map_b)


def test_an_estimate_outside_the_prior_gate_is_refused(noisy_scene):
    p = noisy_scene
    free = mm.merge_maps(p.map_a, p.map_b)
    rot, tr = pose_error(free.T_a_b, p.true_T_a_b)
    assert rot > 1e-6 or tr > 1e-6  # a noisy estimate differs from the truth
    # a prior at the truth with a gate tighter than the estimate's error: the search may keep the
    # prior's own hypothesis, but the final estimate falls outside the gate and must not be returned
    tight = mm.MatchConfig(prior_gate_rot_deg=np.degrees(rot) / 10 + 1e-12, prior_gate_trans_m=tr / 10 + 1e-12)
    with pytest.raises(DegenerateError, match="outside its gate"):
        mm.merge_maps(p.map_a, p.map_b, tight, prior_T_a_b=p.true_T_a_b)
