"""Outlier stations: which stations the solution does not explain, by how much, and why (none is dropped).

A station's residual ``chi2`` (its whitened squared residual at the solution, station factor plus
hand prior; :func:`calgraph.estimation.handeye.graph.station_residuals`) over its ``dof`` residual
rows is compared with the session's own level, the median of ``chi2 / dof`` over the stations: the
assumed sigmas of a real session are rarely right, and a common factor is not an outlier. A station
is flagged when both

- ``chi2 / dof`` exceeds ``ratio`` (default 3) times that median, and
- ``chi2`` exceeds the ``p`` (default 0.999) quantile of the chi-square distribution with ``dof``
  degrees of freedom, scaled by that median (improbable even with the noise rescaled to the session).

Flagged stations stay in the solve; a robust kernel (``robust="huber"`` / ``"cauchy"``) bounds their
influence, and the report gives the weight that kernel gives each flagged station's residual.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from calgraph.estimation.handeye.data import HandEyeData
from calgraph.estimation.handeye.residuals import _station_sigmas, _stations
from calgraph.estimation.robust import m_estimator

__all__ = ["OutlierStation", "station_dofs", "find_outlier_stations"]


@dataclass(frozen=True)
class OutlierStation:
    """One flagged station: index (data order), name (image name if known), its residual and the reason."""

    station: int
    name: str
    residual: str  # e.g. "rms 4.21 px" or "rot 1.30 deg, trans 12.4 mm"
    chi2: float
    dof: int
    ratio_to_median: float
    robust_weight: float | None
    reason: str

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def station_dofs(data: HandEyeData, residual: str) -> list[int]:
    """Residual rows per station (6 for poses, 3 per seen point, 2 per seen pixel)."""
    return [int(_station_sigmas(data, st).size) for st in _stations(data, residual)]


def _residual_text(row: dict[str, float]) -> str:
    if "rms_px" in row:
        return f"rms {row['rms_px']:.2f} px"
    if "rms_mm" in row:
        return f"rms {row['rms_mm']:.2f} mm"
    return f"rot {row['rot_deg']:.3f} deg, trans {row['trans_mm']:.2f} mm"


def _weight(kernel: str | None, k: float | None, chi2: float) -> float | None:
    """The kernel's weight at the whitened residual norm ``sqrt(chi2)`` (gtsam's m-estimator)."""
    if kernel is None:
        return None
    return float(m_estimator(kernel, k).weight(float(np.sqrt(chi2))))


def find_outlier_stations(
    station_residuals: list[dict[str, float]],
    dofs: list[int],
    *,
    names: list[str] | None = None,
    ratio: float = 3.0,
    p: float = 0.999,
    robust: str | None = None,
    robust_k: float | None = None,
) -> list[OutlierStation]:
    """Stations whose residual the solution does not explain (see the module docstring), worst first."""
    chi2 = np.array([r["chi2"] for r in station_residuals], dtype=float)
    dof = np.asarray(dofs, dtype=float)
    per = chi2 / np.maximum(dof, 1.0)
    med = float(np.median(per))
    if not med > 0:
        return []
    out: list[OutlierStation] = []
    cand = np.flatnonzero(per > ratio * med)  # the quantile (slow in scipy) only for these, in one call
    if cand.size == 0:
        return out
    # scipy.special's inverse survival function (scipy.stats costs 0.6 s to import, paid by every batch worker)
    from scipy.special import chdtri

    quant = dict(zip(cand.tolist(), (np.asarray(chdtri(dof[cand], 1.0 - p)) * med).tolist(), strict=True))
    for i in cand[np.argsort(-per[cand])]:
        q = quant[int(i)]
        if chi2[i] > q:
            name = names[i] if names is not None else str(int(i))
            out.append(
                OutlierStation(
                    station=int(i),
                    name=name,
                    residual=_residual_text(station_residuals[i]),
                    chi2=float(chi2[i]),
                    dof=int(dof[i]),
                    ratio_to_median=float(per[i] / med),
                    robust_weight=_weight(robust, robust_k, float(chi2[i])),
                    reason=(
                        f"chi2 per residual {per[i]:.3g} is {per[i] / med:.1f}x the session median {med:.3g}; "
                        f"chi2 {chi2[i]:.4g} over {int(dof[i])} residuals exceeds the {p} chi-square quantile "
                        f"scaled by that median ({q:.4g})"
                    ),
                )
            )
    return out
