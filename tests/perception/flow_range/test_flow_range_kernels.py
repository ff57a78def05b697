"""The compiled kernels (numba) against the numpy reference (``numpy_reference.py``, the numpy code they replaced).

Tolerances, from the arithmetic: the kernels evaluate the same IEEE float32/float64 operations, in the
same order and the same precision, as the numpy passes did (no fastmath, so no reassociation or fused
multiply-add), and +, -, *, / and sqrt are correctly rounded in both. So on a pinhole camera, with the
noise sigma given, the results must be bit-identical. Two inputs are not evaluated identically:

- the noise estimate sums |Laplacian| in another order: float64, n = H W terms, relative difference at
  most about n * 2**-53 (3e-12 at 160x120);
- the spherical projection's arctan2 and the spherical rays come from different libm implementations
  (numba/LLVM vs numpy), a few float64 ulps apart. Such a difference can move a float32 rounding by one
  ulp (2**-24 relative) somewhere; each of the float32 stages after it (window sums over at most 13 x 13
  taps, ratios, a fusion) passes a relative error on with a gain below 10, so a few hundred float32 ulps,
  1e-5 relative, bounds the inverse range, and the masks may differ only at pixels on a threshold.
"""

from __future__ import annotations

import numba
import numpy as np
import numpy_reference as ref
import pytest
from scipy import ndimage

from calgraph.estimation.geometry import camera_model, transform_from_twist
from calgraph.perception.flow_range import estimate_noise_sigma, fuse_inverse_range, range_from_flow

FIELDS = ("inv_range_per_m", "inv_range_std_per_m", "range_m", "rel_std", "confidence")


def _random_case(seed: int, h: int, w: int, n: int = 3):
    """Smooth random frames and random small motions (not a consistent scene: every code path, not accuracy)."""
    rng = np.random.default_rng(seed)
    frames = np.stack([ndimage.gaussian_filter(rng.random((h, w)), rng.uniform(0.8, 2.5)) for _ in range(n)])
    frames += rng.normal(0.0, rng.uniform(0.001, 0.01), frames.shape)
    twist = np.concatenate([rng.normal(0, 0.01, 3), rng.normal(0, 0.02, 3)])
    poses = np.stack([transform_from_twist(twist * k + rng.normal(0, 0.002, 6) * (k > 0)) for k in range(n)])
    return frames, poses


def _pinhole(h: int, w: int, rng: np.random.Generator):
    f = rng.uniform(0.8, 1.5) * w
    return camera_model(K=np.array([[f, rng.uniform(-0.5, 0.5), w / 2 + 1.3], [0, f * 0.98, h / 2 - 0.7], [0, 0, 1]]))


def _spherical(h: int, w: int, rng: np.random.Generator):
    half = rng.uniform(0.4, 0.8)
    return camera_model(theta=np.linspace(-half, half, w), phi=np.linspace(0.6 * half, -0.6 * half, h))


SETTINGS = [
    {},
    {"max_gap": 1, "window_sigma_px": 0.0, "iterations": 0, "pyramid_levels": 1},
    {"iterations": 0, "pyramid_levels": 1, "ref": 1},
    {"iterations": 2, "pyramid_levels": 3, "smoothing_sigma_px": 1.5, "max_range_m": 5.0},
    {"smoothing_sigma_px": 0.0, "window_sigma_px": 1.0, "ref": 2, "foe_min_deg": 10.0},
]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("setting", range(len(SETTINGS)))
def test_pinhole_kernels_match_the_numpy_reference_bit_for_bit(seed, setting):
    rng = np.random.default_rng(100 + seed)
    h, w = int(rng.integers(36, 70)), int(rng.integers(40, 90))
    frames, poses = _random_case(seed, h, w)
    cam = _pinhole(h, w, rng)
    kw = dict(SETTINGS[setting], noise_sigma=0.004)
    got = range_from_flow(frames, cam, T_world_cam=poses, **kw)
    want = ref.range_from_flow(frames, cam, T_world_cam=poses, **kw)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    np.testing.assert_array_equal(got.reasons, want.reasons)
    assert 0.0 < got.valid_fraction < 1.0 or setting == 4  # every code path sees valid and masked pixels


@pytest.mark.parametrize("seed", [3, 4])
def test_spherical_kernels_match_the_numpy_reference_to_float32_rounding(seed):
    rng = np.random.default_rng(200 + seed)
    h, w = int(rng.integers(36, 60)), int(rng.integers(40, 80))
    frames, poses = _random_case(seed, h, w)
    cam = _spherical(h, w, rng)
    got = range_from_flow(frames, cam, T_world_cam=poses, noise_sigma=0.004)
    want = ref.range_from_flow(frames, cam, T_world_cam=poses, noise_sigma=0.004)
    for name in ("inv_range_per_m", "inv_range_std_per_m"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-5, atol=0, err_msg=name)
    assert np.mean(got.reasons == want.reasons) > 0.999


def test_noise_estimate_matches_the_reference_to_summation_order():
    rng = np.random.default_rng(5)
    frame = ndimage.gaussian_filter(rng.random((120, 160)), 1.5) + rng.normal(0, 0.01, (120, 160))
    assert estimate_noise_sigma(frame) == pytest.approx(ref.estimate_noise_sigma(frame), rel=120 * 160 * 2.0**-52)
    # the estimate enters the pipeline; with it estimated the results still agree to float32 rounding
    frames, poses = _random_case(6, 50, 70)
    cam = _pinhole(50, 70, rng)
    got, want = range_from_flow(frames, cam, T_world_cam=poses), ref.range_from_flow(frames, cam, T_world_cam=poses)
    assert got.noise_sigma == pytest.approx(want.noise_sigma, rel=50 * 70 * 2.0**-52)
    np.testing.assert_allclose(got.inv_range_per_m, want.inv_range_per_m, rtol=1e-5)


def test_fusion_matches_the_reference_on_float64_inputs_with_gaps():
    rng = np.random.default_rng(7)
    x = [rng.normal(0.5, 0.2, (30, 40)) for _ in range(3)]
    s = [rng.uniform(-0.05, 0.3, (30, 40)) for _ in range(3)]  # some non-positive std: left out
    x[1][::3] = np.nan
    s[2][:, ::4] = np.inf
    got, want = fuse_inverse_range(x, s), ref.fuse_inverse_range(x, s)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)


def test_results_do_not_depend_on_the_number_of_threads(monkeypatch):
    from calgraph.perception.flow_range import _jit

    monkeypatch.setattr(_jit, "MIN_PIXELS_PER_THREAD", 1)  # this small image on every thread
    frames, poses = _random_case(8, 64, 80)
    cam = _pinhole(64, 80, np.random.default_rng(8))
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = range_from_flow(frames, cam, T_world_cam=poses)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = range_from_flow(frames, cam, T_world_cam=poses)
    finally:
        numba.set_num_threads(before)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(one, name), getattr(many, name))


def test_concurrent_calls_from_threads_give_the_same_results():
    # e.g. dask workers as threads (calgraph batch --threads): the kernels release the GIL and share the pool
    from concurrent.futures import ThreadPoolExecutor

    frames, poses = _random_case(9, 48, 64)
    cam = _pinhole(48, 64, np.random.default_rng(9))
    want = range_from_flow(frames, cam, T_world_cam=poses)
    with ThreadPoolExecutor(3) as ex:
        got = list(ex.map(lambda _: range_from_flow(frames, cam, T_world_cam=poses), range(6)))
    for g in got:
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(g, name), getattr(want, name))
