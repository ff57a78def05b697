import numpy as np
import pytest

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.perception.pointcloud import fit_sphere, fit_sphere_multistart, seen_through, voxel_downsample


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


def _visible_cap(rng, c, r, cam, n):
    """n points on the part of the sphere (c, r) that a camera at ``cam`` sees (directions within 60 deg)."""
    to_cam = (cam - c) / np.linalg.norm(cam - c)
    d = rng.normal(size=(20 * n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return c + r * d[d @ to_cam > 0.5][:n]


def test_multistart_separates_two_touching_spheres_that_a_single_fit_merges():
    rng = np.random.default_rng(2)
    r = 0.3
    c1, c2 = np.array([0.0, 0.0, r]), np.array([0.64, 0.05, r])  # 4 cm apart at the surfaces
    cam = np.array([0.3, -2.5, 0.9])
    P = np.vstack([_visible_cap(rng, c1, r, cam, 600), _visible_cap(rng, c2, r, cam, 400)])
    P += rng.normal(0, 0.01, P.shape)
    peak = np.r_[(c1[:2] + c2[:2]) / 2, np.median(P[:, 2])]  # one mountain peak between the two
    single = fit_sphere(P, r, center0=peak, loss_scale_m=0.05)
    assert min(np.linalg.norm(single - c1), np.linalg.norm(single - c2)) > 0.1  # lands between them
    fit = fit_sphere_multistart(P, r, peak)
    assert fit is not None
    assert np.linalg.norm(fit.center - c1) < 0.02  # the larger cap wins
    assert fit.n_inliers >= 550 and fit.misfit_m < 0.02
    # the points it does not explain hold the other sphere
    rest = P[np.linalg.norm(P - fit.center, axis=1) > r + 0.05]
    fit2 = fit_sphere_multistart(rest, r, peak)
    assert fit2 is not None and np.linalg.norm(fit2.center - c2) < 0.02


def test_multistart_without_points_near_any_start_finds_nothing():
    assert fit_sphere_multistart(np.full((10, 3), 5.0), 0.3, np.zeros(3)) is None
    with pytest.raises(InputError, match="radius"):
        fit_sphere_multistart(np.zeros((10, 3)), -1.0, np.zeros(3))


def test_seen_through_flags_exactly_the_points_whose_rays_cross_the_sphere():
    c, r = np.array([2.0, 0.0, 0.0]), 0.5
    cam = np.zeros(3)
    P = np.array(
        [
            [4.0, 0.0, 0.0],  # straight behind: the ray enters the sphere at x = 1.5
            [4.0, 1.2, 0.0],  # behind, but the ray passes 2 * 1.2 / hypot(4, 1.2) = 0.57 > r from c
            [1.2, 0.0, 0.0],  # in front of the sphere
            [1.52, 0.0, 0.0],  # on the near surface (within the 5 cm margin)
            [4.0, 0.4, 0.0],  # behind, the ray passes 2 * 0.4 / hypot(4, 0.4) = 0.20 < r from c
        ]
    )
    assert seen_through(P, cam, c, r).tolist() == [True, False, False, False, True]
    # per-point origins: seen from beside the sphere, nothing is behind it
    assert not seen_through(P, np.tile([2.0, 3.0, 0.0], (5, 1)), c, r)[[0, 2]].any()
