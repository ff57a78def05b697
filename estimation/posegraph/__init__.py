"""Pose-graph optimisation: the model, gtsam problem, initialisation, solvers, certificate, cross-check, metrics.

- :mod:`.graph`: the model (:class:`PoseGraph`, :class:`Edge`), model poses <-> matrices, checks (numpy only).
- :mod:`.build`: a pose graph as a gtsam problem (both objectives, gauge priors), model poses <-> gtsam Values.
- :mod:`.init`: initial estimates (file, odometry spanning tree, chordal relaxation, Shonan averaging).
- :mod:`.solve`: :func:`solve_posegraph` (LM/GN/Dogleg, iSAM2, robust kernels, GNC), :func:`solve_and_certify`.
- :mod:`.certificate`: SE-Sync weights, cost and :func:`certify`, the certificate of global optimality (scipy).
- :mod:`.casadi`: an independent CasADi/IPOPT re-solve of the objective (small graphs, cross-check).
- :mod:`.metrics`: trajectory errors (ATE, RPE) and marginal covariances.

File formats (g2o, TORO, TUM) are in :mod:`calgraph.datasets.posegraph_io`; robust kernels come from
:mod:`calgraph.estimation.robust`. Importing this package is cheap: the names below are loaded on first
use, so ``calgraph.estimation.posegraph.graph`` (and the file formats) never pull in gtsam.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from calgraph import _lazy

if TYPE_CHECKING:
    from calgraph.estimation.posegraph.build import (
        WEIGHTS,
        GtsamProblem,
        between_information_gtsam,
        build_graph,
        poses_to_values,
        values_to_poses,
    )
    from calgraph.estimation.posegraph.casadi import CasadiSolution, pose2_log, solve_posegraph_casadi
    from calgraph.estimation.posegraph.certificate import (
        Certificate,
        certify,
        data_matrix,
        rotations_translations,
        sesync_cost,
        sesync_weights,
    )
    from calgraph.estimation.posegraph.graph import (
        Edge,
        PoseGraph,
        connected_components,
        odometry_edges,
        pose_from_matrix,
        pose_matrix,
        trajectory_positions,
        validate,
    )
    from calgraph.estimation.posegraph.init import INITIALISATIONS, initial_estimate, translations_given_rotations
    from calgraph.estimation.posegraph.metrics import (
        TrajectoryError,
        alignment,
        as_transforms,
        associate,
        ate,
        marginal_covariances,
        relative_pairs,
        rpe,
    )
    from calgraph.estimation.posegraph.solve import (
        ROBUST_KERNELS,
        PoseGraphSolution,
        polish_and_certify,
        solve_and_certify,
        solve_posegraph,
    )

#: public name -> submodule, imported on first access
_PUBLIC: dict[str, str] = {
    "Edge": "graph",
    "PoseGraph": "graph",
    "connected_components": "graph",
    "odometry_edges": "graph",
    "pose_from_matrix": "graph",
    "pose_matrix": "graph",
    "trajectory_positions": "graph",
    "validate": "graph",
    "WEIGHTS": "options",
    "GtsamProblem": "build",
    "between_information_gtsam": "build",
    "build_graph": "build",
    "poses_to_values": "build",
    "values_to_poses": "build",
    "INITIALISATIONS": "options",
    "initial_estimate": "init",
    "translations_given_rotations": "init",
    "ROBUST_KERNELS": "options",
    "PoseGraphSolution": "solve",
    "polish_and_certify": "solve",
    "solve_and_certify": "solve",
    "solve_posegraph": "solve",
    "Certificate": "certificate",
    "certify": "certificate",
    "data_matrix": "certificate",
    "rotations_translations": "certificate",
    "sesync_cost": "certificate",
    "sesync_weights": "certificate",
    "CasadiSolution": "casadi",
    "pose2_log": "casadi",
    "solve_posegraph_casadi": "casadi",
    "TrajectoryError": "metrics",
    "alignment": "metrics",
    "as_transforms": "metrics",
    "associate": "metrics",
    "ate": "metrics",
    "marginal_covariances": "metrics",
    "relative_pairs": "metrics",
    "rpe": "metrics",
}

__all__ = [
    "INITIALISATIONS",
    "ROBUST_KERNELS",
    "WEIGHTS",
    "CasadiSolution",
    "Certificate",
    "Edge",
    "GtsamProblem",
    "PoseGraph",
    "PoseGraphSolution",
    "TrajectoryError",
    "alignment",
    "as_transforms",
    "associate",
    "ate",
    "between_information_gtsam",
    "build_graph",
    "certify",
    "connected_components",
    "data_matrix",
    "initial_estimate",
    "marginal_covariances",
    "odometry_edges",
    "pose2_log",
    "pose_from_matrix",
    "polish_and_certify",
    "pose_matrix",
    "poses_to_values",
    "relative_pairs",
    "rotations_translations",
    "rpe",
    "sesync_cost",
    "sesync_weights",
    "solve_and_certify",
    "solve_posegraph",
    "solve_posegraph_casadi",
    "trajectory_positions",
    "translations_given_rotations",
    "validate",
    "values_to_poses",
]


def __getattr__(name: str) -> Any:
    return _lazy.load(__name__, _PUBLIC, name)


def __dir__() -> list[str]:
    return _lazy.names(__name__, _PUBLIC)
