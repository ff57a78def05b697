"""Closed-form range from image flow with known camera motion.

After D. Raviv and J. S. Albus, "Closed-form massively-parallel range-from-image-flow
algorithm", IEEE Trans. Systems, Man, and Cybernetics, 1992. The equations below are
derived here in vector form (equation numbers are this module's, not the paper's).

The idea of Raviv & Albus: with the camera's 6-DOF motion known, the image
motion of every pixel splits into a rotational part that does not depend on
the scene and a translational part that scales with the inverse range. One
scalar equation per pixel, the brightness-constancy (optical-flow) constraint
of Horn & Schunck (1981), ``Ix u + Iy v + It = 0``, then gives the
inverse range in closed form, independently at every pixel (massively
parallel; here compiled per-pixel kernels over all cores, :mod:`._jit`).

Maths (derived here, both image models at once)
-----------------------------------------------
A static point seen along the unit ray ``d`` (camera frame, OpenCV axes: x
right, y down, z forward) at range ``rho`` is ``P = rho d``. A camera moving
with body angular velocity ``omega`` and linear velocity ``v`` (its own frame)
sees ``dP/dt = -omega x P - v`` (Longuet-Higgins & Prazdny 1980). With
``pi`` the projection to pixel coordinates and ``J = d pi / dP`` at ``P = d``
(projection is scale invariant, so ``d pi/dP (rho d) = J / rho``), the image
flow is

    u = J (-omega x d)  +  (1/rho) J (-v)  =  u_rot + u_trans_unit / rho.

Brightness constancy ``g . u + It = 0`` with ``g = (Ix, Iy)`` gives

    1/rho = -(It + g . u_rot) / (g . u_trans_unit).                        (*)

``rho`` is the range (distance from the camera centre along the ray), not
z-depth. ``J`` is the only model-specific part:

- planar pinhole ``pi(P) = K (x/z, y/z, 1)``:
  ``J = K[:2, :2] [[1/z, 0, -x/z^2], [0, 1/z, -y/z^2]]``;
- spherical (the paper's model), pixel ``(col, row)`` looking along
  ``theta`` (azimuth, ``atan2(x, z)``) and ``phi`` (elevation,
  ``atan2(-y, sqrt(x^2 + z^2))``): ``J = M^-1 d(theta, phi)/dP`` with
  ``M = d(theta, phi)/d(col, row)`` from the per-pixel angle grids.

Singular points of (*): ``g . u_trans_unit = 0`` (no texture, gradient
orthogonal to the translational flow: the aperture problem, or the focus of
expansion/contraction where ``u_trans_unit = 0``), zero translation (no
range information at all, :class:`~calgraph.estimation.errors.DegenerateError`), and
estimates that are negative or indistinguishable from infinity. They are
masked with a reason code (:class:`Invalid`) and every pixel carries the
standard deviation of its inverse range propagated from the image noise.

Derivatives
-----------
Each frame is smoothed with a Gaussian (``smoothing_sigma_px``); for a pair of
frames (reference r, other k) the temporal derivative is ``S*I_k - S*I_r``
and the spatial gradient is the average of the two frames' derivative-of-
Gaussian gradients (the time-centred averaging of Horn & Schunck 1981),
which makes the linearised constraint exact to second order in the
displacement. Motion between the pair is the constant body twist
``log(T_r_k)`` (or ``(k - r)`` times a known per-frame velocity). Estimates of
all pairs ``0 < |k - r| <= max_gap`` are fused in inverse range by
inverse-variance weighting. Optionally (``window_sigma_px > 0``) the
constraint is solved in a Gaussian-weighted window by least squares
(``1/rho = -W[N e] / W[N^2]`` with ``N = g . u_trans_unit``,
``e = It + g . u_rot``), the range analogue of Lucas & Kanade (1981).

Limits
------
The constraint is a first-order Taylor expansion of the image: it holds while
the displacement between the two frames is about one pixel or less (at most
about the smoothing scale); with more motion the estimate is biased towards
zero flow (too far). The motion field is first order in the twist (error of
order ``|twist|^2``). The warped Gauss-Newton steps remove both biases once
the start value is within the linear range; for larger motion use the
coarse-to-fine pyramid (``pyramid_levels``): each level halves the image
(and the motion in pixels), the coarse range warps the finer level, which
solves only for the residual. Measured limits are in ``docs/benchmarks.md``
(section "Range from image flow"). Occlusion boundaries break brightness
constancy; they show up as low-confidence pixels, not as a separate mask.

Steps of :func:`range_from_flow`, in order
-------------------------------------------
1. input checks (:func:`check_frames`, :func:`check_start`, :func:`check_motion_inputs`);
2. coarse-to-fine start value from the pyramid level below (:mod:`.pyramid`, by recursion);
3. per-pair motion and flow components (:func:`~.motion.pair_motions`);
4. smoothing and gradients (:mod:`.derivatives`), the closed form per pair and fusion (:mod:`.closed_form`);
5. warped Gauss-Newton refinement (:mod:`.refine`);
6. masks and result (:func:`~.result.assemble_result`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import CameraModel, as_transform
from calgraph.perception.flow_range._jit import threads_by_image_size
from calgraph.perception.flow_range.closed_form import closed_form_inverse_range
from calgraph.perception.flow_range.derivatives import _kernels, _prefilter, _Window, estimate_noise_sigma
from calgraph.perception.flow_range.motion import (
    CameraVelocity,
    _rays_and_jacobian,
    pair_motions,
    translation_directions,
)
from calgraph.perception.flow_range.pyramid import (
    PYR_DOWN_NOISE_GAIN,
    coarse_camera,
    pyr_down,
    upsample_inverse_range,
)
from calgraph.perception.flow_range.refine import gauss_newton_step, linearise
from calgraph.perception.flow_range.result import RangeResult, assemble_result

__all__ = ["range_from_flow", "count_steps", "check_frames", "check_start", "check_motion_inputs"]

#: float64, or float32 for the images the estimator works on (image noise >> 1e-7)
FloatArray = NDArray[np.floating[Any]]


def check_frames(frames: ArrayLike) -> FloatArray:
    """(T, H, W) float frames, T >= 2, at least 8 x 8 pixels, finite.

    Raises :class:`InputError` otherwise (naming the first non-finite pixel).
    """
    f = np.asarray(frames, dtype=float)
    if f.ndim != 3:
        raise InputError(f"frames must be (T, H, W), got shape {f.shape}", field="frames")
    if f.shape[0] < 2:
        raise InputError(f"need at least 2 frames, got {f.shape[0]}", field="frames")
    if min(f.shape[1:]) < 8:
        raise InputError(f"frames must be at least 8x8 pixels, got {f.shape[1:]}", field="frames")
    bad = ~np.isfinite(f)
    if bad.any():
        t, r, c = np.argwhere(bad)[0]
        raise InputError(
            f"frames hold {int(bad.sum())} non-finite pixels (first at frame {t}, row {r}, col {c})", field="frames"
        )
    return f


def check_start(
    initial_inv_range: ArrayLike | None, shape: tuple[int, int], iterations: int
) -> NDArray[np.float32] | None:
    """The start value of the warped steps as float32 (H, W), or None; it needs ``iterations >= 1``."""
    h, w = shape
    if initial_inv_range is not None:
        initial_inv_range = np.asarray(initial_inv_range, dtype=np.float32)
        if initial_inv_range.shape != (h, w):
            raise InputError(f"initial_inv_range must be {(h, w)}, got {initial_inv_range.shape}", field="initial")
        if iterations < 1:
            raise InputError("initial_inv_range needs iterations >= 1", field="iterations")
    return initial_inv_range


def check_motion_inputs(
    n: int,
    ref: int,
    max_gap: int,
    iterations: int,
    smoothing_sigma_px: float,
    window_sigma_px: float,
    T_world_cam: ArrayLike | None,
    velocity: CameraVelocity | None,
) -> FloatArray | None:
    """Check the estimator's parameters for ``n`` frames.

    Returns the poses as (n, 4, 4) floats, or None when the motion is given as a velocity.
    """
    if not 0 <= ref < n:
        raise InputError(f"reference frame {ref} outside 0..{n - 1}", field="ref")
    if max_gap < 1:
        raise InputError(f"max_gap must be >= 1, got {max_gap}", field="max_gap")
    if iterations < 0:
        raise InputError(f"iterations must be >= 0, got {iterations}", field="iterations")
    if not (smoothing_sigma_px >= 0 and window_sigma_px >= 0):
        raise InputError("smoothing and window sigmas must be >= 0", field="smoothing_sigma_px")
    if (T_world_cam is None) == (velocity is None):
        raise InputError("give exactly one of T_world_cam (poses) or velocity (per-frame twist)", field="T_world_cam")
    Tw = None
    if T_world_cam is not None:
        Tw = np.asarray(T_world_cam, dtype=float)
        if Tw.shape != (n, 4, 4):
            raise InputError(f"T_world_cam must be ({n}, 4, 4) for {n} frames, got {Tw.shape}", field="T_world_cam")
        for i in range(n):
            as_transform(Tw[i], field=f"T_world_cam[{i}]")
    return Tw


@threads_by_image_size
def range_from_flow(
    frames: ArrayLike,
    camera: CameraModel,
    *,
    T_world_cam: ArrayLike | None = None,
    velocity: CameraVelocity | None = None,
    ref: int = 0,
    max_gap: int = 2,
    smoothing_sigma_px: float = 1.0,
    window_sigma_px: float = 2.0,
    iterations: int = 1,
    noise_sigma: float | None = None,
    min_texture_sigmas: float = 3.0,
    max_aperture_deg: float = 80.0,
    foe_min_deg: float = 3.0,
    max_rel_std: float = 0.5,
    max_range_m: float = math.inf,
    pyramid_levels: int = 2,
    initial_inv_range: FloatArray | None = None,
    step: Callable[[str], None] | None = None,
) -> RangeResult:
    """Range image of frame ``ref`` from image flow with known camera motion.

    Parameters
    ----------
    frames
        (T, H, W) intensities (any scale), T >= 2, finite.
    camera
        :class:`PinholeCamera` or :class:`SphericalCamera` (see :func:`camera_model`).
    T_world_cam
        (T, 4, 4) camera pose of each frame (OpenCV camera axes, metres). Pair
        (r, k) moves by the twist ``log(T_r_k)``.
    velocity
        Instead of poses: the constant per-frame body twist (pair (r, k) moves
        by ``(k - r)`` times it).
    ref
        Index of the frame whose range is returned.
    max_gap
        Use every frame k with ``0 < |k - ref| <= max_gap`` (keep the motion
        over the gap near one pixel).
    smoothing_sigma_px
        Gaussian pre-smoothing of each frame (0: plain central differences).
    window_sigma_px
        0: the per-pixel closed form of Raviv & Albus. > 0: weighted least
        squares of the same constraint over a Gaussian window of that sigma.
    iterations
        0: the closed form only. n > 0: n Gauss-Newton steps that warp each
        other frame onto the reference with the current range and the exact
        finite motion, then solve the same closed form for the correction
        (removes the first-order motion and linearisation bias).
    noise_sigma
        Image noise std (intensity units); estimated from frame ``ref``
        (:func:`estimate_noise_sigma`) if None.
    min_texture_sigmas, max_aperture_deg, foe_min_deg, max_rel_std, max_range_m
        Validity thresholds (see :class:`Invalid`).
    pyramid_levels
        1: full resolution only (with ``iterations=0`` and ``window_sigma_px=0``:
        the pure closed form). L > 1 (default 2): estimate on an L-level Gaussian
        pyramid (``cv2.pyrDown``), coarse to fine, each level starting its
        warped Gauss-Newton steps from the coarser level's range (for image
        motion beyond about one pixel per frame).
    initial_inv_range
        (H, W) start value of the inverse range (1/m) for the warped steps,
        instead of the closed form (used by the pyramid).
    step
        Called with a short description after each step (a pyramid level's derivatives and closed
        form, each warped step, the masks): :func:`count_steps` of them, for a progress bar.

    Raises
    ------
    InputError
        Bad shapes, non-finite pixels, fewer than 2 frames, bad parameters.
    DegenerateError
        The camera does not translate between any used pair of frames.
    """
    f = check_frames(frames)
    n, h, w = f.shape
    if pyramid_levels < 1:
        raise InputError(f"pyramid_levels must be >= 1, got {pyramid_levels}", field="pyramid_levels")
    if pyramid_levels > 1 and min(h, w) // 2 >= 16:
        coarse_frames = pyr_down(f)
        coarse = range_from_flow(
            coarse_frames,
            coarse_camera(camera, coarse_frames.shape[1:]),
            T_world_cam=T_world_cam,
            velocity=velocity,
            ref=ref,
            max_gap=max_gap,
            smoothing_sigma_px=smoothing_sigma_px,
            window_sigma_px=window_sigma_px,
            iterations=max(iterations, 1),
            noise_sigma=None if noise_sigma is None else noise_sigma * PYR_DOWN_NOISE_GAIN,
            max_range_m=max_range_m,
            pyramid_levels=pyramid_levels - 1,
            step=step,
        )
        initial_inv_range = upsample_inverse_range(coarse.inv_range_per_m, (h, w))
        iterations = max(iterations, 1)
    start = check_start(initial_inv_range, (h, w), iterations)
    Tw = check_motion_inputs(n, ref, max_gap, iterations, smoothing_sigma_px, window_sigma_px, T_world_cam, velocity)
    dc, J = _rays_and_jacobian(camera, (h, w))  # float32 inside: image noise >> 1e-7
    dc, J = dc.astype(np.float32, copy=False), J.astype(np.float32, copy=False)
    pairs = pair_motions(camera, dc, J, n, ref, max_gap, Tw, velocity, rotational=start is None)
    sigma_n = float(noise_sigma) if noise_sigma is not None else estimate_noise_sigma(f[ref])
    if not (math.isfinite(sigma_n) and sigma_n > 0):
        raise InputError(f"noise_sigma must be finite and > 0, got {noise_sigma}", field="noise_sigma")
    ker = _kernels(float(smoothing_sigma_px))
    var_It = 2.0 * sigma_n**2 * ker.gain_smooth  # difference of two smoothed frames
    var_g = 0.5 * sigma_n**2 * ker.gain_deriv  # average of two frames' gradients, per component
    window = _Window.make(window_sigma_px, ker)
    pre = _prefilter(f, ref, [p.k for p in pairs], ker, gradients=start is None)
    _, gx_ref, gy_ref = pre[ref]

    level = f"{w}x{h} px"
    # Closed form on the unwarped frames.
    inv_std: FloatArray | None
    if start is None:
        inv_range, inv_std, cos2_best = closed_form_inverse_range(
            pre, ref, pairs, window, var_It, var_g, with_noise=not iterations
        )
    else:
        inv_range, inv_std, cos2_best = start, None, np.zeros((h, w), dtype=np.float32)
    if step is not None:
        step(f"{level}: derivatives and closed form")

    # Gauss-Newton: warp with the exact finite motion at the current inverse range, solve for the correction.
    outside = np.zeros((h, w), dtype=bool)
    lin = None
    if iterations:
        q_lo = 1.0 / min(max_range_m, 1e6)
        lin = linearise(gx_ref, gy_ref, pairs, window, var_It)
    for it in range(iterations):
        assert lin is not None
        inv_range, inv_std, outside = gauss_newton_step(inv_range, q_lo, pre, ref, pairs, lin, dc, camera, window)
        if step is not None:
            step(f"{level}: warped step {it + 1}/{iterations}")
    assert inv_std is not None

    result = assemble_result(
        inv_range,
        inv_std,
        outside=outside,
        texture=window.sum(gx_ref**2 + gy_ref**2),
        cos2_best=cos2_best,
        aperture=None if lin is None else (lin[1], lin[3]),
        rays=dc,
        translations=translation_directions(pairs),
        var_g=var_g,
        margin=ker.radius + 1,  # the window near the edge sees replicated pixels: left to the confidence
        min_texture_sigmas=min_texture_sigmas,
        max_aperture_deg=max_aperture_deg,
        foe_min_deg=foe_min_deg,
        max_rel_std=max_rel_std,
        max_range_m=max_range_m,
        ref=ref,
        pairs=tuple((ref, p.k) for p in pairs),
        noise_sigma=sigma_n,
        velocities=tuple(p.velocity for p in pairs),
    )
    if step is not None:
        step(f"{level}: masks")
    return result


def count_steps(shape: tuple[int, int], *, iterations: int = 1, pyramid_levels: int = 2) -> int:
    """How many times :func:`range_from_flow` calls ``step`` for frames of ``shape`` (H, W)."""
    h, w = shape
    if pyramid_levels > 1 and min(h, w) // 2 >= 16:
        coarse = ((h + 1) // 2, (w + 1) // 2)
        return (
            count_steps(coarse, iterations=max(iterations, 1), pyramid_levels=pyramid_levels - 1)
            + 2
            + max(iterations, 1)
        )
    return 2 + iterations
