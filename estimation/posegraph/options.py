"""The pose-graph vocabularies (option choices and defaults), in a module that imports nothing heavy.

``calgraph posegraph --help`` and the job's argument checks need only these names; they are
re-exported where they belong (``build.WEIGHTS``, ``init.INITIALISATIONS``, ``solve.ROBUST_KERNELS``,
``solve.SOLVERS``, ``metrics.ALIGNMENTS``/``DELTA_UNITS``), so that reading them never imports
gtsam, scipy or rerun.
"""

from __future__ import annotations

__all__ = [
    "ALIGNMENTS",
    "DEFAULT_DATASET",
    "DELTA_UNITS",
    "FORMATS",
    "INITIALISATIONS",
    "OPTIMIZERS",
    "ROBUST_KERNELS",
    "WEIGHTS",
]

#: the job's default ``--dataset``
DEFAULT_DATASET = "pose3example-grid"
#: ``--format``: by tags, g2o, TORO
FORMATS = ("auto", "g2o", "toro")
#: ``--optimizer``: gtsam's batch optimisers (:data:`calgraph.estimation.solve.OPTIMIZERS`), iSAM2,
#: Riemannian Newton (SE-Sync objective only)
OPTIMIZERS = ("lm", "gn", "dogleg", "isam2", "newton")
#: ``--init``: the file's poses, odometry spanning tree, chordal relaxation, Shonan averaging
INITIALISATIONS = ("file", "odometry", "chordal", "shonan")
#: ``--robust``: M-estimators on every edge, or graduated non-convexity
ROBUST_KERNELS = ("huber", "cauchy", "gemanmcclure", "gnc")
#: ``--weights``: the files' full information, or SE-Sync's isotropic chordal objective
WEIGHTS = ("file", "sesync")
#: ``--align`` of the ATE
ALIGNMENTS = ("se3", "sim3", "none")
#: ``--delta-unit`` of the RPE
DELTA_UNITS = ("frames", "m")
