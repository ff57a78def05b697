"""calgraph: optimisation-centric calibration and estimation for robotics.

One namespace, four sub-packages (the repository's top-level folders)::

    calgraph.datasets     registries, file formats, seeded generators
    calgraph.perception   clustering and range from image flow (pure functions)
    calgraph.planning     V*GRAPH and E*GRAPH planners (pure functions)
    calgraph.estimation   factor-graph estimators, geometry, the shared state and Rerun sink, jobs, CLI

The main entry points are importable from here (``from calgraph import calibrate``; see
``_PUBLIC`` for the list and where each lives). Importing ``calgraph`` is cheap: each name is
loaded on first use.
"""

from __future__ import annotations

from typing import Any

from calgraph import _lazy

__version__ = "0.1.0"

#: public name -> "module:attribute", imported on first access
_PUBLIC: dict[str, str] = {
    # hand/eye calibration (AX = XB, AX = YB)
    "calibrate": "calgraph.estimation.handeye:calibrate",
    "HandEyeData": "calgraph.estimation.handeye:HandEyeData",
    # pose graphs
    "PoseGraph": "calgraph.estimation.posegraph:PoseGraph",
    "read_posegraph": "calgraph.datasets.posegraph_io:read_posegraph",
    "write_g2o": "calgraph.datasets.posegraph_io:write_g2o",
    "solve_posegraph": "calgraph.estimation.posegraph:solve_posegraph",
    "solve_and_certify": "calgraph.estimation.posegraph:solve_and_certify",
    # map integration
    "LocalMap": "calgraph.estimation.mapmerge:LocalMap",
    "merge_maps": "calgraph.estimation.mapmerge:merge_maps",
    # planning
    "plan_static": "calgraph.planning:plan_static",
    "plan_moving": "calgraph.planning:plan_moving",
    # perception
    "MountainClustering": "calgraph.perception.mountain:MountainClustering",
    "range_from_flow": "calgraph.perception.flow_range:range_from_flow",
    # datasets, shared state and recordings, the jobs
    "load_dataset": "calgraph.datasets:load",
    "list_datasets": "calgraph.datasets:list_datasets",
    "SharedState": "calgraph.estimation.state:SharedState",
    "open_recording": "calgraph.estimation.state:open_recording",
    "run_demo": "calgraph.estimation.demo:run_demo",
    "job_function": "calgraph.estimation.jobs:job_function",
}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str) -> Any:
    return _lazy.load(__name__, _PUBLIC, name)


def __dir__() -> list[str]:
    return _lazy.names(__name__, _PUBLIC)
