"""Noise levels from the data: variance component estimation of the hand/eye measurement sigmas."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import DegenerateError, InputError
from calgraph.estimation.geometry import twist_from_transform
from calgraph.estimation.handeye.closed_form import check_handeye_data
from calgraph.estimation.handeye.data import HandEyeData, HandEyeSigmas
from calgraph.estimation.handeye.graph import calibrate
from calgraph.estimation.handeye.observability import stacked_jacobian
from calgraph.estimation.handeye.options import SIGMA_GROUPS
from calgraph.estimation.handeye.residuals import _hand_sigmas, _inv, _station_sigmas, _stations

__all__ = ["SIGMA_GROUPS", "SigmaEstimate", "estimate_sigmas"]


# ---------------------------------------------------------------------------------------------
# noise levels from the data (variance component estimation)
# ---------------------------------------------------------------------------------------------
#: variance-component groupings (:func:`estimate_sigmas`): ``"rot_trans"`` two factors (every
#: rotation row, every translation row; the hand:camera ratio kept; for points / pixels one common
#: factor); ``"sources"`` one factor per noise source (hand rotation, hand translation, the points
#: or pixels; not for the pose residual); ``"auto"``: ``"rot_trans"`` for the pose residual,
#: ``"sources"`` for points and pixels; ``"hand_axes"`` (points / pixels) one factor per hand-frame
#: axis of the hand pose error (rotation about x, y, z; translation along x, y, z) and one for the
#: points or pixels: per-axis hand sigmas, used as diagonal hand covariances.

_AXES = ("hand_rx", "hand_ry", "hand_rz", "hand_tx", "hand_ty", "hand_tz")


@dataclass
class SigmaEstimate:
    """Estimated noise (a :class:`HandEyeSigmas`), the per-iteration variance factors and redundancies.

    ``history[k]`` maps each group to its variance factor at iteration k (1 at convergence);
    ``redundancy`` the group's redundancy number ``r_g`` at the last iteration (its degrees of
    freedom: a factor's relative standard error is about ``sqrt(2 / r_g)``).
    """

    sigmas: HandEyeSigmas
    history: list[dict[str, float]]
    converged: bool
    groups: str = "rot_trans"
    redundancy: dict[str, float] = field(default_factory=dict)
    hand_axes: NDArray[np.float64] | None = None

    def hand_covariances(self, n: int) -> NDArray[np.float64] | None:
        """(n, 6, 6) diagonal hand covariances of the per-axis sigmas (``"hand_axes"``), else None."""
        if self.hand_axes is None:
            return None
        return np.tile(np.diag(self.hand_axes**2), (n, 1, 1))


def _groups(residual: str, groups: str) -> str:
    if groups not in SIGMA_GROUPS:
        raise InputError(f"unknown sigma groups {groups!r}; expected one of {SIGMA_GROUPS}", field="--sigma-groups")
    if groups == "auto":
        return "rot_trans" if residual == "pose" else "sources"
    if groups in ("sources", "hand_axes") and residual == "pose":
        raise InputError(
            "the hand and camera noise of pose measurements cannot be told apart from one session "
            "(isotropic translation noise of the hand and of the camera differ only by the fixed rotation "
            "of X); use 'rot_trans', or the reprojection residual",
            field="--sigma-groups",
        )
    return groups


def _row_groups(data: HandEyeData, residual: str, groups: str) -> tuple[dict[str, list[int]], int]:
    """Row indices of each group in :func:`stacked_jacobian`'s ``with_hands`` stack, and its row count."""
    meas = {"pose": "cam", "position": "point", "reprojection": "pixel"}[residual]
    out: dict[str, list[int]] = {}
    row = 0

    def add(g: str, a: int, b: int) -> None:
        out.setdefault(g, []).extend(range(a, b))

    for st in _stations(data, residual):
        m = _station_sigmas(data, st).size
        if residual == "pose":  # rot_trans (sources is refused for poses)
            add("rot", row, row + 3)
            add("trans", row + 3, row + 6)
        elif groups == "rot_trans":  # points / pixels with the hand priors: one common factor
            add("all", row, row + m)
        else:
            add(meas, row, row + m)
        row += m
        if groups == "rot_trans":
            add("rot" if residual == "pose" else "all", row, row + 3)
            add("trans" if residual == "pose" else "all", row + 3, row + 6)
        elif groups == "hand_axes":
            for a, g in enumerate(_AXES):
                add(g, row + a, row + a + 1)
        else:
            add("hand_rot", row, row + 3)
            add("hand_trans", row + 3, row + 6)
        row += 6
    return out, row


def _rescale(sig: HandEyeSigmas, residual: str, f: dict[str, float]) -> HandEyeSigmas:
    """Sigmas multiplied by the square roots of the group factors ``f``."""
    from dataclasses import replace

    def k(*names: str) -> float:
        for n in names:
            if n in f:
                return float(np.sqrt(f[n]))
        return 1.0

    return replace(
        sig,
        hand_rot_rad=sig.hand_rot_rad * k("hand_rot", "rot", "all"),
        hand_trans_m=sig.hand_trans_m * k("hand_trans", "trans", "all"),
        cam_rot_rad=sig.cam_rot_rad * k("rot"),
        cam_trans_m=sig.cam_trans_m * k("trans"),
        point_m=sig.point_m * (k("point", "all") if residual == "position" else 1.0),
        pixel_px=sig.pixel_px * (k("pixel", "all") if residual == "reprojection" else 1.0),
    )


def estimate_sigmas(
    data: HandEyeData,
    residual: str = "pose",
    *,
    groups: str = "auto",
    iterations: int = 30,
    tol: float = 1e-3,
) -> SigmaEstimate:
    """Rescale the measurement sigmas to the session by variance component estimation.

    Förstner's iterative estimator (W. Förstner 1979, "Ein Verfahren zur Schätzung von Varianz-
    und Kovarianzkomponenten", AVN; K.-R. Koch, "Parameter Estimation and Hypothesis Testing in
    Linear Models", 1999, sec. 3.6), the iterated form of Helmert's estimator. The residual rows of
    the errors-in-variables system (:func:`calibrate` with the default options) form groups, each
    with an unknown variance factor. With ``J`` the whitened Jacobian at the solution and ``h`` the
    diagonal of its hat matrix ``J (J^T J)^-1 J^T``, a group's redundancy is
    ``r_g = sum_g (1 - h_i)`` and its factor is ``(sum_g e_i^2) / r_g``, its chi2 per degree of
    freedom; the group's sigmas are rescaled by ``sqrt(factor)`` and the solve repeated until every
    factor is 1 (within ``tol``).

    ``groups`` (:data:`SIGMA_GROUPS`): ``"rot_trans"``, two factors, every rotation row (hand
    priors and camera together) and every translation row (for points or pixels a single factor
    of all rows, hand priors included); ``"sources"`` (points or pixels), three factors, one per noise
    source: the hand rotation priors, the hand translation priors, and the points or the pixels.
    For the pose residual the split between hand and camera noise is not determined by one
    session (isotropic translation noise of the hand and of the camera differ only by the fixed
    rotation of X; on simulated sessions the four-group iteration does not converge), so
    ``"sources"`` is refused there and ``"auto"`` is ``"rot_trans"``; with points or pixels the
    corners and the hand priors are separate measurements (thousands of pixel rows against 6 per
    station) and ``"auto"`` is ``"sources"``. ``"hand_axes"`` (points or pixels): seven factors,
    the points or pixels and each hand-frame axis of the hand pose error (rotation about x, y, z,
    translation along x, y, z; a robot's error is seldom isotropic); the per-axis sigmas are in
    ``hand_axes`` (rad, rad, rad, m, m, m) and weight the hand priors as diagonal covariances
    (:meth:`SigmaEstimate.hand_covariances`, the ``hand_covariances`` of :func:`calibrate`).

    A common factor only rescales the reported covariance; the ratios between the groups move the
    estimate. Use ``calibrate(replace(data, sigmas=est.sigmas))`` or
    ``calibrate(data, estimate_noise=...)``.

    Raises
    ------
    InputError
        Unknown ``groups``.
    DegenerateError
        A group with redundancy below 1 (too few measurements to estimate its noise).
    """
    from dataclasses import replace

    check_handeye_data(data, need=residual)
    grouping = _groups(residual, groups)
    sig = data.sigmas
    history: list[dict[str, float]] = []
    redundancy: dict[str, float] = {}
    H_meas = np.asarray(data.T_base_hand, dtype=float)
    converged = False
    idx, _ = _row_groups(data, residual, grouping)
    n = data.n_stations
    axes = _hand_sigmas(data) if grouping == "hand_axes" else None
    for _ in range(iterations):
        d = replace(data, sigmas=sig)
        covs = None if axes is None else np.tile(np.diag(axes**2), (n, 1, 1))
        res = calibrate(d, residual=residual, covariance=False, check_observability=False, hand_covariances=covs)
        assert res.T_base_hand is not None
        r, J = stacked_jacobian(
            replace(d, T_base_hand=res.T_base_hand), res.X, res.Y, residual, with_hands=True, hand_covariances=covs
        )
        hs = _hand_sigmas(d) if axes is None else axes
        # stacked_jacobian's prior rows carry zero residual (hands at their measurement): fill them
        row = 0
        for i, st in enumerate(_stations(d, residual)):
            row += _station_sigmas(d, st).size
            r[row : row + 6] = twist_from_transform(_inv(H_meas[i]) @ res.T_base_hand[i]) / hs
            row += 6
        Q, _ = np.linalg.qr(J)
        h = np.sum(Q * Q, axis=1)
        factors: dict[str, float] = {}
        for g, rows in idx.items():
            red = float(np.sum(1.0 - h[rows]))
            if red < 1.0:
                raise DegenerateError(f"noise level of the {g} measurements", f"redundancy {red:.2f} < 1")
            redundancy[g] = red
            factors[g] = float(np.sum(r[rows] ** 2) / red)
        history.append(factors)
        sig = _rescale(sig, residual, factors)
        if axes is not None:  # per-axis hand sigmas; the isotropic ones report their RMS
            axes = axes * np.sqrt(np.array([factors[g] for g in _AXES]))
            sig = replace(
                sig,
                hand_rot_rad=float(np.sqrt(np.mean(axes[:3] ** 2))),
                hand_trans_m=float(np.sqrt(np.mean(axes[3:] ** 2))),
            )
        if max(abs(v - 1.0) for v in factors.values()) < tol:
            converged = True
            break
    return SigmaEstimate(
        sigmas=sig, history=history, converged=converged, groups=grouping, redundancy=redundancy, hand_axes=axes
    )
