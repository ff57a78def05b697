"""Observability of hand/eye calibration: motion-spread test and the identification Jacobian's spectrum."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import DegenerateError
from calgraph.estimation.geometry import so3_log
from calgraph.estimation.handeye.closed_form import equation_terms
from calgraph.estimation.handeye.data import HandEyeData
from calgraph.estimation.handeye.residuals import _hand_sigmas, _station_eval, _station_sigmas, _stations

__all__ = [
    "Observability",
    "MotionAdvice",
    "stacked_jacobian",
    "motion_advice",
    "check_motion_spread",
    "analyse_observability",
]

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------------------------
# observability
# ---------------------------------------------------------------------------------------------
_PARAM_NAMES = [
    *(f"rotation of X about {a}" for a in "xyz"),
    *(f"translation of X along {a}" for a in "xyz"),
    *(f"rotation of Y about {a}" for a in "xyz"),
    *(f"translation of Y along {a}" for a in "xyz"),
]


@dataclass
class Observability:
    """The stacked identification Jacobian's spectrum at the initial estimate (hand poses at their measurements).

    ``singular_values`` (12,) of the whitened Jacobian w.r.t. ``(xi_X, xi_Y)`` with columns
    scaled to unit norm; ``rank`` the numerical rank; ``condition_number`` = s_max / s_min;
    ``unobservable`` names the null directions (empty when full rank); ``weak`` names the axes of
    X whose 1-sigma (from ``inv(J^T J)``, hand poses fixed) exceeds ``weak_ratio`` times the median
    of the same kind (rotation or translation): observable, but poorly excited.
    """

    rank: int
    n_params: int
    singular_values: FloatArray
    condition_number: float
    unobservable: list[str] = field(default_factory=list)
    rotation_spread_deg: FloatArray | None = None
    weak: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "rank": self.rank,
            "n_params": self.n_params,
            "singular_values": self.singular_values,
            "condition_number": self.condition_number,
            "unobservable": list(self.unobservable),
            "rotation_spread_deg": self.rotation_spread_deg,
            "weak": list(self.weak),
        }


def stacked_jacobian(
    data: HandEyeData,
    X: FloatArray,
    Y: FloatArray,
    residual: str = "pose",
    *,
    with_hands: bool = False,
    hand_covariances: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Whitened stacked residual (R,) and Jacobian of all stations.

    Columns: ``(xi_X, xi_Y)`` (12), plus ``xi_H_i`` (6 each) and the hand priors' rows when
    ``with_hands`` (then the residual is evaluated with the hands at their measured values).
    This is the Fisher information's square root at ``(X, Y, H)``: ``J^T J`` is the
    information matrix of the Gaussian model.
    """
    H = np.asarray(data.T_base_hand, dtype=float)
    stations = _stations(data, residual)
    n = len(stations)
    ncol = 12 + (6 * n if with_hands else 0)
    rows_r: list[FloatArray] = []
    rows_J: list[FloatArray] = []
    hs = _hand_sigmas(data)
    for i, st in enumerate(stations):
        r, jx, jy, jh = _station_eval(data, st, X, Y, H[i])
        w = 1.0 / _station_sigmas(data, st)
        J = np.zeros((r.size, ncol))
        J[:, :6] = jx * w[:, None]
        J[:, 6:12] = jy * w[:, None]
        if with_hands:
            J[:, 12 + 6 * i : 18 + 6 * i] = jh * w[:, None]
        rows_r.append(r * w)
        rows_J.append(J)
        if with_hands:
            Jp = np.zeros((6, ncol))
            if hand_covariances is None:
                Jp[:, 12 + 6 * i : 18 + 6 * i] = np.diag(1.0 / hs)
            else:  # whitening W with W^T W = inv(cov)
                Jp[:, 12 + 6 * i : 18 + 6 * i] = np.linalg.inv(np.linalg.cholesky(hand_covariances[i]))
            rows_r.append(np.zeros(6))
            rows_J.append(Jp)
    return np.concatenate(rows_r), np.vstack(rows_J)


@dataclass(frozen=True)
class MotionAdvice:
    """What the recorded hand motions excite, in words a user can act on before the solve.

    Attributes
    ----------
    spread_deg
        (3,) rms relative hand rotation about each principal axis, degrees, largest first.
    axes
        (3, 3) the principal rotation axes (rows), unit vectors in ``frame``.
    frame
        "hand" (eye-in-hand: relative motions in the hand frame) or "base" (eye-to-hand).
    missing
        Indices into ``axes`` of directions with less than ``min_spread_deg`` rotation that
        observability needs (all three for pure translations, the two across the one axis used).
    weak
        Indices of directions needed for observability with less than ``weak_deg`` (but not missing).
    message
        One paragraph: what is there, what is missing or weak, and what stations to add.
    """

    spread_deg: FloatArray
    axes: FloatArray
    frame: str
    missing: tuple[int, ...]
    weak: tuple[int, ...]
    message: str

    @property
    def degenerate(self) -> bool:
        """True when X cannot be determined from these motions."""
        return bool(self.missing)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able summary (degrees, unit axes)."""
        return {
            "spread_deg": [float(v) for v in self.spread_deg],
            "axes": [[float(v) for v in a] for a in self.axes],
            "frame": self.frame,
            "missing_axes": [self.axes[i].tolist() for i in self.missing],
            "weak_axes": [self.axes[i].tolist() for i in self.weak],
            "advice": self.message,
        }


def _axis_name(v: FloatArray, frame: str) -> str:
    """``hand z`` for a vector within ~8 deg of a frame axis (either sign), else the rounded vector."""
    k = int(np.argmax(np.abs(v)))
    if abs(v[k]) > 0.99:
        return f"{frame} {'xyz'[k]}"
    return f"{np.round(v, 2).tolist()} ({frame} frame)"


def motion_advice(data: HandEyeData, *, min_spread_deg: float = 1.0, weak_deg: float = 5.0) -> MotionAdvice:
    """Which rotation axes the hand motions excite, which are missing or weak, and what to add.

    The relative hand rotations ``Log(R_Ai^T R_Aj)`` over all pairs are stacked; their singular
    values divided by sqrt(pairs) give the rms rotation about each principal axis (degrees). X is
    determined when the hand rotates about at least two non-parallel axes (Tsai & Lenz 1989, Chen
    1991): a second spread below ``min_spread_deg`` is degenerate, below ``weak_deg`` weak.
    """
    A, _ = equation_terms(data)
    R = A[:, :3, :3]
    n = R.shape[0]
    w = np.array([so3_log(R[i].T @ R[j]) for i in range(n) for j in range(i + 1, n)]).reshape(-1, 3)
    _, s, Vt = np.linalg.svd(w, full_matrices=True)
    spread = np.degrees(np.pad(s, (0, 3 - s.size)) / np.sqrt(max(w.shape[0], 1)))
    frame = "hand" if data.setup == "eye_in_hand" else "base"
    names = [_axis_name(v, frame) for v in Vt]
    add = "add stations that turn the hand by 15-30 deg about"
    if spread[0] < min_spread_deg:
        missing: tuple[int, ...] = (0, 1, 2)
        weak: tuple[int, ...] = ()
        msg = (
            f"the hand motions are pure translations (rms relative rotation {spread[0]:.3f} deg): the translation "
            f"of X is undetermined; {add} two different axes, e.g. {frame} x and "
            f"{frame} y (tilt the tool), keeping the board in view"
        )
    elif spread[1] < min_spread_deg:
        missing, weak = (1, 2), ()
        msg = (
            f"all hand rotations are about one axis, {names[0]} (rms {spread[0]:.1f} deg; about the other axes "
            f"{spread[1]:.3f} deg): the translation of X along it is undetermined; rotations across it are "
            f"missing: {add} an axis across it, e.g. {names[1]} or {names[2]}"
        )
    elif spread[1] < weak_deg:
        missing, weak = (), (1,)
        msg = (
            f"the hand rotates mostly about {names[0]} (rms {spread[0]:.1f} deg); about {names[1]} only "
            f"{spread[1]:.1f} deg: the translation of X along {names[0]} is weakly determined; {add} {names[1]}"
        )
    else:
        missing, weak = (), ()
        msg = (
            f"the hand rotates about {names[0]} ({spread[0]:.1f} deg rms), {names[1]} ({spread[1]:.1f} deg) "
            f"and {names[2]} ({spread[2]:.1f} deg): X is determined"
        )
    return MotionAdvice(spread, Vt, frame, missing, weak, msg)


def check_motion_spread(data: HandEyeData, *, min_spread_deg: float = 1.0) -> FloatArray:
    """Refuse motions that cannot determine X; returns the rms relative rotation per principal axis (deg, (3,)).

    See :func:`motion_advice` (whose message, naming the missing rotation axes and the stations to
    add, is the error's reason).

    Raises
    ------
    DegenerateError
        Pure translations (largest spread below ``min_spread_deg``), or rotations all about
        one axis (second spread below it): the translation of X along that axis is then
        unobservable (Tsai & Lenz 1989, Chen 1991).
    """
    adv = motion_advice(data, min_spread_deg=min_spread_deg)
    if adv.missing == (0, 1, 2):
        raise DegenerateError("translation of X", adv.message)
    if adv.missing:
        axis = np.round(adv.axes[0], 3).tolist()
        raise DegenerateError(f"translation of X along the rotation axis {axis} ({adv.frame} frame)", adv.message)
    return adv.spread_deg


def _describe(v: FloatArray) -> str:
    """Name a null direction of the 12 parameters by its dominant block and axis."""
    blocks = [v[0:3], v[3:6], v[6:9], v[9:12]]
    names = ["rotation of X", "translation of X", "rotation of Y", "translation of Y"]
    norms = np.array([np.linalg.norm(b) for b in blocks])
    parts = []
    for k in np.argsort(-norms):
        if norms[k] < 0.2 * norms.max():
            break
        d = blocks[k] / norms[k]
        parts.append(f"{names[k]} along {np.round(d, 3).tolist()}")
    return " coupled with ".join(parts)


def analyse_observability(
    data: HandEyeData,
    X: FloatArray,
    Y: FloatArray,
    residual: str = "pose",
    *,
    rank_tol: float = 1e-6,
    weak_ratio: float = 5.0,
    min_spread_deg: float = 1.0,
    raise_on_degenerate: bool = True,
) -> Observability:
    """Rank, singular values and condition number of the stacked identification Jacobian.

    The motion spread test (:func:`check_motion_spread`) runs first and names the classic
    degenerate motions; then the Jacobian's SVD (columns scaled to unit norm, rank tolerance
    ``rank_tol`` relative to the largest singular value) catches any other null direction,
    named by its dominant parameters. Raises :class:`DegenerateError` unless
    ``raise_on_degenerate`` is False.
    """
    spread = None
    if raise_on_degenerate:
        spread = check_motion_spread(data, min_spread_deg=min_spread_deg)
    _, J = stacked_jacobian(data, X, Y, residual)
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    _, s, Vt = np.linalg.svd(J / scale, full_matrices=False)
    tol = rank_tol * s[0]
    rank = int(np.sum(s > tol))
    cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    null = [_describe(Vt[k] / scale) for k in range(rank, 12)]
    weak: list[str] = []
    if rank == 12:
        sig = np.sqrt(np.diag(np.linalg.inv(J.T @ J)))
        for lo, kind, unit, f in (
            (0, "rotation of X about", "deg", np.degrees(1.0)),
            (3, "translation of X along", "mm", 1e3),
        ):
            block = sig[lo : lo + 3]
            med = float(np.median(block))
            for a, v in zip("xyz", block, strict=True):
                if v > weak_ratio * med:
                    weak.append(f"{kind} {a} (1-sigma {f * v:.3g} {unit}, {v / med:.1f}x the median axis)")
    obs = Observability(rank, 12, s, cond, null, spread, weak)
    if raise_on_degenerate and null:
        raise DegenerateError(null[0], f"the identification Jacobian has rank {rank} < 12 (condition {cond:.3g})")
    return obs
