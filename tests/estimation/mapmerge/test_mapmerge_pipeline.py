from dataclasses import replace

import numpy as np
import pytest

from calgraph.datasets.gtsam_data import gtsam_data_dir
from calgraph.datasets.mapmerge_synth import camera_pose, make_scene
from calgraph.estimation import mapmerge as mm
from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import pose_error
from calgraph.estimation.mapmerge.localmap import LocalMap, MapPair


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


def test_nan_and_bad_settings_are_input_errors(noisy_scene):
    p = noisy_scene
    bad = replace(p.map_a, points=np.where(np.arange(p.map_a.n_points)[:, None] == 3, np.nan, p.map_a.points))
    with pytest.raises(InputError, match="NaN"):
        mm.merge_maps(bad, p.map_b)
    with pytest.raises(InputError, match="--evaluation"):
        mm.merge_maps(p.map_a, p.map_b, mm.MatchConfig(evaluation="soft"))
    with pytest.raises(InputError, match="--eps0"):
        mm.merge_maps(p.map_a, p.map_b, mm.MatchConfig(eps0_m=-1.0))


def test_shifted_match_along_repeated_structure_is_refused():
    # seed 19: the best hypothesis explains only a fifth of its own overlap (pillars every 1.5 m)
    p = make_scene(19, clutter=10, repeated=True)
    m = mm.match_maps(p.map_a, p.map_b)
    assert pose_error(m.T_a_b, p.true_T_a_b)[0] > np.deg2rad(10)  # the search alone is fooled
    with pytest.raises(DegenerateError, match="ambiguous"):
        mm.merge_maps(p.map_a, p.map_b, mm.MatchConfig(association="paper"))
    # the joint association finds the true common points here
    r = mm.merge_maps(p.map_a, p.map_b)
    assert mm.is_true_matching(r.matches, p.true_matches)


def test_an_estimate_outside_the_prior_gate_is_refused(noisy_scene):
    # the paper's association keeps its hard gate on the prior (the joint one tests the prior under
    # both covariances: test_mapmerge_joint.py)
    p = noisy_scene
    free = mm.merge_maps(p.map_a, p.map_b)
    rot, tr = pose_error(free.T_a_b, p.true_T_a_b)
    assert rot > 1e-6 or tr > 1e-6  # a noisy estimate differs from the truth
    # a prior at the truth with a gate tighter than the estimate's error: the search may keep the
    # prior's own hypothesis, but the final estimate falls outside the gate and must not be returned
    tight = mm.MatchConfig(
        prior_gate_rot_deg=np.degrees(rot) / 10 + 1e-12, prior_gate_trans_m=tr / 10 + 1e-12, association="paper"
    )
    with pytest.raises(DegenerateError, match="outside its gate"):
        mm.merge_maps(p.map_a, p.map_b, tight, prior_T_a_b=p.true_T_a_b)


@pytest.mark.skipif(
    gtsam_data_dir() is None or not (gtsam_data_dir() / "victoriaPark_reduced_1k.g2o").exists(),
    reason="gtsam Data/ not shipped",
)
@pytest.mark.slow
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
