"""Integration of two adjacent small-area maps through their view fields, estimated as a factor graph.

Method (after the IEEE SMC paper on integrating two adjacent small-area stereo
maps with view-field information):

1. **Overlapping view field.** Under a hypothesis ``T_a_b``, a point of map A
   is a candidate common point when it also lies in a view field of a view
   point of map B (moved into A's frame), and vice versa
   (:func:`overlap_masks`, vectorised point-in-frustum tests). ``search="all"``
   uses the whole area instead.
2. **Correspondence search.** Hypotheses come from minimal sets of points
   (triplets in 3-D, pairs for planar maps): a local triplet of A is paired
   with every triplet of B whose pairwise distances agree within a tolerance
   from the measurement covariances (distances are invariant under rigid
   motion), then pre-verified by a few neighbours of the triplet. With a rough
   prior ``T_a_b`` (odometry) only points in the prior's overlap are used and
   hypotheses far from the prior are dropped.
3. **Evaluation.** Each hypothesis is scored over its mutual-nearest pairs
   ``d_ij`` (one-to-one): ``fixed`` counts pairs with ``d < eps``;
   ``gradual`` adds ``1 - (d / eps)^2`` (decreasing gradually, truncated at
   ``eps``). The threshold is ``fixed`` (``eps = eps0``) or ``variable`` with the
   distance ``r`` from view point to object point following the stereo error
   model (depth sigma grows with ``r^2``): ``eps = eps0 * sqrt(((r_i/r0)^4 + (r_j/r0)^4) / 2)``.
   The best hypotheses are refined (match, weighted Umeyama fit, repeat); the
   best refined one gives the matching.
4. **Estimation.** ``T_a_b`` (Pose3, or Pose2 for planar maps) and one landmark
   per common point (in A's frame) with each map's full 3x3 (2x2) measurement
   covariance, a robust kernel against wrong matches, solved with
   :func:`calgraph.estimation.solve.optimize`; the marginal covariance of ``T_a_b`` is
   reported. :func:`cross_check_casadi` re-solves the same objective in CasADi.
5. **Merged map.** Every point of both maps, common points fused by
   information weighting, with provenance.

Quality measure: the *freedom of threshold*, the ratio of the largest to the
smallest ``eps0`` that still yields the true matching (:func:`threshold_sweep`).

Modules:

- :mod:`.localmap`: the core types :class:`LocalMap`, :class:`MapPair` and the view-field maths
  (:func:`in_view_field`, :func:`observe_points`); a leaf (numpy, no gtsam).
- :mod:`.config`: :class:`MatchConfig`, the settings of the correspondence search.
- :mod:`.overlap`: the overlapping view field under a transform (:func:`overlap_masks`).
- :mod:`.hypotheses`: minimal sets and candidate transforms (:func:`generate_hypotheses`, :func:`kabsch_batch`).
- :mod:`.matching`: evaluation, thresholds, the chi-square gate (:func:`match_maps`, :func:`select_matching`).
- :mod:`.joint`: joint-compatibility association, the default of :func:`merge_maps` (:func:`associate`,
  :func:`jcbb`, the acceptance :func:`joint_test`): JCBB around the prior with its covariance, 4-point
  sets ranked by the joint Mahalanobis distance of their pair distances, a 4-DOF search for levelled maps.
- :mod:`.graph`: the factor graph of ``T_a_b`` and its solve (:func:`estimate_transform`).
- :mod:`.casadi`: the CasADi re-solve (:func:`cross_check_casadi`).
- :mod:`.fusion`: the merged map (:func:`fuse_maps`).
- :mod:`.pipeline`: the whole pipeline (:func:`merge_maps`).
- :mod:`.freedom`: the freedom-of-threshold sweep (:func:`threshold_sweep`).

The JSON file format is in :mod:`calgraph.datasets.mapmerge_json`, the synthetic scenes in
:mod:`calgraph.datasets.mapmerge_synth`. Importing this package is cheap: the names below are
loaded from their modules on first use (gtsam only with the factor graph).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from calgraph import _lazy

if TYPE_CHECKING:
    from calgraph.estimation.mapmerge.casadi import cross_check_casadi
    from calgraph.estimation.mapmerge.config import (
        ASSOCIATIONS,
        EVALUATIONS,
        FINALS,
        SEARCHES,
        THRESHOLDS,
        MatchConfig,
    )
    from calgraph.estimation.mapmerge.freedom import (
        SweepResult,
        freedom_from_success,
        is_true_matching,
        threshold_sweep,
    )
    from calgraph.estimation.mapmerge.fusion import MergedMap, fuse_maps
    from calgraph.estimation.mapmerge.graph import ROBUST_KERNELS, TransformEstimate, estimate_transform
    from calgraph.estimation.mapmerge.hypotheses import HypothesisSet, generate_hypotheses, kabsch_batch
    from calgraph.estimation.mapmerge.joint import JointMatching, JointTest, associate, jcbb, joint_test
    from calgraph.estimation.mapmerge.localmap import LocalMap, MapPair, in_view_field, is_planar, observe_points
    from calgraph.estimation.mapmerge.matching import (
        Matching,
        match_maps,
        matching_from_transform,
        select_matching,
        threshold_cap,
    )
    from calgraph.estimation.mapmerge.overlap import overlap_masks
    from calgraph.estimation.mapmerge.pipeline import MergeResult, merge_maps

#: public name -> module (under this package) that defines it, imported on first access
_PUBLIC: dict[str, str] = {
    "LocalMap": "localmap",
    "MapPair": "localmap",
    "in_view_field": "localmap",
    "is_planar": "localmap",
    "observe_points": "localmap",
    "EVALUATIONS": "config",
    "THRESHOLDS": "config",
    "SEARCHES": "config",
    "FINALS": "config",
    "MatchConfig": "config",
    "ASSOCIATIONS": "config",
    "JointMatching": "joint",
    "JointTest": "joint",
    "associate": "joint",
    "jcbb": "joint",
    "joint_test": "joint",
    "overlap_masks": "overlap",
    "HypothesisSet": "hypotheses",
    "generate_hypotheses": "hypotheses",
    "kabsch_batch": "hypotheses",
    "Matching": "matching",
    "match_maps": "matching",
    "select_matching": "matching",
    "threshold_cap": "matching",
    "matching_from_transform": "matching",
    "ROBUST_KERNELS": "graph",
    "TransformEstimate": "graph",
    "estimate_transform": "graph",
    "cross_check_casadi": "casadi",
    "MergedMap": "fusion",
    "fuse_maps": "fusion",
    "MergeResult": "pipeline",
    "merge_maps": "pipeline",
    "SweepResult": "freedom",
    "freedom_from_success": "freedom",
    "is_true_matching": "freedom",
    "threshold_sweep": "freedom",
}

__all__ = [
    "LocalMap",
    "MapPair",
    "in_view_field",
    "is_planar",
    "observe_points",
    "EVALUATIONS",
    "THRESHOLDS",
    "SEARCHES",
    "FINALS",
    "MatchConfig",
    "ASSOCIATIONS",
    "JointMatching",
    "JointTest",
    "associate",
    "jcbb",
    "joint_test",
    "overlap_masks",
    "HypothesisSet",
    "generate_hypotheses",
    "kabsch_batch",
    "Matching",
    "match_maps",
    "select_matching",
    "threshold_cap",
    "matching_from_transform",
    "ROBUST_KERNELS",
    "TransformEstimate",
    "estimate_transform",
    "cross_check_casadi",
    "MergedMap",
    "fuse_maps",
    "MergeResult",
    "merge_maps",
    "SweepResult",
    "freedom_from_success",
    "is_true_matching",
    "threshold_sweep",
]


def __getattr__(name: str) -> Any:
    return _lazy.load(__name__, _PUBLIC, name)


def __dir__() -> list[str]:
    return _lazy.names(__name__, _PUBLIC)
