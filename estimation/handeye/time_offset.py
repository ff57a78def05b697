"""Time alignment of two pose streams: SLERP interpolation, stream association, clock-offset estimation.

Used for hand/eye sessions recorded as time-stamped streams (hand poses and camera poses at their
own rates, e.g. the ETH ASL data): one stream is interpolated at the other's stamps (SLERP for
rotation, linear for translation) where both neighbouring samples lie within ``max_gap_s``; the
clock offset between the streams is estimated by cross-correlating their angular speeds
(:func:`estimate_time_offset`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import rotation_angles, so3_exp_batch, so3_log_batch

__all__ = ["interpolate_poses", "associate_streams", "estimate_time_offset"]

FloatArray = NDArray[np.float64]


def interpolate_poses(
    t: ArrayLike, T: ArrayLike, t_query: ArrayLike, max_gap_s: float = 0.1
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Poses at ``t_query``: SLERP of rotation (``R0 Exp(s Log(R0^T R1))``), linear translation.

    Returns (Q, 4, 4) poses and a (Q,) mask of queries bracketed by two
    samples less than ``max_gap_s`` apart (other rows are NaN).
    """
    t = np.asarray(t, dtype=float)
    T = np.asarray(T, dtype=float)
    tq = np.asarray(t_query, dtype=float)
    out = np.full((len(tq), 4, 4), np.nan)
    j = np.searchsorted(t, tq, side="right")
    ok = (j > 0) & (j < len(t))
    jj = np.clip(j, 1, len(t) - 1)
    ok &= (t[jj] - t[jj - 1]) <= max_gap_s
    q = np.flatnonzero(ok)
    i0, i1 = jj[q] - 1, jj[q]
    s = (tq[q] - t[i0]) / (t[i1] - t[i0])
    R0, R1 = T[i0, :3, :3], T[i1, :3, :3]
    R = R0 @ so3_exp_batch(s[:, None] * so3_log_batch(np.swapaxes(R0, 1, 2) @ R1))
    res = np.zeros((len(q), 4, 4))
    res[:, :3, :3] = R
    res[:, :3, 3] = (1 - s)[:, None] * T[i0, :3, 3] + s[:, None] * T[i1, :3, 3]
    res[:, 3, 3] = 1.0
    out[q] = res
    return out, ok


def associate_streams(
    t_a: ArrayLike,
    T_a: ArrayLike,
    t_b: ArrayLike,
    T_b: ArrayLike,
    *,
    method: str = "interpolate",
    time_offset_s: float = 0.0,
    tolerance_s: float = 0.005,
    max_gap_s: float = 0.1,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Pair stream a with stream b at stream b's stamps (shifted by ``time_offset_s``, in a's clock).

    method
        "interpolate": a is interpolated (:func:`interpolate_poses`) at
        ``t_b + time_offset_s``; "nearest": a's nearest sample, kept if within
        ``tolerance_s``.

    Returns
    -------
    (K,) stamps (a's clock), (K, 4, 4) poses of a, (K, 4, 4) poses of b.
    """
    ta = np.asarray(t_a, dtype=float)
    Ta = np.asarray(T_a, dtype=float)
    tb = np.asarray(t_b, dtype=float) + time_offset_s
    Tb = np.asarray(T_b, dtype=float)
    if method == "interpolate":
        Pa, ok = interpolate_poses(ta, Ta, tb, max_gap_s)
        return tb[ok], Pa[ok], Tb[ok]
    if method == "nearest":
        j = np.clip(np.searchsorted(ta, tb), 1, len(ta) - 1)
        j = np.where(np.abs(ta[j - 1] - tb) < np.abs(ta[j] - tb), j - 1, j)
        ok = np.abs(ta[j] - tb) <= tolerance_s
        return tb[ok], Ta[j[ok]], Tb[ok]
    raise InputError(f"method must be 'interpolate' or 'nearest', got {method!r}", field="method")


def _angular_speed(t: FloatArray, T: FloatArray, grid: FloatArray, half_window_s: float) -> FloatArray:
    """|omega| (rad/s) on ``grid`` from rotations half a window before and after (NaN where not covered)."""
    before, ok0 = interpolate_poses(t, T, grid - half_window_s, max_gap_s=0.2)
    after, ok1 = interpolate_poses(t, T, grid + half_window_s, max_gap_s=0.2)
    out = np.full(len(grid), np.nan)
    ok = ok0 & ok1
    out[ok] = rotation_angles(np.swapaxes(before[ok, :3, :3], 1, 2) @ after[ok, :3, :3]) / (2 * half_window_s)
    return out


def estimate_time_offset(
    t_a: ArrayLike,
    T_a: ArrayLike,
    t_b: ArrayLike,
    T_b: ArrayLike,
    *,
    max_offset_s: float = 0.5,
    rate_hz: float = 100.0,
    half_window_s: float = 0.05,
) -> float:
    """The offset ``d`` such that stream b's stamp ``t`` corresponds to a's ``t + d``.

    The magnitude of the angular velocity is frame independent (a rigid
    mount rotates both frames by conjugate rotations), so the two streams'
    angular-speed signals are resampled at ``rate_hz`` and cross-correlated
    (normalised, over lags within ``max_offset_s``); the peak is refined by a
    parabola through its neighbours.
    """
    ta, tb = np.asarray(t_a, dtype=float), np.asarray(t_b, dtype=float)
    Ta, Tb = np.asarray(T_a, dtype=float), np.asarray(T_b, dtype=float)
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    if hi - lo < 4 * max_offset_s:
        raise InputError("the streams overlap too little in time to estimate their offset", field="time_offset_s")
    dt = 1.0 / rate_hz
    grid = np.arange(lo, hi, dt)
    wa = _angular_speed(ta, Ta, grid, half_window_s)
    wb = _angular_speed(tb, Tb, grid, half_window_s)
    lags = np.arange(-int(max_offset_s * rate_hz), int(max_offset_s * rate_hz) + 1)
    score = np.full(len(lags), -np.inf)
    for k, L in enumerate(lags):
        # b at grid[i] matches a at grid[i] + L*dt
        if L >= 0:
            x, y = wa[L:], wb[: len(wb) - L]
        else:
            x, y = wa[: len(wa) + L], wb[-L:]
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() > 10:
            x0, y0 = x[ok] - x[ok].mean(), y[ok] - y[ok].mean()
            score[k] = float(x0 @ y0 / (np.linalg.norm(x0) * np.linalg.norm(y0) + 1e-300))
    k = int(np.argmax(score))
    frac = 0.0
    if 0 < k < len(lags) - 1 and np.all(np.isfinite(score[k - 1 : k + 2])):
        a, b, c = score[k - 1 : k + 2]
        den = a - 2 * b + c
        frac = 0.5 * (a - c) / den if den < 0 else 0.0
    return float((lags[k] + frac) * dt)
