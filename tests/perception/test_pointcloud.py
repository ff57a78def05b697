import numpy as np
import pytest

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.perception.pointcloud import fit_sphere, voxel_downsample


def test_voxel_means_match_a_brute_force_grouping():
    rng = np.random.default_rng(0)
    P = rng.uniform(-1, 1, size=(500, 3))
    C, vox = voxel_downsample(P, 0.25)
    cells = [tuple(c) for c in np.floor(P / 0.25).astype(int)]
    groups: dict[tuple[int, ...], list[int]] = {}
    for i, c in enumerate(cells):
        groups.setdefault(c, []).append(i)
    assert len(C) == len(groups)
    for idx in groups.values():
        assert len(set(vox[idx])) == 1
        assert np.allclose(C[vox[idx[0]]], P[idx].mean(axis=0))
    # ordered by first occurrence
    firsts = sorted(idx[0] for idx in groups.values())
    assert [vox[i] for i in firsts] == list(range(len(C)))


def test_sphere_centre_from_a_visible_cap_is_exact_without_noise_and_unbiased_with_it():
    rng = np.random.default_rng(1)
    c, r = np.array([1.0, -2.0, 0.5]), 0.25
    # the cap seen from a camera at the origin: directions within 60 deg of the camera direction
    to_cam = -c / np.linalg.norm(c)
    d = rng.normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d[d @ to_cam > 0.5][:300]
    P = c + r * d
    assert np.linalg.norm(P.mean(axis=0) - c) > 0.15  # the centroid is far off
    assert np.allclose(fit_sphere(P, r), c, atol=1e-9)
    noisy = P + rng.normal(0, 0.005, P.shape)
    assert np.linalg.norm(fit_sphere(noisy, r) - c) < 0.01


def test_bad_input():
    with pytest.raises(DegenerateError, match="4 surface points"):
        fit_sphere(np.zeros((3, 3)), 1.0)
    with pytest.raises(InputError, match="voxel"):
        voxel_downsample(np.zeros((3, 3)), 0.0)
    with pytest.raises(InputError, match="NaN"):
        voxel_downsample(np.full((3, 3), np.nan), 0.1)
