import numpy as np
import pytest

from calgraph.datasets.mapmerge_synth import camera_pose, make_scene
from calgraph.estimation import mapmerge as mm
from calgraph.estimation.errors import DegenerateError
from calgraph.estimation.geometry import pose_error, umeyama
from calgraph.estimation.mapmerge.localmap import LocalMap
from calgraph.estimation.mapmerge.matching import _gls_refine


def test_marginal_rotation_sigma_agrees_with_gls_information(noisy_scene):
    p = noisy_scene
    M = p.true_matches
    est = mm.estimate_transform(p.map_a, p.map_b, M, p.true_T_a_b, robust="none")
    i, j = M[:, 0], M[:, 1]
    _, cov, _ = _gls_refine(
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


def test_robust_kernels_are_the_shared_vocabulary():
    from calgraph.estimation.robust import KERNELS

    assert set(mm.ROBUST_KERNELS) - {"none"} <= set(KERNELS) and "none" in mm.ROBUST_KERNELS
