import numpy as np

from calgraph.estimation import mapmerge as mm


def test_overlap_masks_under_true_transform_cover_the_common_points(noisy_scene):
    p = noisy_scene
    in_a, in_b = mm.overlap_masks(p.map_a, p.map_b, p.true_T_a_b)
    assert np.all(in_a[p.true_matches[:, 0]]) and np.all(in_b[p.true_matches[:, 1]])
    assert np.count_nonzero(in_a) < p.map_a.n_points
