"""The shared state: one typed store that every stage writes into.

Planning, clustering, range estimation and the estimators produce results;
the job layer writes them here as typed records. The state keeps every write
(nothing is overwritten: ``history`` is append-only, ``latest`` indexes it)
and notifies its sinks, e.g. the Rerun sink in :mod:`calgraph.estimation.state.rerun_sink`.
Writers never see Rerun; they live in :mod:`calgraph.estimation.state.layout`.

Each record names an entity path under one of the documented roots
(see :data:`ROOTS`). A write is stamped with the state's clock: a ``step``
(integer sequence, e.g. station, iteration or frame index) and an optional
``time_s`` (simulated seconds).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError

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
]

#: Documented top-level entity roots of the recording.
ROOTS = ("world", "calibration", "posegraph", "mapmerge", "planning", "perception", "summary")

FloatArray = NDArray[np.float64]


def _array(x: ArrayLike, name: str, shape_tail: tuple[int, ...] | None = None) -> FloatArray:
    a = np.array(x, dtype=float)  # a copy: later changes by the writer do not alter history
    if shape_tail is not None and (a.ndim != len(shape_tail) + 1 or a.shape[1:] != shape_tail):
        raise InputError(f"expected shape (N, {', '.join(map(str, shape_tail))}), got {a.shape}", field=name)
    return a


@dataclass(frozen=True)
class Pose:
    """A rigid frame: ``T_parent_child`` (4, 4), metres.

    ``path`` is the child's entity path; its parent entity is the frame
    ``parent`` (both are names, e.g. ``"world/robot/hand"``).
    """

    path: str
    T_parent_child: FloatArray
    parent: str = "world"
    axis_length_m: float = 0.1


@dataclass(frozen=True)
class Points:
    """A point set, (N, 3) metres (or (N, 2) for planar scenes) in the frame of ``path``'s parent."""

    path: str
    points: FloatArray
    colors: NDArray[np.uint8] | None = None
    radii_m: float | FloatArray | None = None
    labels: Sequence[str] | None = None


@dataclass(frozen=True)
class LineStrips:
    """Polylines: a list of (K, 3) or (K, 2) arrays (trajectories, polygons, matches, paths)."""

    path: str
    strips: tuple[FloatArray, ...]
    closed: bool = False
    colors: NDArray[np.uint8] | None = None
    radius_m: float | None = None


@dataclass(frozen=True)
class Image:
    """An image (H, W) or (H, W, 3): camera frames, mountain functions, confidence maps."""

    path: str
    image: NDArray[np.generic]


@dataclass(frozen=True)
class RangeImage:
    """A range image (H, W), metres along each pixel's ray, NaN where invalid.

    ``K`` (3, 3) pinhole intrinsics (or None for the spherical model),
    ``T_world_cam`` (4, 4), ``confidence`` (H, W) optional.
    """

    path: str
    range_m: FloatArray
    K: FloatArray | None
    T_world_cam: FloatArray
    confidence: FloatArray | None = None


@dataclass(frozen=True)
class Camera:
    """A pinhole camera at ``T_parent_cam`` (4, 4) with intrinsics ``K`` (3, 3), image ``width`` x ``height`` px."""

    path: str
    K: FloatArray
    width: int
    height: int
    T_parent_cam: FloatArray


@dataclass(frozen=True)
class Calibration:
    """An estimated transform with its 6x6 covariance (rotation first, radians then metres).

    ``T`` (4, 4) maps points from ``child`` to ``parent``; ``covariance`` is in
    the tangent space of ``T`` (right perturbation, gtsam's Pose3 convention).
    """

    path: str
    T: FloatArray
    covariance: FloatArray | None
    parent: str
    child: str


@dataclass(frozen=True)
class Covariances:
    """3-D position covariances drawn as ellipsoids: ``centers`` (N, 3), ``covariances`` (N, 3, 3), metres."""

    path: str
    centers: FloatArray
    covariances: FloatArray
    n_sigma: float = 1.0


@dataclass(frozen=True)
class Scalar:
    """One sample of a time series (cost, residual, error)."""

    path: str
    value: float


@dataclass(frozen=True)
class Text:
    """A text document (summary tables, messages), markdown allowed."""

    path: str
    text: str
    markdown: bool = True


Record = Union[Pose, Points, LineStrips, Image, RangeImage, Camera, Calibration, Covariances, Scalar, Text]


@dataclass(frozen=True)
class Write:
    """One write into the state: the record and the clock when it was written."""

    record: Record
    step: int
    time_s: float | None
    index: int


class Sink(Protocol):
    """Something that observes the state, e.g. a Rerun recording."""

    def on_write(self, write: Write) -> None: ...

    def close(self) -> None: ...


@dataclass
class SharedState:
    """The store every stage writes into; notifies sinks on each write.

    Examples
    --------
    >>> state = SharedState()
    >>> state.set_time(step=3)
    >>> _ = state.write(Scalar("posegraph/cost", 1.5))
    >>> state.latest["posegraph/cost"].record.value
    1.5
    """

    sinks: list[Sink] = field(default_factory=list)
    history: list[Write] = field(default_factory=list)
    latest: dict[str, Write] = field(default_factory=dict)
    step: int = 0
    time_s: float | None = None

    def add_sink(self, sink: Sink) -> None:
        """Attach a sink; it sees every later write."""
        self.sinks.append(sink)

    def set_time(self, *, step: int | None = None, time_s: float | None = None) -> None:
        """Move the clock; later writes carry this step and time."""
        if step is not None:
            self.step = int(step)
        if time_s is not None:
            if not np.isfinite(time_s):
                raise InputError(f"time must be finite, got {time_s}", field="time_s")
            self.time_s = float(time_s)

    def write(self, record: Record) -> Write:
        """Store ``record`` stamped with the current clock and notify every sink."""
        root = record.path.split("/", 1)[0]
        if root not in ROOTS:
            raise InputError(f"entity path must start with one of {ROOTS}, got {record.path!r}", field="path")
        w = Write(record=record, step=self.step, time_s=self.time_s, index=len(self.history))
        self.history.append(w)
        self.latest[record.path] = w
        for sink in self.sinks:
            sink.on_write(w)
        return w

    def writes_under(self, prefix: str) -> list[Write]:
        """Every write whose path is ``prefix`` or below it, in order."""
        return [w for w in self.history if w.record.path == prefix or w.record.path.startswith(prefix + "/")]

    def close(self) -> None:
        """Close every sink (a Rerun sink finalises its file)."""
        for sink in self.sinks:
            sink.close()

    # Small constructors that validate shapes at the edge.
    def pose(self, path: str, T_parent_child: ArrayLike, parent: str = "world", axis_length_m: float = 0.1) -> Write:
        """Write a :class:`Pose`; ``T_parent_child`` is (4, 4)."""
        T = np.array(T_parent_child, dtype=float)
        if T.shape != (4, 4):
            raise InputError(f"expected a 4x4 transform, got {T.shape}", field=path)
        return self.write(Pose(path, T, parent, axis_length_m))

    def points(self, path: str, points: ArrayLike, **kwargs: object) -> Write:
        """Write a :class:`Points` record; ``points`` is (N, 2) or (N, 3)."""
        p = np.array(points, dtype=float)
        if p.ndim != 2 or p.shape[1] not in (2, 3):
            raise InputError(f"expected points of shape (N, 2) or (N, 3), got {p.shape}", field=path)
        return self.write(Points(path, p, **kwargs))  # type: ignore[arg-type]

    def strips(self, path: str, strips: Sequence[ArrayLike], **kwargs: object) -> Write:
        """Write a :class:`LineStrips` record from a list of (K, 2) or (K, 3) arrays."""
        arrays = tuple(np.array(s, dtype=float) for s in strips)
        for s in arrays:
            if s.ndim != 2 or s.shape[1] not in (2, 3):
                raise InputError(f"each strip must be (K, 2) or (K, 3), got {s.shape}", field=path)
        return self.write(LineStrips(path, arrays, **kwargs))  # type: ignore[arg-type]

    def scalar(self, path: str, value: float) -> Write:
        """Write one :class:`Scalar` sample."""
        return self.write(Scalar(path, float(value)))

    def text(self, path: str, text: str, markdown: bool = True) -> Write:
        """Write a :class:`Text` record."""
        return self.write(Text(path, text, markdown))
