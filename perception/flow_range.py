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
parallel; here vectorised over the whole image).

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
range information at all, :class:`~estimation.errors.DegenerateError`), and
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
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cache

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import (
    CameraModel,
    PinholeCamera,
    SphericalCamera,
    as_transform,
    camera_model,
    invert_transform,
    transform_from_twist,
    twist_from_transform,
)

__all__ = [
    "CameraVelocity",
    "Invalid",
    "RangeResult",
    "motion_field",
    "inverse_range_from_derivatives",
    "estimate_noise_sigma",
    "fuse_inverse_range",
    "range_from_flow",
    "range_to_points",
]

FloatArray = NDArray[np.float64]

#: Translations below this (metres per pair) count as zero.
MIN_TRANSLATION_M = 1e-9


# --------------------------------------------------------------------------- motion


@dataclass(frozen=True)
class CameraVelocity:
    """Known camera motion per frame interval, in the camera's own frame (OpenCV axes).

    ``omega`` (3,) rad per frame, ``v`` (3,) metres per frame: the body twist,
    so that the camera pose advances as ``T_world_cam(t + 1) = T_world_cam(t) exp(hat(omega, v))``.
    """

    omega: FloatArray
    v: FloatArray

    @staticmethod
    def from_poses(T_world_a: ArrayLike, T_world_b: ArrayLike) -> CameraVelocity:
        """The constant body twist ``log(T_a_b)`` that moves camera pose a onto pose b in one unit of time."""
        Ta = as_transform(T_world_a, field="T_world_cam")
        Tb = as_transform(T_world_b, field="T_world_cam")
        xi = twist_from_transform(invert_transform(Ta) @ Tb)
        return CameraVelocity(xi[:3], xi[3:])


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


def motion_field(
    camera: CameraModel, shape: tuple[int, int], velocity: CameraVelocity
) -> tuple[FloatArray, FloatArray]:
    """Rotational flow and translational flow per unit inverse range, both (H, W, 2) px per frame.

    The image flow of a static point at range ``rho`` along pixel p's ray is
    ``u_rot[p] + u_trans_unit[p] / rho`` (``u_trans_unit`` in px m per frame).
    Columns first: ``[..., 0]`` is the column (x) flow, ``[..., 1]`` the row (y) flow.
    """
    d = camera.rays(shape)
    J = camera.projection_jacobian(d)
    omega = np.asarray(velocity.omega, dtype=float).reshape(3)
    v = np.asarray(velocity.v, dtype=float).reshape(3)
    Jc = np.ascontiguousarray(np.moveaxis(J, (-2, -1), (0, 1)))
    rot, trans = _flow_components(Jc, np.ascontiguousarray(np.moveaxis(d, -1, 0)), omega, v)
    return np.stack(rot, axis=-1), np.stack(trans, axis=-1)


def inverse_range_from_derivatives(
    Ix: ArrayLike, Iy: ArrayLike, It: ArrayLike, rot_flow: ArrayLike, trans_flow_unit: ArrayLike
) -> FloatArray:
    """The closed form (*) per pixel: ``1/rho = -(It + g . u_rot) / (g . u_trans_unit)``, 1/m.

    ``Ix``, ``Iy`` (H, W) intensity per pixel (column and row direction),
    ``It`` (H, W) intensity per frame, flows (H, W, 2) from :func:`motion_field`.
    Pixels where ``g . u_trans_unit == 0`` get NaN (use :func:`range_from_flow`
    for masks and confidence).
    """
    Ix, Iy, It = (np.asarray(a, dtype=float) for a in (Ix, Iy, It))
    a = np.asarray(rot_flow, dtype=float)
    b = np.asarray(trans_flow_unit, dtype=float)
    num = It + Ix * a[..., 0] + Iy * a[..., 1]
    den = Ix * b[..., 0] + Iy * b[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = -num / den
    out[den == 0] = np.nan
    return out


# --------------------------------------------------------------------------- derivatives and noise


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


@dataclass(frozen=True)
class _Kernels:
    """1-D taps (correlation) of the smoothing Gaussian and of its derivative, and their noise gains."""

    smooth: FloatArray
    deriv: FloatArray
    gain_smooth: float  # sum of squared 2-D taps of the smoothing filter
    gain_deriv: float  # sum of squared 2-D taps of the derivative filter (x or y)
    radius: int


@cache
def _kernels(smoothing_sigma_px: float) -> _Kernels:
    if smoothing_sigma_px > 0:
        radius = int(math.ceil(3.0 * smoothing_sigma_px))
        x = np.arange(-radius, radius + 1, dtype=float)
        g = np.exp(-0.5 * (x / smoothing_sigma_px) ** 2)
        g /= g.sum()
        dg = x * g / np.sum(x * x * g)  # exact on linear ramps: sum_j dg_j * j = 1
    else:
        radius = 1
        g = np.array([0.0, 1.0, 0.0])
        dg = np.array([-0.5, 0.0, 0.5])
    gs = float(np.sum(g**2))
    return _Kernels(g.astype(np.float32), dg.astype(np.float32), gs * gs, float(np.sum(dg**2)) * gs, radius)


def _filter(img: FloatArray, kx: FloatArray, ky: FloatArray) -> FloatArray:
    """Separable correlation with replicated borders (OpenCV)."""
    return cv2.sepFilter2D(img, cv2.CV_32F, kx, ky, borderType=cv2.BORDER_REPLICATE)


def _smooth_and_gradient(frame: FloatArray, k: _Kernels) -> tuple[FloatArray, FloatArray, FloatArray]:
    s = _filter(frame, k.smooth, k.smooth)
    gx = _filter(frame, k.deriv, k.smooth)
    gy = _filter(frame, k.smooth, k.deriv)
    return s, gx, gy


# --------------------------------------------------------------------------- result and fusion


class Invalid(enum.IntFlag):
    """Why a pixel has no range (bits of :attr:`RangeResult.reasons`; 0 = valid)."""

    BORDER = 1  #: within the derivative (and window) support of the image edge
    NO_TEXTURE = 2  #: intensity gradient not above the noise
    APERTURE = 4  #: gradient (nearly) orthogonal to the translational flow
    NEAR_FOE = 8  #: ray within ``foe_min_deg`` of the focus of expansion/contraction
    NOT_POSITIVE = 16  #: inverse range <= 0: negative or infinite range
    TOO_FAR = 32  #: range beyond ``max_range_m``
    LOW_CONFIDENCE = 64  #: relative range standard deviation above ``max_rel_std``
    NONFINITE = 128  #: no estimate (non-finite derivatives or motion field)


@dataclass(frozen=True)
class RangeResult:
    """Range image of the reference frame and its uncertainty; all (H, W).

    ``range_m``: distance from the camera centre along each pixel's ray,
    metres, NaN where invalid. ``inv_range_per_m``: the fused inverse range
    (1/m) at every pixel where it is defined, before masking.
    ``inv_range_std_per_m``: its standard deviation propagated from the image
    noise. ``rel_std``: first-order relative standard deviation of the range
    (``std(1/rho) * rho``). ``confidence`` = ``1 / (1 + rel_std)`` in [0, 1],
    0 where invalid. ``reasons``: :class:`Invalid` bits, 0 where valid.
    """

    range_m: FloatArray
    inv_range_per_m: FloatArray
    inv_range_std_per_m: FloatArray
    rel_std: FloatArray
    confidence: FloatArray
    valid: NDArray[np.bool_]
    reasons: NDArray[np.uint16]
    ref: int
    pairs: tuple[tuple[int, int], ...]
    noise_sigma: float
    velocities: tuple[CameraVelocity, ...] = field(repr=False, default=())

    @property
    def valid_fraction(self) -> float:
        """Share of pixels with a valid range."""
        return float(np.mean(self.valid))

    def reason_counts(self) -> dict[str, int]:
        """Pixels per :class:`Invalid` reason (a pixel may have several)."""
        return {str(r.name).lower(): int(np.count_nonzero(self.reasons & int(r))) for r in Invalid}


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


# --------------------------------------------------------------------------- estimator


def _check_frames(frames: ArrayLike) -> FloatArray:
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


@dataclass(frozen=True)
class _Pair:
    k: int
    velocity: CameraVelocity
    T_k_ref: FloatArray  # maps reference-camera points into camera k
    rot: tuple[FloatArray, FloatArray]  # (col, row) rotational flow, each (H, W)
    trans: tuple[FloatArray, FloatArray]  # (col, row) translational flow per unit inverse range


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
    f = _check_frames(frames)
    n, h, w = f.shape
    if pyramid_levels < 1:
        raise InputError(f"pyramid_levels must be >= 1, got {pyramid_levels}", field="pyramid_levels")
    if pyramid_levels > 1 and min(h, w) // 2 >= 16:
        coarse_frames = np.stack([cv2.pyrDown(fr) for fr in f])
        ch, cw = coarse_frames.shape[1:]
        coarse_cam: CameraModel
        if isinstance(camera, PinholeCamera):
            # cv2.pyrDown keeps the even pixels: fine (col, row) = 2 * coarse (col, row).
            coarse_cam = PinholeCamera.from_K(np.diag([0.5, 0.5, 1.0]) @ camera.K)
        else:
            coarse_cam = SphericalCamera(camera.theta[::2, ::2][:ch, :cw], camera.phi[::2, ::2][:ch, :cw])
        coarse = range_from_flow(
            coarse_frames,
            coarse_cam,
            T_world_cam=T_world_cam,
            velocity=velocity,
            ref=ref,
            max_gap=max_gap,
            smoothing_sigma_px=smoothing_sigma_px,
            window_sigma_px=window_sigma_px,
            iterations=max(iterations, 1),
            noise_sigma=None if noise_sigma is None else noise_sigma * 0.2734375,  # pyrDown noise gain
            max_range_m=max_range_m,
            pyramid_levels=pyramid_levels - 1,
        )
        q_c = coarse.inv_range_per_m
        good = np.isfinite(q_c) & (q_c > 0)
        q_c = np.where(good, q_c, np.median(q_c[good]) if good.any() else 1.0).astype(np.float32)
        cols, rows = np.meshgrid(np.arange(w, dtype=np.float32) / 2, np.arange(h, dtype=np.float32) / 2)
        initial_inv_range = cv2.remap(q_c, cols, rows, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        iterations = max(iterations, 1)
    if initial_inv_range is not None:
        initial_inv_range = np.asarray(initial_inv_range, dtype=np.float32)
        if initial_inv_range.shape != (h, w):
            raise InputError(f"initial_inv_range must be {(h, w)}, got {initial_inv_range.shape}", field="initial")
        if iterations < 1:
            raise InputError("initial_inv_range needs iterations >= 1", field="iterations")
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
    dc, J = _rays_and_jacobian(camera, (h, w))  # float32 inside: image noise >> 1e-7
    dc, J = dc.astype(np.float32, copy=False), J.astype(np.float32, copy=False)
    partners = [k for k in range(max(0, ref - max_gap), min(n, ref + max_gap + 1)) if k != ref]
    pairs: list[_Pair] = []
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
        pairs.append(_Pair(k, vel, invert_transform(T_ref_k), rot, trans))
    if not pairs:
        raise DegenerateError(
            "range from image flow",
            f"the camera does not translate between frame {ref} and frames {partners} "
            "(rotational flow does not depend on range)",
        )
    sigma_n = float(noise_sigma) if noise_sigma is not None else estimate_noise_sigma(f[ref])
    if not (math.isfinite(sigma_n) and sigma_n > 0):
        raise InputError(f"noise_sigma must be finite and > 0, got {noise_sigma}", field="noise_sigma")
    ker = _kernels(float(smoothing_sigma_px))
    var_It = 2.0 * sigma_n**2 * ker.gain_smooth  # difference of two smoothed frames
    var_g = 0.5 * sigma_n**2 * ker.gain_deriv  # average of two frames' gradients, per component

    if window_sigma_px > 0:
        wr = int(math.ceil(3.0 * window_sigma_px))
        wk = cv2.getGaussianKernel(2 * wr + 1, window_sigma_px, cv2.CV_32F).ravel()
        wk2 = wk**2

        def window(x: FloatArray) -> FloatArray:
            return _filter(x, wk, wk)

        # Noise of neighbouring residuals is correlated through the pre-smoothing g: the variance of
        # sum_j w_j N_j r_j is about N^2 * 2 sigma^2 * sum((w * g)^2), not N^2 * var(r) * sum(w^2).
        wg = np.convolve(wk, ker.smooth)
        corr = (float(np.sum(wg**2)) / float(np.sum(wk2))) ** 2 / ker.gain_smooth

        def window_sq(x: FloatArray) -> FloatArray:  # sum_j w_j^2 x_j, inflated for correlated residuals
            return corr * _filter(x, wk2, wk2)
    else:
        wr = 0

        def window(x: FloatArray) -> FloatArray:
            return x

        window_sq = window

    pre = {ref: _smooth_and_gradient(f[ref].astype(np.float32), ker)}
    for p_ in pairs:  # the warped steps need only the other frames' smoothed intensities
        fk = f[p_.k].astype(np.float32)
        pre[p_.k] = (
            (_filter(fk, ker.smooth, ker.smooth), fk, fk)
            if initial_inv_range is not None
            else _smooth_and_gradient(fk, ker)
        )
    s_ref, gx_ref, gy_ref = pre[ref]

    def solve(
        Ix: FloatArray, Iy: FloatArray, e: FloatArray, pair: _Pair, flow_var: FloatArray | None
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """Closed form (*) windowed: -W[N e] / W[N^2], its std and the aperture cosine^2.

        With ``flow_var`` None (a start value for the warped iterations) only
        relative weights ``1 / sqrt(W[N^2])`` are returned as std, and no cosine.
        """
        b0, b1 = pair.trans
        N = Ix * b0 + Iy * b1
        with np.errstate(divide="ignore", invalid="ignore"):
            NN = N * N
            WNN = window(NN)
            est = -window(N * e) / WNN
            if flow_var is None:
                return est, 1.0 / np.sqrt(WNN), None
            var_r = var_It + flow_var * var_g
            std = np.sqrt(window_sq(NN * var_r)) / WNN
            cos2 = WNN / window((Ix * Ix + Iy * Iy) * (b0 * b0 + b1 * b1))
        return est, std, cos2

    # Closed form on the unwarped frames.
    estimates, stds = [], []
    cos2_best = np.zeros((h, w), dtype=np.float32)
    sin_foe_best = np.zeros((h, w), dtype=np.float32)
    for pair in pairs:
        vhat = pair.velocity.v / np.linalg.norm(pair.velocity.v)
        cos_foe = np.abs(dc[0] * vhat[0] + dc[1] * vhat[1] + dc[2] * vhat[2])
        sin_foe_best = np.fmax(sin_foe_best, np.sqrt(np.clip(1.0 - cos_foe * cos_foe, 0.0, None)))
        if initial_inv_range is not None:
            continue
        s_k, gx_k, gy_k = pre[pair.k]
        Ix, Iy = 0.5 * (gx_ref + gx_k), 0.5 * (gy_ref + gy_k)
        a0, a1 = pair.rot
        b0, b1 = pair.trans
        e = (s_k - s_ref) + Ix * a0 + Iy * a1
        flow2 = a0 * a0 + a1 * a1 + 0.25 * (b0 * b0 + b1 * b1)  # rough |u|^2 (range ~2 m) for the noise term
        est, std, cos2 = solve(Ix, Iy, e, pair, None if iterations else flow2)
        estimates.append(est)
        stds.append(std)
        if cos2 is not None:
            cos2_best = np.fmax(cos2_best, np.nan_to_num(cos2))
    if initial_inv_range is None:
        inv_range, inv_std = fuse_inverse_range(estimates, stds)
    else:
        inv_range = initial_inv_range

    # Gauss-Newton: warp with the exact finite motion at the current inverse range, solve for the correction.
    # After warping the residual displacement is near zero, so the reference gradient alone linearises the
    # constraint and N = g_ref . u_trans_unit (hence W[N^2] and the noise std) is fixed across iterations.
    # Warping is OpenCV's bicubic remap, which rounds positions to 1/32 px; the rounding residual is added
    # back to first order with the gradient (exact to (1/64 px)^2), so the warp has no quantisation bias.
    outside = np.zeros((h, w), dtype=bool)
    if iterations:
        q_lo = 1.0 / min(max_range_m, 1e6)
        s32 = {p.k: pre[p.k][0] for p in pairs}
        lin = []
        for pair in pairs:
            b0, b1 = pair.trans
            N = gx_ref * b0 + gy_ref * b1
            with np.errstate(divide="ignore", invalid="ignore"):
                NN = N * N
                WNN = window(NN)
                lin.append((N, WNN, np.sqrt(window_sq(NN * var_It)) / WNN))
                cos2 = WNN / window((gx_ref * gx_ref + gy_ref * gy_ref) * (b0 * b0 + b1 * b1))
            cos2_best = np.fmax(cos2_best, np.nan_to_num(cos2))
    for _ in range(iterations):
        good = np.isfinite(inv_range) & (inv_range > 0)
        fill = float(np.median(inv_range[good])) if good.any() else 1.0
        r = (1.0 / np.where(good, np.clip(inv_range, q_lo, None), fill)).astype(np.float32)  # current range
        q = 1.0 / r
        deltas, stds = [], []
        outside = np.ones((h, w), dtype=bool)
        for pair, (N, WNN, std) in zip(pairs, lin, strict=True):
            R, t = pair.T_k_ref[:3, :3], pair.T_k_ref[:3, 3]
            X = [r * (R[i, 0] * dc[0] + R[i, 1] * dc[1] + R[i, 2] * dc[2]) + t[i] for i in range(3)]
            pc, pr = _project_components(camera, X[0], X[1], X[2])
            inside = np.isfinite(pc) & np.isfinite(pr) & (pc >= 0) & (pc <= w - 1) & (pr >= 0) & (pr <= h - 1)
            pc = np.where(inside, pc, 0.0)
            pr = np.where(inside, pr, 0.0)
            warped = cv2.remap(
                s32[pair.k],
                pc.astype(np.float32),
                pr.astype(np.float32),
                cv2.INTER_LANCZOS4,
                borderMode=cv2.BORDER_REPLICATE,
            )
            warped += gx_ref * (pc - np.rint(pc * 32.0) / 32.0) + gy_ref * (pr - np.rint(pr * 32.0) / 32.0)
            e = np.where(inside, warped - s_ref, 0.0)
            with np.errstate(divide="ignore", invalid="ignore"):
                est = -window(N * e) / WNN
            deltas.append(np.where(inside, est, np.nan))
            stds.append(np.where(inside, std, np.nan))
            outside &= ~inside
        delta, inv_std = fuse_inverse_range(deltas, stds)
        inv_range = q + delta

    reasons = np.zeros((h, w), dtype=np.uint16)
    margin = ker.radius + 1  # the window near the edge sees replicated pixels: left to the confidence
    border = np.ones((h, w), dtype=bool)
    border[margin : h - margin, margin : w - margin] = False
    reasons[border | outside] |= np.uint16(Invalid.BORDER)
    grad2 = window(gx_ref**2 + gy_ref**2)
    reasons[grad2 < (min_texture_sigmas**2) * 2.0 * var_g] |= np.uint16(Invalid.NO_TEXTURE)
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
        pairs=tuple((ref, p.k) for p in pairs),
        noise_sigma=sigma_n,
        velocities=tuple(p.velocity for p in pairs),
    )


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


# --------------------------------------------------------------------------- to the world


def range_to_points(range_m: ArrayLike, camera: CameraModel | ArrayLike, T_world_cam: ArrayLike) -> FloatArray:
    """World points (N, 3), metres, of every finite pixel of ``range_m`` (H, W), in row-major pixel order.

    ``camera`` is a :class:`PinholeCamera`/:class:`SphericalCamera` or a (3, 3)
    ``K``; ``T_world_cam`` (4, 4) is the pose of the camera that saw the range
    image. A camera point is ``range * ray``; the world point is ``T_world_cam`` applied to it.
    """
    r = np.asarray(range_m, dtype=float)
    if r.ndim != 2:
        raise InputError(f"range image must be (H, W), got {r.shape}", field="range_m")
    cam = camera if isinstance(camera, (PinholeCamera, SphericalCamera)) else camera_model(K=camera)
    T = as_transform(T_world_cam, field="T_world_cam")
    d = cam.rays(r.shape)
    ok = np.isfinite(r)
    p_cam = d[ok] * r[ok][:, None]
    return p_cam @ T[:3, :3].T + T[:3, 3]
