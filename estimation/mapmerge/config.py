"""Settings of the correspondence search (:class:`MatchConfig`) and the names its fields accept."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import InputError

__all__ = ["EVALUATIONS", "THRESHOLDS", "SEARCHES", "FINALS", "MatchConfig"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
EVALUATIONS = ("fixed", "gradual")
THRESHOLDS = ("fixed", "variable")
SEARCHES = ("overlap", "all")
FINALS = ("gate", "threshold")


@dataclass(frozen=True)
class MatchConfig:
    """Settings of the correspondence search.

    Attributes
    ----------
    evaluation
        "fixed" (0/1 within the threshold) or "gradual" (``1 - (d/eps)^2``, truncated at eps).
    threshold
        "fixed" (``eps = eps0``) or "variable" (``eps0 * (r / r0)^2`` on both points' ranges).
    eps0_m
        Threshold (m); for "variable" the threshold at range ``r0_m``.
    r0_m
        Reference range of the variable threshold (m).
    search
        "overlap" (only points in the overlapping view field count) or "all" (whole area).
    use_prior
        Use the rough prior ``T_a_b`` when one is given.
    prior_gate_rot_deg, prior_gate_trans_m
        Hypotheses further than this from the prior are dropped.
    side_min_m, side_max_m
        Side lengths of the minimal sets (m); default 5 % of the larger far range, and the larger
        of 40 % of it and three times A's median nearest-neighbour spacing.
    sets_per_anchor
        Minimal sets drawn around each anchor point.
    max_anchors
        Anchors (points of A) used at most (subsampled with ``seed``).
    refine_top
        Best hypotheses refined by matching and refitting.
    max_set_points
        At most this many points of each map (a seeded random subset of the precise ones) form minimal sets.
    max_hypotheses
        Hypotheses kept after pre-verification (those with the most verified neighbours).
    final
        How the final matching is decided under the best (refined) hypothesis:
        "gate" keeps mutual-nearest pairs whose Mahalanobis distance under the
        two points' covariances passes a chi-square gate (the threshold then
        only steers the search); "threshold" keeps the pairs within the
        threshold (the paper's rule).
    gate_probability
        Chi-square probability of the gate (3 dof; 2 for planar maps).
    precise_fraction
        Minimal sets are drawn from this fraction of each map's points with the
        smallest covariance (long axis): precise points give precise hypotheses
        and tight distance tolerances.
    min_matches
        Fewest common points accepted (default 4 in 3-D, 3 planar).
    min_explained
        The matches must cover at least this fraction of the points that lie in the
        overlapping view field under the final ``T_a_b`` (of the map with fewer such
        points); otherwise the matching is ambiguous (e.g. a shift along repeated
        structure) and :func:`merge_maps` refuses it.
    seed
        Seed of the anchor subsampling and set drawing.
    """

    evaluation: str = "gradual"
    threshold: str = "variable"
    eps0_m: float = 0.3
    r0_m: float = 4.0
    search: str = "overlap"
    use_prior: bool = True
    prior_gate_rot_deg: float = 30.0
    prior_gate_trans_m: float = 3.0
    side_min_m: float | None = None
    side_max_m: float | None = None
    sets_per_anchor: int = 4
    max_anchors: int = 200
    refine_top: int = 4
    final: str = "gate"
    gate_probability: float = 0.999
    precise_fraction: float = 0.8
    max_set_points: int = 150
    max_hypotheses: int = 2000
    min_matches: int | None = None
    min_explained: float = 0.5
    seed: int = 0

    def validate(self) -> MatchConfig:
        """Raise :class:`InputError` naming the bad field."""
        if self.evaluation not in EVALUATIONS:
            raise InputError(f"expected one of {EVALUATIONS}, got {self.evaluation!r}", field="--evaluation")
        if self.threshold not in THRESHOLDS:
            raise InputError(f"expected one of {THRESHOLDS}, got {self.threshold!r}", field="--threshold")
        if self.search not in SEARCHES:
            raise InputError(f"expected one of {SEARCHES}, got {self.search!r}", field="--search")
        if not (np.isfinite(self.eps0_m) and self.eps0_m > 0):
            raise InputError(f"threshold must be a positive number of metres, got {self.eps0_m}", field="--eps0")
        if self.final not in FINALS:
            raise InputError(f"expected one of {FINALS}, got {self.final!r}", field="--final")
        if not (np.isfinite(self.r0_m) and self.r0_m > 0):
            raise InputError(f"reference range must be positive, got {self.r0_m}", field="r0_m")
        return self
