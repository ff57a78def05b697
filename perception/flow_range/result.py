"""The range result, its validity codes, and inverse-variance fusion of inverse-range estimates."""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.perception.flow_range._jit import device, kernel, prange
from calgraph.perception.flow_range.motion import CameraVelocity

__all__ = ["Invalid", "RangeResult", "fuse_inverse_range", "assemble_result"]

FloatArray = NDArray[np.float64]
#: float64, or float32 for the images the estimator works on
Image = NDArray[np.floating[Any]]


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


# The bits as plain ints, for the kernels.
_BORDER, _NO_TEXTURE, _APERTURE, _NEAR_FOE = (
    int(b) for b in (Invalid.BORDER, Invalid.NO_TEXTURE, Invalid.APERTURE, Invalid.NEAR_FOE)
)
_NOT_POSITIVE, _TOO_FAR, _LOW_CONFIDENCE, _NONFINITE = (
    int(b) for b in (Invalid.NOT_POSITIVE, Invalid.TOO_FAR, Invalid.LOW_CONFIDENCE, Invalid.NONFINITE)
)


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


@device
def fuse_add(num: Any, den: Any, x: Any, s: Any, one: Any) -> tuple[Any, Any]:
    """Add the estimate ``x`` with std ``s`` to the running sums ``sum w x`` and ``sum w``, ``w = 1 / s^2``.

    Left out (the sums returned as they are) unless ``x`` and ``s`` are finite and ``s > 0``. ``one``: 1 in
    the dtype of the sums. (Comparisons instead of ``isfinite`` and ``and``: they keep the loops vectorisable.)
    """
    ok = (abs(x) < np.inf) & (s > 0) & (s < np.inf)
    wgt = one / (s * s)
    if ok:
        num = num + wgt * x
        den = den + wgt
    return num, den


@device
def fuse_final(num: Any, den: Any, one: Any) -> tuple[Any, Any]:
    """The fused estimate ``num / den`` and its std ``1 / sqrt(den)``; NaN, NaN without an estimate (``den`` 0)."""
    zero = one - one
    nan = zero / zero  # NaN in the dtype of the sums
    fused, std = num / den, one / np.sqrt(den)
    if not den > 0:
        fused, std = nan, nan
    return fused, std


@device
def nan_to_num32(x: Any) -> Any:
    """``numpy.nan_to_num`` of a float32: NaN -> 0, +-inf -> +-float32 max."""
    big = np.float32(3.4028235e38)
    y = x
    if x != x:
        y = np.float32(0.0)
    if x == np.inf:
        y = big
    if x == -np.inf:
        y = -big
    return y


@kernel
def _fuse_kernel(x: FloatArray, s: FloatArray) -> tuple[FloatArray, FloatArray]:
    n_est, n = x.shape
    fused = np.empty(n, dtype=np.float64)
    std = np.empty(n, dtype=np.float64)
    for i in prange(n):
        num, den = 0.0, 0.0
        for p in range(n_est):
            num, den = fuse_add(num, den, x[p, i], s[p, i], 1.0)
        fused[i], std[i] = fuse_final(num, den, 1.0)
    return fused, std


def fuse_inverse_range(inv_ranges: Sequence[ArrayLike], inv_stds: Sequence[ArrayLike]) -> tuple[FloatArray, FloatArray]:
    """Inverse-variance weighted mean of inverse-range estimates (each (H, W), 1/m) and its standard deviation.

    Estimates that are NaN or have non-positive/non-finite std are left out
    per pixel; a pixel with no estimate gets NaN. The estimates are treated
    as independent (pairs sharing a reference frame are not quite: the fused
    std is then somewhat optimistic). Shapes broadcast; the result is float64.
    """
    if len(inv_ranges) == 0 or len(inv_ranges) != len(inv_stds):
        raise InputError("need one std per inverse-range estimate, and at least one", field="inv_ranges")
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (*inv_ranges, *inv_stds)))
    shape = arrays[0].shape
    n = len(inv_ranges)
    x = np.stack([a.ravel() for a in arrays[:n]])
    s = np.stack([a.ravel() for a in arrays[n:]])
    fused, std = _fuse_kernel(x, s)
    return fused.reshape(shape), std.reshape(shape)


@kernel
def _masks_kernel(
    inv_range: Image,
    inv_std: Image,
    outside: NDArray[np.bool_],
    texture: Image,
    cos2_best: Image,
    WNN: Image,
    Wgu: Image,
    rays: Image,
    vhat: Image,
    thresholds: Image,
    sin_foe_min: float,
    margin: int,
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.uint16], FloatArray, FloatArray]:
    """Range, relative std, confidence (float64, from float32 arithmetic), :class:`Invalid` bits, and the inverse
    range and its std as float64, per pixel.

    The best aperture cosine^2 is ``cos2_best`` raised to ``W[N^2] / W[|g|^2 |u|^2]`` of the warped steps' pairs
    (``WNN``, ``Wgu`` (P, H, W), P = 0 without warped steps); the focus-of-expansion sine is the largest over the
    pairs' unit translations ``vhat`` (P', 3) of the sine of their angle with the unit ``rays`` (3, H, W).
    ``thresholds`` float32: texture, aperture cosine^2, range, relative std.
    """
    h, w = inv_range.shape
    inv64 = np.empty((h, w), dtype=np.float64)
    std64 = np.empty((h, w), dtype=np.float64)
    range_m = np.empty((h, w), dtype=np.float64)
    rel_std = np.empty((h, w), dtype=np.float64)
    confidence = np.empty((h, w), dtype=np.float64)
    reasons = np.empty((h, w), dtype=np.uint16)
    tex_min, cos2_min, range_max, rel_max = thresholds[0], thresholds[1], thresholds[2], thresholds[3]
    one = np.float32(1.0)
    nan, inf, zero = np.float32(np.nan), np.float32(np.inf), np.float32(0.0)
    for i in prange(h):
        for j in range(w):
            q, s = inv_range[i, j], inv_std[i, j]
            inv64[i, j], std64[i, j] = q, s
            cos2 = cos2_best[i, j]
            for p in range(WNN.shape[0]):
                cos2 = max(cos2, nan_to_num32(WNN[p, i, j] / Wgu[p, i, j]))
            sin_foe = 0.0
            for p in range(vhat.shape[0]):
                c = abs(rays[0, i, j] * vhat[p, 0] + rays[1, i, j] * vhat[p, 1] + rays[2, i, j] * vhat[p, 2])
                sin_foe = max(sin_foe, np.sqrt(max(1.0 - c * c, 0.0)))
            # comparisons, not isfinite and and/or: the loop stays vectorisable; NaN compares False
            border = (i < margin) | (i >= h - margin) | (j < margin) | (j >= w - margin) | outside[i, j]
            finite = (abs(q) < inf) & (abs(s) < inf)
            positive = finite & (q > 0)
            r = one / q
            rs = s / q
            if not positive:
                r, rs = nan, inf
            bits = (
                _BORDER * border
                | _NO_TEXTURE * (texture[i, j] < tex_min)
                | _APERTURE * (cos2 < cos2_min)
                | _NEAR_FOE * (sin_foe < sin_foe_min)
                | _NONFINITE * (not finite)
                | _NOT_POSITIVE * (finite & (q <= 0))
                | _TOO_FAR * ((abs(r) < inf) & (r > range_max))
                | _LOW_CONFIDENCE * (not rs <= rel_max)
            )
            reasons[i, j] = bits
            rel_std[i, j] = rs
            conf = one / (one + (rs if abs(rs) < inf else zero))
            range_m[i, j] = r if bits == 0 else nan
            confidence[i, j] = conf if bits == 0 else zero
    return range_m, rel_std, confidence, reasons, inv64, std64


def assemble_result(
    inv_range: Image,
    inv_std: Image,
    *,
    outside: NDArray[np.bool_],
    texture: Image,
    cos2_best: Image,
    aperture: tuple[Image, Image] | None,
    rays: Image,
    translations: Image,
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
    cos2_best
        (H, W) best aperture cosine^2 over the pairs of the closed form (zeros without it).
    aperture
        ``W[N^2]`` and ``W[|g|^2 |u_trans_unit|^2]`` (P, H, W) of the warped steps' pairs, or None without them:
        their aperture cosine^2 ``W[N^2] / W[|g|^2 |u|^2]`` raises ``cos2_best``.
    rays, translations
        (3, H, W) unit rays and (P, 3) unit translations of the pairs: the focus-of-expansion sine of a pixel is
        the largest over the pairs of the sine of the angle between its ray and the translation.
    var_g
        Noise variance of one gradient component.
    margin
        Border width in pixels (derivative support + 1).
    min_texture_sigmas, max_aperture_deg, foe_min_deg, max_rel_std, max_range_m
        Validity thresholds (see :class:`Invalid`).
    ref, pairs, noise_sigma, velocities
        Carried into the :class:`RangeResult`.
    """
    with np.errstate(over="ignore"):  # a threshold beyond float32 is infinite there
        thresholds = np.array(
            [
                (min_texture_sigmas**2) * 2.0 * var_g,
                math.cos(math.radians(max_aperture_deg)) ** 2,
                max_range_m,
                max_rel_std,
            ],
            dtype=np.float32,  # compared in float32 like the float32 images
        )
    sin_foe_min = math.sin(math.radians(foe_min_deg))
    h, w = inv_range.shape
    WNN, Wgu = aperture if aperture is not None else (np.empty((0, h, w), dtype=np.float32),) * 2
    range_m, rel_std, confidence, reasons, inv64, std64 = _masks_kernel(
        inv_range, inv_std, outside, texture, cos2_best, WNN, Wgu, rays, translations, thresholds, sin_foe_min, margin
    )
    valid = reasons == 0
    return RangeResult(
        range_m=range_m,
        inv_range_per_m=inv64,
        inv_range_std_per_m=std64,
        rel_std=rel_std,
        confidence=confidence,
        valid=valid,
        reasons=reasons,
        ref=ref,
        pairs=pairs,
        noise_sigma=noise_sigma,
        velocities=velocities,
    )
