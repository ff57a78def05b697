"""Noise levels from the data: variance component estimation of the hand/eye measurement sigmas."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calgraph.estimation.errors import DegenerateError
from calgraph.estimation.geometry import twist_from_transform
from calgraph.estimation.handeye.closed_form import check_handeye_data
from calgraph.estimation.handeye.data import HandEyeData, HandEyeSigmas
from calgraph.estimation.handeye.graph import calibrate
from calgraph.estimation.handeye.observability import stacked_jacobian
from calgraph.estimation.handeye.residuals import _hand_sigmas, _inv, _station_sigmas, _stations

__all__ = ["SigmaEstimate", "estimate_sigmas"]


# ---------------------------------------------------------------------------------------------
# noise levels from the data (variance component estimation)
# ---------------------------------------------------------------------------------------------
@dataclass
class SigmaEstimate:
    """Estimated noise (a :class:`HandEyeSigmas`) and the per-iteration history of the variance factors."""

    sigmas: HandEyeSigmas
    history: list[dict[str, float]]
    converged: bool


def estimate_sigmas(
    data: HandEyeData,
    residual: str = "pose",
    *,
    iterations: int = 20,
    tol: float = 1e-3,
) -> SigmaEstimate:
    """Rescale the measurement sigmas to the session by variance component estimation.

    Förstner's iterative estimator (W. Förstner 1979, "Ein Verfahren zur Schätzung von Varianz-
    und Kovarianzkomponenten", AVN; K.-R. Koch, "Parameter Estimation and Hypothesis Testing in
    Linear Models", 1999, sec. 3.6). The residual rows of the errors-in-variables system form
    groups, each with an unknown variance factor: for pose measurements the rotation rows (hand
    priors and camera, together) and the translation rows (together); for points or pixels one
    group of all rows. (The split between hand and camera noise is only weakly determined by one
    session, so their ratio is kept as given.) With ``J`` the whitened Jacobian at the solution and
    ``h`` the diagonal of its hat matrix ``J (J^T J)^-1 J^T``, a group's redundancy is
    ``r_g = sum_g (1 - h_i)`` and its factor is ``(sum_g e_i^2) / r_g``; the sigmas are rescaled
    until every factor is 1 (within ``tol``).

    The rotation/translation weighting is what moves the estimate; a common factor only rescales
    the reported covariance. Use ``calibrate(replace(data, sigmas=est.sigmas))``.
    """
    from dataclasses import replace

    check_handeye_data(data, need=residual)
    sig = data.sigmas
    history: list[dict[str, float]] = []
    H_meas = np.asarray(data.T_base_hand, dtype=float)
    converged = False
    for _ in range(iterations):
        d = replace(data, sigmas=sig)
        res = calibrate(d, residual=residual, covariance=False, check_observability=False)
        assert res.T_base_hand is not None
        r, J = stacked_jacobian(replace(d, T_base_hand=res.T_base_hand), res.X, res.Y, residual, with_hands=True)
        hs = _hand_sigmas(d)
        groups: dict[str, list[int]] = {"rot": [], "trans": []} if residual == "pose" else {"all": []}
        row = 0
        for i, st in enumerate(_stations(d, residual)):
            m = _station_sigmas(d, st).size
            if residual == "pose":
                groups["rot"] += list(range(row, row + 3))
                groups["trans"] += list(range(row + 3, row + 6))
            else:
                groups["all"] += list(range(row, row + m))
            row += m
            # stacked_jacobian's prior rows carry zero residual (hands at their measurement): fill them
            r[row : row + 6] = twist_from_transform(_inv(H_meas[i]) @ res.T_base_hand[i]) / hs
            if residual == "pose":
                groups["rot"] += list(range(row, row + 3))
                groups["trans"] += list(range(row + 3, row + 6))
            else:
                groups["all"] += list(range(row, row + 6))
            row += 6
        Q, _ = np.linalg.qr(J)
        h = np.sum(Q * Q, axis=1)
        factors: dict[str, float] = {}
        for g, idx in groups.items():
            red = float(np.sum(1.0 - h[idx]))
            if red < 1.0:
                raise DegenerateError(f"noise level of the {g} measurements", f"redundancy {red:.2f} < 1")
            factors[g] = float(np.sum(r[idx] ** 2) / red)
        history.append(factors)
        fr = np.sqrt(factors.get("rot", factors.get("all", 1.0)))
        ft = np.sqrt(factors.get("trans", factors.get("all", 1.0)))
        fa = np.sqrt(factors.get("all", 1.0))
        sig = replace(
            sig,
            hand_rot_rad=sig.hand_rot_rad * fr,
            hand_trans_m=sig.hand_trans_m * ft,
            cam_rot_rad=sig.cam_rot_rad * fr,
            cam_trans_m=sig.cam_trans_m * ft,
            point_m=sig.point_m * (fa if residual == "position" else 1.0),
            pixel_px=sig.pixel_px * (fa if residual == "reprojection" else 1.0),
        )
        if max(abs(v - 1.0) for v in factors.values()) < tol:
            converged = True
            break
    return SigmaEstimate(sigmas=sig, history=history, converged=converged)
