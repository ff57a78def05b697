"""Settings of the correspondence search (:class:`MatchConfig`) and the names its fields accept."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import InputError

__all__ = ["ASSOCIATIONS", "EVALUATIONS", "THRESHOLDS", "SEARCHES", "FINALS", "ROBUST_KERNELS", "MatchConfig"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
EVALUATIONS = ("fixed", "gradual")
THRESHOLDS = ("fixed", "variable")
SEARCHES = ("overlap", "all")
FINALS = ("gate", "threshold")
ASSOCIATIONS = ("joint", "paper")
#: robust kernels of the transform's factor graph (:func:`calgraph.estimation.mapmerge.graph.estimate_transform`)
ROBUST_KERNELS = ("huber", "cauchy", "none")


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
    min_matches_no_prior
        Fewest common points accepted without a prior (association "joint"): a few jointly compatible
        pairings under a wrong transform whose overlap is small can explain most of that overlap by
        coincidence (measured: a 4-point match rotated by 159 deg); the prior is evidence that these lack.
    min_explained
        The matches must cover at least this fraction of the points that lie in the
        overlapping view field under the final ``T_a_b`` (of the map with fewer such
        points); otherwise the matching is ambiguous (e.g. a shift along repeated
        structure) and :func:`merge_maps` refuses it.
    min_explained_prior
        The same share when the matching is also jointly compatible with a prior (association
        "joint"): the prior is independent evidence against a shifted match.
    seed
        Seed of the anchor subsampling and set drawing.
    association
        "joint" (default): joint compatibility (:mod:`.joint`): JCBB around the prior, 4-point
        sets ranked by the joint Mahalanobis distance of their pair distances, acceptance by the
        joint test; the threshold settings then do not steer the search. "paper": the threshold
        search of the paper (:func:`~calgraph.estimation.mapmerge.matching.match_maps`) with the
        hard prior gate (what the freedom-of-threshold sweep measures).
    gravity_aligned
        Both maps are levelled (z up): search and test a 4-DOF ``T_a_b`` (yaw and translation).
    stop_explained
        The search stops early once a hypothesis matches this share of its overlap.
    fit_probability
        Probability of the acceptance gates (the fit's chi-square and the prior's consistency).
    ambiguity_ratio
        A merge is refused when a second, incompatible hypothesis matches at least this share
        of the chosen one's matches.
    jcbb_max_observations, jcbb_max_nodes, jcbb_groups
        With a prior, JCBB runs on up to ``jcbb_groups`` groups of this many points of B (those with
        the fewest candidates under the prior first), with this node budget each; each result is
        extended to all points by sequential joint compatibility.
    sets_per_round, fits_per_round, extend_per_round, max_tuples_per_set
        Work per round of the minimal-set search: minimal sets of A, Kabsch fits of the best-ranked
        sets, hypotheses extended by joint compatibility, candidate tuples of B per set of A.
    max_sets
        Minimal sets of A drawn at most (over all anchors, at least ``sets_per_anchor`` each).
    joint_set_points
        At most this many points of B (a seeded random subset of the precise ones) are matched to A's sets.
    vote_neighbours, vote_seeds, vote_extend, vote_budget
        The pair-vote search (tried first): each point's nearest neighbours form the pairs that vote,
        the best-voted correspondences are the seeds, at most ``vote_extend`` of their consistent
        cliques are extended; when the pairs' distance windows would hold more than ``vote_budget``
        candidates, only A's most selective pairs vote.
    vote_supporters, vote_cliques, vote_fits
        Per seed, its most informative supporters and the greedy cliques grown among them (one per
        start); the candidates fitted with trimming that are ranked by their whole-map support.
    vote_fallback
        Unless the pair-vote search explains the overlap or found a clear winner (an acceptable
        hypothesis with twice the pairings of any incompatible one), also run the minimal-set search.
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
    min_matches_no_prior: int = 6
    min_explained_prior: float = 0.25
    seed: int = 0
    association: str = "joint"
    gravity_aligned: bool = False
    stop_explained: float = 0.8
    fit_probability: float = 0.9999
    ambiguity_ratio: float = 0.8
    jcbb_max_observations: int = 10
    jcbb_max_nodes: int = 3000
    jcbb_groups: int = 3
    sets_per_round: int = 64
    max_sets: int = 1200
    fits_per_round: int = 300
    extend_per_round: int = 6
    max_tuples_per_set: int = 400
    joint_set_points: int = 300
    vote_neighbours: int = 16
    vote_seeds: int = 200
    vote_extend: int = 30
    vote_budget: int = 1_500_000
    vote_supporters: int = 48
    vote_cliques: int = 3
    vote_fits: int = 40
    vote_fallback: bool = True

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
        if self.association not in ASSOCIATIONS:
            raise InputError(f"expected one of {ASSOCIATIONS}, got {self.association!r}", field="association")
        if not (np.isfinite(self.r0_m) and self.r0_m > 0):
            raise InputError(f"reference range must be positive, got {self.r0_m}", field="r0_m")
        return self
