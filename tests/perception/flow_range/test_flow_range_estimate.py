"""Range from image flow end to end (perception.flow_range.estimate): rendered scenes, masks, confidence, fusion."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from calgraph.datasets.flow_synth import make_sequence
from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import camera_model, transform_from_twist
from calgraph.perception.flow_range import (
    CameraVelocity,
    Invalid,
    range_from_flow,
)


def _rel_error(result, seq):
    return np.abs(result.range_m - seq.range_m[result.ref]) / seq.range_m[result.ref]


@pytest.mark.parametrize("name", ["planes", "spheres"])
def test_rendered_scene_median_relative_error_is_small(name, request):
    # Measured on seed 0 (noise 0.005, 1 px/frame, defaults): planes 1.1 %, spheres 2.2 %; over seeds 0-2
    # the benchmark's medians are 1.4 % and 2.3 % (3 frames). What remains is image noise and occlusion
    # edges; 3 % leaves margin without hiding a regression to the pure closed form (6-9 %).
    seq = request.getfixturevalue(name)
    res = range_from_flow(seq.frames, camera_model(K=seq.K), T_world_cam=seq.T_world_cam)
    assert res.valid_fraction > 0.8
    assert np.nanmedian(_rel_error(res, seq)) < 0.03
    # The pure closed form (one pair, no window, no warping) is worse but still a range image.
    pure = range_from_flow(
        seq.frames,
        camera_model(K=seq.K),
        T_world_cam=seq.T_world_cam,
        max_gap=1,
        window_sigma_px=0,
        iterations=0,
        pyramid_levels=1,
    )
    assert 0.5 < pure.valid_fraction
    assert np.nanmedian(_rel_error(pure, seq)) < 0.12


def test_motion_beyond_a_pixel_needs_the_pyramid():
    # The linearised constraint holds for about a pixel of motion; at 4 px/frame one level fails
    # (measured: ~100 % error) and a 3-level pyramid recovers it (measured 2.8 %).
    seq = make_sequence("planes", seed=0, frames=3, pixel_motion=4.0)
    cam = camera_model(K=seq.K)
    one = range_from_flow(seq.frames, cam, T_world_cam=seq.T_world_cam, pyramid_levels=1)
    three = range_from_flow(seq.frames, cam, T_world_cam=seq.T_world_cam, pyramid_levels=3)
    assert np.nanmedian(_rel_error(one, seq)) > 0.2
    assert np.nanmedian(_rel_error(three, seq)) < 0.05


def test_spherical_and_pinhole_models_agree_on_the_same_scene(spheres, spheres_spherical):
    pin_cam = camera_model(K=spheres.K)
    sph_cam = camera_model(theta=spheres_spherical.theta, phi=spheres_spherical.phi)
    pin = range_from_flow(spheres.frames, pin_cam, T_world_cam=spheres.T_world_cam)
    sph = range_from_flow(spheres_spherical.frames, sph_cam, T_world_cam=spheres_spherical.T_world_cam)
    assert np.nanmedian(_rel_error(sph, spheres_spherical)) < 0.03
    # Sample the spherical range image along every pinhole pixel's ray (bilinear in theta/phi).
    rc = sph_cam.project(pin_cam.rays((120, 160)))
    coords = np.stack([rc[..., 1], rc[..., 0]])
    sph_on_pin = ndimage.map_coordinates(sph.range_m, coords, order=1, mode="constant", cval=np.nan)
    truth_on_pin = ndimage.map_coordinates(spheres_spherical.range_m[0], coords, order=1, cval=np.nan)
    both = np.isfinite(sph_on_pin) & np.isfinite(pin.range_m)
    assert both.mean() > 0.6
    diff = np.abs(sph_on_pin - pin.range_m)[both] / pin.range_m[both]
    # Truth resampled the same way agrees to the interpolation error; the estimates to their own error.
    truth_diff = np.abs(truth_on_pin - spheres.range_m[0])[both] / spheres.range_m[0][both]
    assert np.median(truth_diff) < 2e-3
    assert np.median(diff) < 0.04


def test_pixels_near_the_focus_of_expansion_are_masked(planes):
    cam = camera_model(K=planes.K)
    res = range_from_flow(planes.frames, cam, T_world_cam=planes.T_world_cam, foe_min_deg=4.0)
    v = planes.v / np.linalg.norm(planes.v)
    angle = np.degrees(np.arccos(np.clip(cam.rays((120, 160)) @ v, -1, 1)))
    near = angle < 4.0
    assert near.sum() > 50  # the focus of expansion is inside the image
    assert not res.valid[near].any()
    assert np.all(res.reasons[near] & Invalid.NEAR_FOE)
    assert not np.any(res.reasons[angle > 4.5] & Invalid.NEAR_FOE)


def _poses_along(v, n=3):
    return np.stack([transform_from_twist(np.r_[0.0, 0.0, 0.0, np.asarray(v) * k]) for k in range(n)])


def test_gradient_orthogonal_to_translational_flow_is_masked_not_solved():
    # Vertical stripes seen while the camera moves straight down: the flow is vertical, the gradient horizontal.
    K = np.array([[100.0, 0.0, 40.0], [0.0, 100.0, 30.0], [0.0, 0.0, 1.0]])
    cols = np.arange(80, dtype=float)
    frame = np.tile(0.5 + 0.3 * np.sin(0.4 * cols), (60, 1))
    res = range_from_flow(np.stack([frame] * 3), camera_model(K=K), T_world_cam=_poses_along([0.0, 0.02, 0.0]))
    assert res.valid_fraction == 0.0
    inner = res.reasons[6:-6, 6:-6]
    assert np.mean((inner & Invalid.APERTURE) > 0) > 0.9


def test_untextured_image_is_masked_as_no_texture():
    K = np.array([[100.0, 0.0, 40.0], [0.0, 100.0, 30.0], [0.0, 0.0, 1.0]])
    rng = np.random.default_rng(3)
    frames = 0.5 + 0.001 * rng.normal(size=(3, 60, 80))
    res = range_from_flow(frames, camera_model(K=K), T_world_cam=_poses_along([0.02, 0.0, 0.0]), noise_sigma=0.001)
    assert np.mean((res.reasons & Invalid.NO_TEXTURE) > 0) > 0.95
    assert res.valid_fraction < 0.01


def test_time_reversed_frames_give_negative_range_which_is_masked(planes):
    cam = camera_model(K=planes.K)
    res = range_from_flow(
        planes.frames[::-1].copy(), cam, T_world_cam=planes.T_world_cam, iterations=0, pyramid_levels=1, ref=2
    )
    # Played backwards the data say the camera retreats: the closed form returns negative inverse range
    # (about -0.7 of the true one: two-pixel steps without warping are biased towards zero flow).
    assert np.nanmedian(res.inv_range_per_m * planes.range_m[2]) < -0.5
    negative = res.inv_range_per_m <= 0
    assert negative.mean() > 0.75
    assert np.all(res.reasons[negative] & Invalid.NOT_POSITIVE) and not res.valid[negative].any()


def test_confidence_ranks_errors(planes, spheres):
    for seq in (planes, spheres):
        res = range_from_flow(seq.frames, camera_model(K=seq.K), T_world_cam=seq.T_world_cam)
        err = _rel_error(res, seq)[res.valid]
        conf = res.confidence[res.valid]
        lo, hi = np.quantile(conf, [0.1, 0.9])
        # Measured: top decile 0.6 % / 1.2 %, bottom decile 4.5 % / 5.7 % (planes / spheres).
        assert np.median(err[conf >= hi]) < 0.5 * np.median(err[conf <= lo])
        # The propagated std is the right size: |error| / std has a median near the Gaussian 0.67
        # (measured 0.84 / 1.15: the remainder is model error the noise propagation does not see).
        z = np.abs(1.0 / seq.range_m[0] - res.inv_range_per_m)[res.valid] / res.inv_range_std_per_m[res.valid]
        assert 0.4 < np.median(z) < 2.0


def test_fusing_frames_lowers_the_error(planes):
    cam = camera_model(K=planes.K)
    one = range_from_flow(planes.frames, cam, T_world_cam=planes.T_world_cam, ref=2, max_gap=1)
    four = range_from_flow(planes.frames, cam, T_world_cam=planes.T_world_cam, ref=2, max_gap=2)
    assert len(one.pairs) == 2 and len(four.pairs) == 4
    assert np.nanmedian(_rel_error(four, planes)) < np.nanmedian(_rel_error(one, planes))
    assert np.nanmedian(four.inv_range_std_per_m) < np.nanmedian(one.inv_range_std_per_m)


def test_known_velocity_and_poses_give_the_same_range(planes):
    cam = camera_model(K=planes.K)
    by_pose = range_from_flow(planes.frames, cam, T_world_cam=planes.T_world_cam)
    by_vel = range_from_flow(planes.frames, cam, velocity=CameraVelocity(planes.omega, planes.v))
    both = by_pose.valid & by_vel.valid
    assert both.mean() > 0.8
    np.testing.assert_allclose(by_vel.range_m[both], by_pose.range_m[both], rtol=1e-5)


def test_zero_or_rotation_only_motion_is_degenerate(planes):
    cam = camera_model(K=planes.K)
    with pytest.raises(DegenerateError, match="translate"):
        range_from_flow(planes.frames, cam, T_world_cam=np.stack([np.eye(4)] * 5))
    rot_only = np.stack([transform_from_twist([0.0, 0.01 * k, 0.0, 0.0, 0.0, 0.0]) for k in range(5)])
    with pytest.raises(DegenerateError):
        range_from_flow(planes.frames, cam, T_world_cam=rot_only)


def test_bad_input_is_named(planes):
    cam = camera_model(K=planes.K)
    with pytest.raises(InputError, match="at least 2 frames"):
        range_from_flow(planes.frames[:1], cam, T_world_cam=planes.T_world_cam[:1])
    bad = planes.frames.copy()
    bad[1, 3, 4] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        range_from_flow(bad, cam, T_world_cam=planes.T_world_cam)
    with pytest.raises(InputError, match="T_world_cam"):
        range_from_flow(planes.frames, cam, T_world_cam=planes.T_world_cam[:3])
    with pytest.raises(InputError, match="3x3"):
        camera_model(K=np.eye(2))


@pytest.mark.parametrize(
    "shape, kw", [((120, 160), {}), ((120, 160), {"pyramid_levels": 3, "iterations": 2}), ((40, 30), {"iterations": 0})]
)
def test_step_callback_is_called_count_steps_times(shape, kw):
    from calgraph.perception.flow_range.estimate import count_steps

    rng = np.random.default_rng(0)
    frames = rng.random((3, *shape))
    K = np.array([[100.0, 0.0, shape[1] / 2], [0.0, 100.0, shape[0] / 2], [0.0, 0.0, 1.0]])
    seen: list[str] = []
    range_from_flow(frames, camera_model(K=K), T_world_cam=_poses_along([0.02, 0.0, 0.0]), step=seen.append, **kw)
    assert len(seen) == count_steps(shape, **kw)
    assert seen[-1].endswith("masks") and seen[-1].startswith(f"{shape[1]}x{shape[0]}")
