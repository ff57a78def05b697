"""The shared state every stage writes into, its entity layout, and the Rerun sink.

- ``store``       the typed records (Pose, Points, ..., Text) and :class:`SharedState`
- ``layout``      every stage's entity paths, colours, blueprint views and ``log_*`` writers
- ``rerun_sink``  :class:`RerunSink`, :func:`open_recording`, :func:`make_blueprint`, :func:`read_entity_rows`

Importing this package is cheap: the Rerun sink (and Rerun) is loaded on first use of its names.
"""

from __future__ import annotations

from typing import Any

from calgraph import _lazy
from calgraph.estimation.state.layout import (
    GRID,
    VIEWS,
    View,
    log_clusters,
    log_handeye,
    log_mapmerge,
    log_plan,
    log_posegraph,
    log_range,
    log_world,
)
from calgraph.estimation.state.store import (
    ROOTS,
    Calibration,
    Camera,
    Covariances,
    Image,
    LineStrips,
    Points,
    Pose,
    RangeImage,
    Record,
    Scalar,
    SharedState,
    Sink,
    Text,
    Write,
)

#: names of the Rerun sink, imported on first access (they need Rerun)
_SINK = {name: "rerun_sink" for name in ("RerunSink", "open_recording", "make_blueprint", "read_entity_rows")}

__all__ = [
    "ROOTS",
    "Pose",
    "Points",
    "LineStrips",
    "Image",
    "RangeImage",
    "Camera",
    "Calibration",
    "Covariances",
    "Scalar",
    "Text",
    "Record",
    "Write",
    "Sink",
    "SharedState",
    "View",
    "VIEWS",
    "GRID",
    "log_clusters",
    "log_handeye",
    "log_mapmerge",
    "log_plan",
    "log_posegraph",
    "log_range",
    "log_world",
    *_SINK,
]


def __getattr__(name: str) -> Any:
    return _lazy.load(__name__, _SINK, name)


def __dir__() -> list[str]:
    return _lazy.names(__name__, _SINK)
