"""The hand/eye vocabularies (option choices), in a module that imports nothing heavy.

``calgraph handeye --help`` and ``calgraph handeye-plan --help`` need only these names; they are
re-exported where they belong (``residuals.RESIDUALS``, ``graph.METHODS``/``ROBUST_KERNELS``/``SOLVERS``,
``closed_form.LINEAR_METHODS`` keyed by :data:`LINEAR_METHOD_NAMES`, ``sigmas.SIGMA_GROUPS``,
``planning.CRITERIA``/``ROBOT_NAMES``), so that reading them never imports gtsam.
"""

from __future__ import annotations

__all__ = [
    "CRITERIA",
    "LINEAR_METHOD_NAMES",
    "METHODS",
    "RESIDUALS",
    "ROBOT_NAMES",
    "ROBUST_KERNELS",
    "SIGMA_GROUPS",
    "SOLVERS",
]

#: ``--residual``: what a station's factor compares (camera pose, target positions, corner pixels)
RESIDUALS = ("pose", "position", "reprojection")
#: the closed forms of :data:`calgraph.estimation.handeye.closed_form.LINEAR_METHODS`
LINEAR_METHOD_NAMES = ("tsai", "park", "daniilidis", "axyb")
#: ``--method``: the one-stage graph or a closed form
METHODS = ("graph", *LINEAR_METHOD_NAMES)
#: ``--robust``: m-estimators for the station factors
ROBUST_KERNELS = ("huber", "cauchy")
#: ``solver=``: the vectorised Schur LM where it applies (``auto``), gtsam's LM, or the Schur LM
SOLVERS = ("auto", "gtsam", "schur")
#: ``--sigma-groups``: how the noise levels estimated from the session are grouped
SIGMA_GROUPS = ("auto", "rot_trans", "sources", "hand_axes")
#: ``handeye-plan --criterion``: D- (determinant) or E-optimal (largest eigenvalue) design
CRITERIA = ("D", "E")
#: arms of example-robot-data offered by name (``--robot NAME``); any other URDF through ``--urdf``
ROBOT_NAMES = ("ur5", "ur5_limited", "ur10", "panda")
