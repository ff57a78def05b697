"""calgraph datasets: real files located at run time, seeded synthetic generators, file loaders.

>>> import datasets
>>> [d.name for d in datasets.list_datasets("posegraph")][:1]  # doctest: +SKIP
['CSAIL']
"""

from calgraph.datasets import cluster_synth as _cluster_synth  # noqa: F401  (registers its datasets)
from calgraph.datasets import demo_world as _demo_world  # noqa: F401  (registers its datasets)
from calgraph.datasets import flow_synth as _flow_synth  # noqa: F401  (registers its datasets)
from calgraph.datasets import gtsam_data as _gtsam_data  # noqa: F401  (registers its datasets)
from calgraph.datasets import handeye_arm as _handeye_arm  # noqa: F401  (registers its datasets)
from calgraph.datasets import handeye_real as _handeye_real  # noqa: F401  (registers its datasets)
from calgraph.datasets import handeye_synth as _handeye_synth  # noqa: F401  (registers its datasets)
from calgraph.datasets import mapmerge_synth as _mapmerge_synth  # noqa: F401  (registers its datasets)
from calgraph.datasets import planning_synth as _planning_synth  # noqa: F401  (registers its datasets)
from calgraph.datasets.registry import DatasetInfo, info, list_datasets, load, register

__all__ = ["DatasetInfo", "info", "list_datasets", "load", "register"]
