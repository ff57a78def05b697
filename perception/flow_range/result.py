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
