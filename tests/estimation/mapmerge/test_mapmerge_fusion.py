import numpy as np

from calgraph.estimation import mapmerge as mm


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
