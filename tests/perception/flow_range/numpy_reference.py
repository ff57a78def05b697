"""The numpy implementation of range from flow before the compiled kernels: the tests' reference.

This is the library's code as of commit fd6a103 (single-threaded numpy passes, float32 images),
kept here, and only here, as the reference the numba kernels are checked against
(``test_flow_range_kernels.py``). The library does not use it. Steps that did not change (OpenCV
filters and window sums, the pyramid, input checks, the result type) are imported from the library.
"""

# ruff: noqa: E501
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import (
    CameraModel,
    PinholeCamera,
    invert_transform,
    transform_from_twist,
    twist_from_transform,
)
from calgraph.perception.flow_range.derivatives import _kernels, _prefilter, _Window
from calgraph.perception.flow_range.estimate import check_frames, check_motion_inputs, check_start
from calgraph.perception.flow_range.motion import MIN_TRANSLATION_M, CameraVelocity
from calgraph.perception.flow_range.pyramid import PYR_DOWN_NOISE_GAIN, coarse_camera, pyr_down, upsample_inverse_range
from calgraph.perception.flow_range.result import Invalid, RangeResult

FloatArray = NDArray[np.floating[Any]]
Image = FloatArray
Linearisation = tuple[FloatArray, FloatArray, FloatArray]


@dataclass(frozen=True)
class PairMotion:
    k: int
    velocity: CameraVelocity
    T_k_ref: FloatArray
    rot: tuple[FloatArray, FloatArray]
    trans: tuple[FloatArray, FloatArray]


def estimate_noise_sigma(frame: ArrayLike) -> float:
    """Standard deviation of additive white image noise (Immerkaer 1996, eq. 8), intensity units.

    Smooth texture leaks into the estimate a little (it is an upper bound for
    textured images); the result is floored at ``1e-6`` times the intensity range.
    """
    f = np.asarray(frame, dtype=float)
    kernel = np.array([[1.0, -2.0, 1.0], [-2.0, 4.0, -2.0], [1.0, -2.0, 1.0]])
    resp = ndimage.convolve(f, kernel, mode="nearest")[1:-1, 1:-1]
    h, w = f.shape
    sigma = math.sqrt(math.pi / 2.0) * float(np.sum(np.abs(resp))) / (6.0 * (w - 2) * (h - 2))
    span = float(np.ptp(f)) or 1.0
    return max(sigma, 1e-6 * span)


def _flow_components(
    J: FloatArray, d: FloatArray, omega: FloatArray, v: FloatArray
) -> tuple[tuple[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]:
    """Rotational and unit-inverse-range translational flow as contiguous (col, row) component images.

    ``J`` is (2, 3, H, W) (component-major), ``d`` (3, H, W).
    """
    w0 = -(omega[1] * d[2] - omega[2] * d[1])  # -omega x d
    w1 = -(omega[2] * d[0] - omega[0] * d[2])
    w2 = -(omega[0] * d[1] - omega[1] * d[0])
    rot = (J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2, J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2)
    trans = (-(J[0, 0] * v[0] + J[0, 1] * v[1] + J[0, 2] * v[2]), -(J[1, 0] * v[0] + J[1, 1] * v[1] + J[1, 2] * v[2]))
    return rot, trans


def _pinhole_flow_components(
    K: FloatArray, xn: FloatArray, yn: FloatArray, omega: FloatArray, v: FloatArray
) -> tuple[tuple[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]:
    """Pinhole special case of :func:`_flow_components` in normalised coordinates (Longuet-Higgins & Prazdny 1980).

    Normalised flow: rotational ``(xn yn wx - (1 + xn^2) wy + yn wz, (1 + yn^2) wx - xn yn wy - xn wz)``,
    translational ``(-vx + xn vz, -vy + yn vz) / Z`` with ``1/Z = sqrt(1 + xn^2 + yn^2) / range``.
    """
    wx, wy, wz = (np.float32(c) for c in omega)
    vx, vy, vz = (np.float32(c) for c in v)
    xy = xn * yn
    r0 = xy * wx - (1.0 + xn * xn) * wy + yn * wz
    r1 = (1.0 + yn * yn) * wx - xy * wy - xn * wz
    scale = np.sqrt(1.0 + xn * xn + yn * yn)
    t0 = (xn * vz - vx) * scale
    t1 = (yn * vz - vy) * scale
    fx, sk, fy = np.float32(K[0, 0]), np.float32(K[0, 1]), np.float32(K[1, 1])
    return (fx * r0 + sk * r1, fy * r1), (fx * t0 + sk * t1, fy * t1)


def pair_motions(
    camera: CameraModel,
    dc: FloatArray,
    J: FloatArray,
    n_frames: int,
    ref: int,
    max_gap: int,
    T_world_cam: FloatArray | None,
    velocity: CameraVelocity | None,
) -> list[PairMotion]:
    """The motion and flow components of every pair (ref, k), ``0 < |k - ref| <= max_gap``, that translates.

    Parameters
    ----------
    camera
        The camera model; a :class:`PinholeCamera` takes the normalised-coordinate fast path.
    dc, J
        (3, H, W) unit rays and the projection Jacobian (2, 3, H, W) (for a
        pinhole: the normalised coordinates (2, H, W)), from :func:`rays_and_jacobian`.
    n_frames, ref, max_gap
        Number of frames, reference frame, largest frame gap of a pair.
    T_world_cam, velocity
        Exactly one: (T, 4, 4) camera poses (pair motion ``log(T_r_k)``), or the
        constant per-frame twist (pair motion ``(k - r)`` times it).

    Raises
    ------
    DegenerateError
        No pair translates by more than :data:`MIN_TRANSLATION_M`.
    """
    Tw = T_world_cam
    n = n_frames
    partners = [k for k in range(max(0, ref - max_gap), min(n, ref + max_gap + 1)) if k != ref]
    pairs: list[PairMotion] = []
    for k in partners:
        if Tw is not None:
            T_ref_k = invert_transform(Tw[ref]) @ Tw[k]
            xi = twist_from_transform(T_ref_k)
            vel = CameraVelocity(xi[:3], xi[3:])
        else:
            assert velocity is not None
            xi = np.concatenate([np.asarray(velocity.omega, float), np.asarray(velocity.v, float)]) * (k - ref)
            vel = CameraVelocity(xi[:3], xi[3:])
            T_ref_k = transform_from_twist(xi)
        if np.linalg.norm(vel.v) <= MIN_TRANSLATION_M:
            continue
        if isinstance(camera, PinholeCamera):
            rot, trans = _pinhole_flow_components(camera.K, J[0], J[1], np.asarray(vel.omega), np.asarray(vel.v))
        else:
            rot, trans = _flow_components(J, dc, np.asarray(vel.omega, np.float32), np.asarray(vel.v, np.float32))
        pairs.append(PairMotion(k, vel, invert_transform(T_ref_k), rot, trans))
    if not pairs:
        raise DegenerateError(
            "range from image flow",
            f"the camera does not translate between frame {ref} and frames {partners} "
            "(rotational flow does not depend on range)",
        )
    return pairs


def foe_sine(dc: FloatArray, pairs: Sequence[PairMotion]) -> FloatArray:
    """(H, W) the largest, over the pairs, sine of the angle between each ray and the pair's translation.

    ``dc`` (3, H, W) unit rays. Near 0: the ray points at the focus of expansion (or contraction) of every pair.
    """
    h, w = dc.shape[1:]
    sin_foe_best = np.zeros((h, w), dtype=np.float32)
    for pair in pairs:
        vhat = pair.velocity.v / np.linalg.norm(pair.velocity.v)
        cos_foe = np.abs(dc[0] * vhat[0] + dc[1] * vhat[1] + dc[2] * vhat[2])
        sin_foe_best = np.fmax(sin_foe_best, np.sqrt(np.clip(1.0 - cos_foe * cos_foe, 0.0, None)))
    return sin_foe_best


def _rays_and_jacobian(camera: CameraModel, shape: tuple[int, int]) -> tuple[FloatArray, FloatArray]:
    """Unit rays (3, H, W) and either the projection Jacobian (2, 3, H, W) or, for a pinhole, (xn, yn) (2, H, W)."""
    h, w = shape
    if isinstance(camera, PinholeCamera):
        # Normalised coordinates (xn, yn) = (x/z, y/z) stand in for the rays; J is not needed (see _Flows).
        K = camera.K
        yn = np.repeat(((np.arange(h) - K[1, 2]) / K[1, 1]).astype(np.float32)[:, None], w, axis=1)
        xn = ((np.arange(w, dtype=np.float32) - np.float32(K[0, 2]))[None, :] - np.float32(K[0, 1]) * yn) / np.float32(
            K[0, 0]
        )
        iz = 1.0 / np.sqrt(xn * xn + yn * yn + 1.0)
        return np.stack([xn * iz, yn * iz, iz]), np.stack([xn, yn])
    d = camera.rays(shape)
    J = np.ascontiguousarray(np.moveaxis(camera.projection_jacobian(d), (-2, -1), (0, 1)))
    return np.ascontiguousarray(np.moveaxis(d, -1, 0)), J


def _project_components(
    camera: CameraModel, x: FloatArray, y: FloatArray, z: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Pixel (col, row) of camera-frame points given as component images; NaN behind a pinhole camera."""
    if isinstance(camera, PinholeCamera):
        K = camera.K
        with np.errstate(divide="ignore", invalid="ignore"):
            iz = np.where(z > 1e-12, 1.0 / z, np.nan)
        xn, yn = x * iz, y * iz
        return K[0, 0] * xn + K[0, 1] * yn + K[0, 2], K[1, 1] * yn + K[1, 2]
    pix = camera.project(np.stack([x, y, z], axis=-1))
    return pix[..., 0], pix[..., 1]


def _windowed_solve(
    Ix: FloatArray,
    Iy: FloatArray,
    e: FloatArray,
    trans: tuple[FloatArray, FloatArray],
    flow_var: FloatArray | None,
    window: _Window,
    var_It: float,
    var_g: float,
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """Closed form (*) windowed: -W[N e] / W[N^2], its std and the aperture cosine^2.

    With ``flow_var`` None (a start value for the warped iterations) only
    relative weights ``1 / sqrt(W[N^2])`` are returned as std, and no cosine.
    """
    b0, b1 = trans
    N = Ix * b0 + Iy * b1
    with np.errstate(divide="ignore", invalid="ignore"):
        NN = N * N
        WNN = window.sum(NN)
        est = -window.sum(N * e) / WNN
        if flow_var is None:
            return est, 1.0 / np.sqrt(WNN), None
        var_r = var_It + flow_var * var_g
        std = np.sqrt(window.corr * window.sum_sq(NN * var_r)) / WNN
        cos2 = WNN / window.sum((Ix * Ix + Iy * Iy) * (b0 * b0 + b1 * b1))
    return est, std, cos2


def closed_form_inverse_range(
    pre: Mapping[int, tuple[FloatArray, FloatArray, FloatArray]],
    ref: int,
    pairs: Sequence[PairMotion],
    window: _Window,
    var_It: float,
    var_g: float,
    *,
    with_noise: bool,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The closed form on the unwarped frames, fused over the pairs.

    Parameters
    ----------
    pre
        Smoothed intensity and (col, row) gradients (H, W) of every frame by index.
    ref, pairs
        The reference frame and the pairs' motions.
    window, var_It, var_g
        Window sums and the noise variances of the temporal derivative and of one gradient component.
    with_noise
        True: std from the image noise and the aperture cosine^2 (the final
        estimate). False: relative weights only (a start value for the warped steps).

    Returns
    -------
    (H, W) fused inverse range (1/m), its std, and the best aperture cosine^2 over the pairs (zeros without noise).
    """
    h, w = pre[ref][0].shape
    s_ref, gx_ref, gy_ref = pre[ref]
    estimates, stds = [], []
    cos2_best = np.zeros((h, w), dtype=np.float32)
    for pair in pairs:
        s_k, gx_k, gy_k = pre[pair.k]
        Ix, Iy = 0.5 * (gx_ref + gx_k), 0.5 * (gy_ref + gy_k)
        a0, a1 = pair.rot
        b0, b1 = pair.trans
        e = (s_k - s_ref) + Ix * a0 + Iy * a1
        flow2 = a0 * a0 + a1 * a1 + 0.25 * (b0 * b0 + b1 * b1)  # rough |u|^2 (range ~2 m) for the noise term
        est, std, cos2 = _windowed_solve(Ix, Iy, e, pair.trans, flow2 if with_noise else None, window, var_It, var_g)
        estimates.append(est)
        stds.append(std)
        if cos2 is not None:
            cos2_best = np.fmax(cos2_best, np.nan_to_num(cos2))
    inv_range, inv_std = fuse_inverse_range(estimates, stds)
    return inv_range, inv_std, cos2_best


def linearise(
    gx_ref: FloatArray,
    gy_ref: FloatArray,
    pairs: Sequence[PairMotion],
    window: _Window,
    var_It: float,
    cos2_best: FloatArray,
) -> tuple[list[Linearisation], FloatArray]:
    """The fixed linearisation of every pair at the reference gradient, and the updated best aperture cosine^2."""
    lin: list[Linearisation] = []
    for pair in pairs:
        b0, b1 = pair.trans
        N = gx_ref * b0 + gy_ref * b1
        with np.errstate(divide="ignore", invalid="ignore"):
            NN = N * N
            WNN = window.sum(NN)
            lin.append((N, WNN, np.sqrt(window.corr * window.sum_sq(NN * var_It)) / WNN))
            cos2 = WNN / window.sum((gx_ref * gx_ref + gy_ref * gy_ref) * (b0 * b0 + b1 * b1))
        cos2_best = np.fmax(cos2_best, np.nan_to_num(cos2))
    return lin, cos2_best


def warped_residual(
    s_k: FloatArray,
    s_ref: FloatArray,
    gx_ref: FloatArray,
    gy_ref: FloatArray,
    r: FloatArray,
    dc: FloatArray,
    T_k_ref: FloatArray,
    camera: CameraModel,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Frame k's smoothed intensity warped onto the reference at range ``r`` (H, W), minus the reference's.

    ``dc`` (3, H, W) unit rays of the reference camera, ``T_k_ref`` (4, 4) maps
    them into camera k. Returns the residual (0 where the warp leaves frame k) and the inside mask.
    """
    h, w = s_ref.shape
    R, t = T_k_ref[:3, :3], T_k_ref[:3, 3]
    X = [r * (R[i, 0] * dc[0] + R[i, 1] * dc[1] + R[i, 2] * dc[2]) + t[i] for i in range(3)]
    pc, pr = _project_components(camera, X[0], X[1], X[2])
    inside = np.isfinite(pc) & np.isfinite(pr) & (pc >= 0) & (pc <= w - 1) & (pr >= 0) & (pr <= h - 1)
    pc = np.where(inside, pc, 0.0)
    pr = np.where(inside, pr, 0.0)
    warped = cv2.remap(
        s_k,
        pc.astype(np.float32),
        pr.astype(np.float32),
        cv2.INTER_LANCZOS4,
        borderMode=cv2.BORDER_REPLICATE,
    )
    warped += gx_ref * (pc - np.rint(pc * 32.0) / 32.0) + gy_ref * (pr - np.rint(pr * 32.0) / 32.0)
    e = np.where(inside, warped - s_ref, 0.0)
    return e, inside


def gauss_newton_step(
    inv_range: FloatArray,
    q_lo: float,
    pre: Mapping[int, tuple[FloatArray, FloatArray, FloatArray]],
    ref: int,
    pairs: Sequence[PairMotion],
    lin: Sequence[Linearisation],
    dc: FloatArray,
    camera: CameraModel,
    window: _Window,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """One warped step: the new inverse range (H, W, 1/m), its std, and the pixels outside every other frame.

    Non-positive or non-finite inverse ranges are replaced by the median of the
    good ones (1 if none) and the inverse range is clipped at ``q_lo`` before warping.
    """
    s_ref, gx_ref, gy_ref = pre[ref]
    h, w = s_ref.shape
    good = np.isfinite(inv_range) & (inv_range > 0)
    fill = float(np.median(inv_range[good])) if good.any() else 1.0
    r = (1.0 / np.where(good, np.clip(inv_range, q_lo, None), fill)).astype(np.float32)  # current range
    q = 1.0 / r
    deltas, stds = [], []
    outside = np.ones((h, w), dtype=bool)
    for pair, (N, WNN, std) in zip(pairs, lin, strict=True):
        e, inside = warped_residual(pre[pair.k][0], s_ref, gx_ref, gy_ref, r, dc, pair.T_k_ref, camera)
        with np.errstate(divide="ignore", invalid="ignore"):
            est = -window.sum(N * e) / WNN
        deltas.append(np.where(inside, est, np.nan))
        stds.append(np.where(inside, std, np.nan))
        outside &= ~inside
    delta, inv_std = fuse_inverse_range(deltas, stds)
    return q + delta, inv_std, outside


def fuse_inverse_range(inv_ranges: Sequence[ArrayLike], inv_stds: Sequence[ArrayLike]) -> tuple[FloatArray, FloatArray]:
    """Inverse-variance weighted mean of inverse-range estimates (each (H, W), 1/m) and its standard deviation.

    Estimates that are NaN or have non-positive/non-finite std are left out
    per pixel; a pixel with no estimate gets NaN. The estimates are treated
    as independent (pairs sharing a reference frame are not quite: the fused
    std is then somewhat optimistic).
    """
    if len(inv_ranges) == 0 or len(inv_ranges) != len(inv_stds):
        raise InputError("need one std per inverse-range estimate, and at least one", field="inv_ranges")
    num = None
    den = None
    for x, s in zip(inv_ranges, inv_stds, strict=True):
        xa = np.asarray(x)
        sa = np.asarray(s)
        if not np.issubdtype(xa.dtype, np.floating):
            xa = xa.astype(float)
        ok = np.isfinite(xa) & np.isfinite(sa) & (sa > 0)
        w = np.where(ok, 1.0 / np.where(ok, sa, 1.0) ** 2, 0.0)
        num = w * np.where(ok, xa, 0.0) if num is None else num + w * np.where(ok, xa, 0.0)
        den = w if den is None else den + w
    assert num is not None and den is not None
    with np.errstate(divide="ignore", invalid="ignore"):
        fused = np.where(den > 0, num / den, np.nan)
        std = np.where(den > 0, 1.0 / np.sqrt(den), np.nan)
    return fused, std


def assemble_result(
    inv_range: Image,
    inv_std: Image,
    *,
    outside: NDArray[np.bool_],
    texture: Image,
    cos2_best: Image,
    sin_foe_best: Image,
    var_g: float,
    margin: int,
    min_texture_sigmas: float,
    max_aperture_deg: float,
    foe_min_deg: float,
    max_rel_std: float,
    max_range_m: float,
    ref: int,
    pairs: tuple[tuple[int, int], ...],
    noise_sigma: float,
    velocities: tuple[CameraVelocity, ...],
) -> RangeResult:
    """Masks (:class:`Invalid` bits), range, relative std and confidence from the fused inverse range.

    Parameters
    ----------
    inv_range, inv_std
        (H, W) fused inverse range and its std, 1/m.
    outside
        (H, W) pixels that warped outside every other frame.
    texture
        (H, W) window sum of the squared reference gradient.
    cos2_best, sin_foe_best
        (H, W) best aperture cosine^2 and focus-of-expansion sine over the pairs.
    var_g
        Noise variance of one gradient component.
    margin
        Border width in pixels (derivative support + 1).
    min_texture_sigmas, max_aperture_deg, foe_min_deg, max_rel_std, max_range_m
        Validity thresholds (see :class:`Invalid`).
    ref, pairs, noise_sigma, velocities
        Carried into the :class:`RangeResult`.
    """
    h, w = inv_range.shape
    reasons = np.zeros((h, w), dtype=np.uint16)
    border = np.ones((h, w), dtype=bool)
    border[margin : h - margin, margin : w - margin] = False
    reasons[border | outside] |= np.uint16(Invalid.BORDER)
    reasons[texture < (min_texture_sigmas**2) * 2.0 * var_g] |= np.uint16(Invalid.NO_TEXTURE)
    reasons[cos2_best < math.cos(math.radians(max_aperture_deg)) ** 2] |= np.uint16(Invalid.APERTURE)
    reasons[sin_foe_best < math.sin(math.radians(foe_min_deg))] |= np.uint16(Invalid.NEAR_FOE)
    finite = np.isfinite(inv_range) & np.isfinite(inv_std)
    reasons[~finite] |= np.uint16(Invalid.NONFINITE)
    with np.errstate(invalid="ignore", divide="ignore"):
        reasons[finite & (inv_range <= 0)] |= np.uint16(Invalid.NOT_POSITIVE)
        range_raw = np.where(finite & (inv_range > 0), 1.0 / inv_range, np.nan)
        rel_std = np.where(finite & (inv_range > 0), inv_std / inv_range, np.inf)
    reasons[np.isfinite(range_raw) & (range_raw > max_range_m)] |= np.uint16(Invalid.TOO_FAR)
    reasons[~(rel_std <= max_rel_std)] |= np.uint16(Invalid.LOW_CONFIDENCE)
    valid = reasons == 0
    confidence = np.where(valid, 1.0 / (1.0 + np.where(np.isfinite(rel_std), rel_std, 0.0)), 0.0)
    return RangeResult(
        range_m=np.where(valid, range_raw, np.nan).astype(float),
        inv_range_per_m=inv_range.astype(float),
        inv_range_std_per_m=inv_std.astype(float),
        rel_std=rel_std.astype(float),
        confidence=confidence.astype(float),
        valid=valid,
        reasons=reasons,
        ref=ref,
        pairs=pairs,
        noise_sigma=noise_sigma,
        velocities=velocities,
    )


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
        )
        initial_inv_range = upsample_inverse_range(coarse.inv_range_per_m, (h, w))
        iterations = max(iterations, 1)
    start = check_start(initial_inv_range, (h, w), iterations)
    Tw = check_motion_inputs(n, ref, max_gap, iterations, smoothing_sigma_px, window_sigma_px, T_world_cam, velocity)
    dc, J = _rays_and_jacobian(camera, (h, w))  # float32 inside: image noise >> 1e-7
    dc, J = dc.astype(np.float32, copy=False), J.astype(np.float32, copy=False)
    pairs = pair_motions(camera, dc, J, n, ref, max_gap, Tw, velocity)
    sigma_n = float(noise_sigma) if noise_sigma is not None else estimate_noise_sigma(f[ref])
    if not (math.isfinite(sigma_n) and sigma_n > 0):
        raise InputError(f"noise_sigma must be finite and > 0, got {noise_sigma}", field="noise_sigma")
    ker = _kernels(float(smoothing_sigma_px))
    var_It = 2.0 * sigma_n**2 * ker.gain_smooth  # difference of two smoothed frames
    var_g = 0.5 * sigma_n**2 * ker.gain_deriv  # average of two frames' gradients, per component
    window = _Window.make(window_sigma_px, ker)
    pre = _prefilter(f, ref, [p.k for p in pairs], ker, gradients=start is None)
    _, gx_ref, gy_ref = pre[ref]

    # Closed form on the unwarped frames.
    sin_foe_best = foe_sine(dc, pairs)
    inv_std: FloatArray | None
    if start is None:
        inv_range, inv_std, cos2_best = closed_form_inverse_range(
            pre, ref, pairs, window, var_It, var_g, with_noise=not iterations
        )
    else:
        inv_range, inv_std, cos2_best = start, None, np.zeros((h, w), dtype=np.float32)

    # Gauss-Newton: warp with the exact finite motion at the current inverse range, solve for the correction.
    outside = np.zeros((h, w), dtype=bool)
    if iterations:
        q_lo = 1.0 / min(max_range_m, 1e6)
        lin, cos2_best = linearise(gx_ref, gy_ref, pairs, window, var_It, cos2_best)
    for _ in range(iterations):
        inv_range, inv_std, outside = gauss_newton_step(inv_range, q_lo, pre, ref, pairs, lin, dc, camera, window)
    assert inv_std is not None

    return assemble_result(
        inv_range,
        inv_std,
        outside=outside,
        texture=window.sum(gx_ref**2 + gy_ref**2),
        cos2_best=cos2_best,
        sin_foe_best=sin_foe_best,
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
