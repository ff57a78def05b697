"""The pose-graph model: :class:`PoseGraph`, :class:`Edge` and the model-pose helpers (numpy only).

A leaf module (numpy, :mod:`calgraph.estimation.errors` and :mod:`calgraph.estimation.geometry`
only), so the file formats in :mod:`calgraph.datasets.posegraph_io` use it without importing gtsam.

Model (:class:`PoseGraph`)
--------------------------
- ``dim`` 2 or 3.
- ``poses``: vertex id (int, may be a gtsam Symbol key) -> pose of the vertex
  in the world frame, ``T_world_i``. 2-D: ``(x, y, theta)`` (m, rad).
  3-D: ``(x, y, z, qx, qy, qz, qw)`` (m, unit quaternion, g2o order); the
  quaternion is kept as read, so a round trip is bit-exact
  (:func:`pose_matrix` gives the 4x4 transform).
- ``edges``: :class:`Edge` ``(i, j, measurement, information)`` with the
  measurement ``T_i_j`` (pose of j in the frame of i) in the same
  parametrisation as a pose, and the full symmetric information matrix in
  g2o order: 2-D ``(x, y, theta)``, 3-D ``(x, y, z, rx, ry, rz)``
  (translation first, rotation as a tangent vector, the convention of g2o,
  gtsam and SE-Sync). ``kernel`` is an optional robust kernel
  ``(name, parameter)``.
- ``fixed``: ids held fixed (g2o ``FIX``).
- ``unknown``: ``(line, tag)`` of every line with a tag the reader does not
  read (reported, never silently dropped), ``comments``: comment lines.
- ``landmarks``: landmark id -> position in the world frame, (2,) or (3,) (m);
  landmark ids are their own name space (gtsam key ``L(id)``, :func:`landmark_key`).
- ``observations``: :class:`Observation` of a landmark from a pose (position in
  the pose's (sensor's) frame, or bearing and range), with the file's fields kept
  as read so that a round trip is exact.
- ``priors``: :class:`Prior` on a pose (g2o ``EDGE_SE3_PRIOR``, ``EDGE_PRIOR_SE2``).
- ``offsets``: g2o ``PARAMS_SE3OFFSET`` id -> sensor pose in the body frame (7,).
  A graph with landmarks or priors is solved with the file's weights only: the
  SE-Sync objective and its certificate are for pose-only graphs
  (:func:`check_pose_only`).
- ``hypotheses_dropped``: alternative measurements of multi-hypothesis ``EDGE2``
  lines (gtsam's ``T1_city10000_04.txt``) that were not read (the first is).
- ``edge2_g2o_order``: how many TORO ``EDGE2`` lines had their information in
  g2o's order instead of TORO's (the reader tells them apart per line).

Storage: a graph read from a file keeps its edges and poses as columns (:class:`EdgeList`,
:class:`PoseMap`: a few arrays, no Python object per edge or pose), so that reading a large file
costs about the size of its numbers. They behave as a list of :class:`Edge` and a dict of poses;
the objects are made, once, when code first iterates them (or looks a pose up), and the graph
then holds them as a plain list and dict do. :meth:`PoseGraph.edge_arrays` and
:meth:`PoseGraph.pose_arrays` give the columns without making any object.

An edge's information read from a file may be indefinite as a whole if its
translation and rotation diagonal blocks are positive definite: the SE-Sync
weights use only those blocks, and ``weights="file"`` rejects such an edge
(:func:`check_information`, naming the line).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Iterator, Mapping, MutableMapping, MutableSequence, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import matrices_from_quat_xyzw, quat_xyzw_from_matrices

__all__ = [
    "Edge",
    "EdgeArrays",
    "EdgeList",
    "PoseGraph",
    "PoseMap",
    "check_information",
    "check_no_landmarks",
    "check_pose_only",
    "landmark_key",
    "Observation",
    "OBSERVATION_TAGS",
    "Prior",
    "observation_model",
    "information_blocks",
    "smallest_eigenvalues",
    "connected_components",
    "odometry_edges",
    "pose_from_matrix",
    "pose_matrix",
    "trajectory_positions",
    "validate",
]

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- model


@dataclass(frozen=True, slots=True)
class Edge:
    """A relative-pose measurement ``T_i_j`` (pose of vertex j in the frame of vertex i).

    ``measurement``: (3,) ``(x, y, theta)`` or (7,) ``(x, y, z, qx, qy, qz, qw)``;
    ``information``: (3, 3) or (6, 6) symmetric positive definite, g2o order
    (translation first); ``kernel``: ``(name, parameter)`` or None;
    ``line``: 1-based line in the source file (0 if built in memory).
    """

    i: int
    j: int
    measurement: FloatArray
    information: FloatArray
    kernel: tuple[str, float] | None = None
    line: int = 0


@dataclass(frozen=True)
class EdgeArrays:
    """The edges of a graph as columns (``m`` edges, ``u`` distinct information matrices).

    ``i``, ``j``, ``line``: (m,) int64; ``measurement``: (m, 3) or (m, 7) (as :class:`Edge`);
    ``information``: (u, n, n) and ``information_index``: (m,) the row of each edge's matrix in
    it (files give most edges one of a few matrices); ``kernels``: edge index -> ``(name, parameter)``
    for the edges that have one.
    """

    i: NDArray[np.int64]
    j: NDArray[np.int64]
    measurement: FloatArray
    information: FloatArray
    information_index: NDArray[np.intp]
    line: NDArray[np.int64]
    kernels: dict[int, tuple[str, float]]

    def __len__(self) -> int:
        return len(self.i)

    def information_per_edge(self) -> FloatArray:
        """(m, n, n): every edge's information matrix (a new array)."""
        return np.asarray(self.information[self.information_index], dtype=np.float64)

    @classmethod
    def of_edges(cls, edges: Sequence[Edge], dim: int) -> EdgeArrays:
        """The columns of a sequence of :class:`Edge` (copies)."""
        m = len(edges)
        d, n = (3, 3) if dim == 2 else (7, 6)
        if m == 0:
            return cls(
                np.zeros(0, np.int64),
                np.zeros(0, np.int64),
                np.zeros((0, d)),
                np.zeros((0, n, n)),
                np.zeros(0, np.intp),
                np.zeros(0, np.int64),
                {},
            )
        return cls(
            np.fromiter((e.i for e in edges), np.int64, m),
            np.fromiter((e.j for e in edges), np.int64, m),
            np.stack([np.asarray(e.measurement, dtype=float) for e in edges]),
            np.stack([np.asarray(e.information, dtype=float) for e in edges]),
            np.arange(m, dtype=np.intp),
            np.fromiter((e.line for e in edges), np.int64, m),
            {k: e.kernel for k, e in enumerate(edges) if e.kernel is not None},
        )


class EdgeList(MutableSequence[Edge]):
    """The edges of a :class:`PoseGraph`: a list of :class:`Edge`, stored as :class:`EdgeArrays` until
    the objects are needed.

    Reading a file gives the columnar form; indexing one edge makes that :class:`Edge` (its
    measurement a view of the column, so writes to it reach the graph); iterating, slicing or
    changing the list makes every :class:`Edge` once and keeps them (a plain list from then on).
    """

    __slots__ = ("_cols", "_items")

    def __init__(self, edges: Iterable[Edge] = ()):
        self._items: list[Edge] | None = list(edges)
        self._cols: EdgeArrays | None = None

    @classmethod
    def from_arrays(cls, cols: EdgeArrays) -> EdgeList:
        """An edge list holding ``cols`` (no copy)."""
        out = cls()
        out._items, out._cols = None, cols
        return out

    @property
    def columnar(self) -> bool:
        """Whether the edges are still held as columns only (no :class:`Edge` objects made)."""
        return self._items is None

    def arrays(self, dim: int) -> EdgeArrays:
        """The edges as columns: the stored ones (no copy) or made from the :class:`Edge` objects."""
        if self._cols is not None:
            return self._cols
        return EdgeArrays.of_edges(self._list(), dim)

    def _edge(self, r: int) -> Edge:
        c = self._cols
        assert c is not None
        return Edge(
            int(c.i[r]),
            int(c.j[r]),
            c.measurement[r],
            c.information[c.information_index[r]],
            c.kernels.get(r),
            int(c.line[r]),
        )

    def _list(self) -> list[Edge]:
        if self._items is None:
            c = self._cols
            assert c is not None
            infos = list(c.information)  # one view per distinct matrix, shared by its edges
            kernels: list[tuple[str, float] | None] = [None] * len(c)
            for r, kern in c.kernels.items():
                kernels[r] = kern
            self._items = list(
                map(
                    Edge,
                    c.i.tolist(),
                    c.j.tolist(),
                    c.measurement,
                    [infos[x] for x in c.information_index.tolist()],
                    kernels,
                    c.line.tolist(),
                )
            )
            self._cols = None
        return self._items

    def __len__(self) -> int:
        return len(self._items) if self._items is not None else len(self._cols)  # type: ignore[arg-type]

    @overload
    def __getitem__(self, k: int) -> Edge: ...
    @overload
    def __getitem__(self, k: slice) -> list[Edge]: ...
    def __getitem__(self, k: int | slice) -> Edge | list[Edge]:
        if self._items is None and not isinstance(k, slice):
            n = len(self)
            r = k + n if k < 0 else k
            if not 0 <= r < n:
                raise IndexError("edge index out of range")
            return self._edge(r)
        return self._list()[k]

    @overload
    def __setitem__(self, k: int, v: Edge) -> None: ...
    @overload
    def __setitem__(self, k: slice, v: Iterable[Edge]) -> None: ...
    def __setitem__(self, k: Any, v: Any) -> None:
        self._list()[k] = v

    def __delitem__(self, k: int | slice) -> None:
        del self._list()[k]

    def insert(self, index: int, value: Edge) -> None:
        self._list().insert(index, value)

    def __iter__(self) -> Iterator[Edge]:
        return iter(self._list())

    def sort(self, *, key: Any = None, reverse: bool = False) -> None:
        self._list().sort(key=key, reverse=reverse)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, (EdgeList, list)):
            return list(self) == list(other)
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"EdgeList({len(self)} edges{', columnar' if self.columnar else ''})"


class PoseMap(MutableMapping[int, FloatArray]):
    """The poses of a :class:`PoseGraph`: a dict vertex id -> pose, stored as an id column and a pose
    array until a pose is looked up.

    Reading a file gives the columnar form; iterating the ids and ``len`` keep it; looking a pose
    up (``poses[v]``, ``v in poses``, ``items()``) or changing the map makes the dict once (each pose
    a view of the array) and keeps it.
    """

    __slots__ = ("_dict", "_ids", "_values")

    def __init__(self, poses: Mapping[int, FloatArray] | Iterable[tuple[int, FloatArray]] = ()):
        self._dict: dict[int, FloatArray] | None = dict(poses)
        self._ids: NDArray[np.int64] | None = None
        self._values: FloatArray | None = None

    @classmethod
    def from_arrays(cls, ids: NDArray[np.int64], values: FloatArray) -> PoseMap:
        """Poses ``values[k]`` of the vertices ``ids[k]`` (ids distinct; no copy)."""
        out = cls()
        out._dict, out._ids, out._values = None, ids, values
        return out

    @property
    def columnar(self) -> bool:
        """Whether the poses are still held as columns only (no dict made)."""
        return self._dict is None

    def arrays(self, dim: int) -> tuple[NDArray[np.int64], FloatArray]:
        """``(ids (n,), poses (n, 3) or (n, 7))`` in the map's order: the stored columns (no copy) or made."""
        if self._dict is None:
            assert self._ids is not None and self._values is not None
            return self._ids, self._values
        n = len(self._dict)
        ids = np.fromiter(self._dict, np.int64, n)
        vals = np.stack(list(self._dict.values())) if n else np.zeros((0, 3 if dim == 2 else 7))
        return ids, np.asarray(vals, dtype=np.float64)

    def _d(self) -> dict[int, FloatArray]:
        if self._dict is None:
            assert self._ids is not None and self._values is not None
            self._dict = dict(zip(self._ids.tolist(), self._values, strict=True))
            self._ids = self._values = None
        return self._dict

    def __getitem__(self, k: int) -> FloatArray:
        return self._d()[k]

    def __setitem__(self, k: int, v: FloatArray) -> None:
        self._d()[k] = v

    def __delitem__(self, k: int) -> None:
        del self._d()[k]

    def __iter__(self) -> Iterator[int]:
        if self._dict is None:
            assert self._ids is not None
            return iter(self._ids.tolist())
        return iter(self._dict)

    def __len__(self) -> int:
        if self._dict is None:
            assert self._ids is not None
            return len(self._ids)
        return len(self._dict)

    def __contains__(self, k: object) -> bool:
        return k in self._d()

    def __repr__(self) -> str:
        return f"PoseMap({len(self)} poses{', columnar' if self.columnar else ''})"


#: observation tag -> (dimension, kind, number of numeric fields after the ids (and the offset id))
OBSERVATION_TAGS: dict[str, tuple[int, str, int]] = {
    "EDGE_SE2_XY": (2, "position", 5),  # x y I11 I12 I22 (information)
    "LANDMARK2": (2, "position", 5),  # x y I11 I12 I22 (information)
    "LANDMARK": (2, "position", 5),  # x y C11 C12 C22 (covariance; victoria_park.txt)
    "BR": (2, "bearing_range", 4),  # bearing range sigma_bearing sigma_range
    "EDGE_SE3_TRACKXYZ": (3, "position", 9),  # [offset id] x y z I11 I12 I13 I22 I23 I33
}


@dataclass(frozen=True, slots=True)
class Observation:
    """A measurement of landmark ``landmark`` from pose ``pose``, as the file's ``tag`` says.

    ``values``: the numeric fields after the ids (and after the offset id), as read
    (:data:`OBSERVATION_TAGS` gives their layout); :func:`observation_model` turns them into
    a measurement and its weight. ``offset``: ``PARAMS_SE3OFFSET`` id of the sensor
    (``EDGE_SE3_TRACKXYZ``), else None. ``line``: 1-based line in the file (0 in memory).
    """

    tag: str
    pose: int
    landmark: int
    values: FloatArray
    line: int = 0
    offset: int | None = None


@dataclass(frozen=True, slots=True)
class Prior:
    """A prior ``T_world_pose`` (times the sensor ``offset``, if any) with its information (g2o order).

    ``measurement``: (3,) or (7,) model pose; ``information``: (3, 3) or (6, 6), translation first.
    """

    tag: str
    pose: int
    measurement: FloatArray
    information: FloatArray
    line: int = 0
    offset: int | None = None


def landmark_key(landmark: int) -> int:
    """gtsam key of a landmark: ``Symbol('l', id)`` (gtsam's readG2o and load2D use the same)."""
    return (ord("l") << 56) | int(landmark)


def observation_model(obs: Observation) -> tuple[str, FloatArray, FloatArray]:
    """``(kind, measurement, weight)`` of an observation.

    ``"position"``: measurement (d,) the landmark in the pose's (sensor's) frame, weight its
    (d, d) information; ``"bearing_range"``: measurement (bearing rad, range m), weight the two
    sigmas (rad, m).
    """
    v = obs.values
    kind = OBSERVATION_TAGS[obs.tag][1]
    if kind == "bearing_range":
        return kind, v[:2].copy(), v[2:4].copy()
    if obs.tag == "EDGE_SE3_TRACKXYZ":
        z, upper = v[:3], v[3:9]
        iu = np.triu_indices(3)
        n = 3
    else:
        z, upper = v[:2], v[2:5]
        iu = np.triu_indices(2)
        n = 2
    M: FloatArray = np.zeros((n, n))
    M[iu] = upper
    M = M + np.triu(M, 1).T
    if obs.tag == "LANDMARK":
        M = np.asarray(np.linalg.inv(M), dtype=np.float64)
    return kind, z.copy(), M


@dataclass
class PoseGraph:
    """A pose graph: vertex poses, relative-pose edges, fixed ids (see the module docstring)."""

    dim: int
    poses: MutableMapping[int, FloatArray] = field(default_factory=PoseMap)
    edges: MutableSequence[Edge] = field(default_factory=EdgeList)
    fixed: set[int] = field(default_factory=set)
    unknown: list[tuple[int, str]] = field(default_factory=list)
    comments: list[str] = field(default_factory=list)
    source: str | None = None
    #: landmark id -> world position (2,) / (3,)
    landmarks: dict[int, FloatArray] = field(default_factory=dict)
    observations: list[Observation] = field(default_factory=list)
    priors: list[Prior] = field(default_factory=list)
    #: ``PARAMS_SE3OFFSET`` id -> sensor pose in the body frame (7,)
    offsets: dict[int, FloatArray] = field(default_factory=dict)
    #: alternative hypotheses of multi-hypothesis EDGE2 lines that were not read
    hypotheses_dropped: int = 0
    #: TORO ``EDGE2`` lines whose information was written in g2o order (told apart per line; see posegraph_io)
    edge2_g2o_order: int = 0

    @property
    def has_vertices(self) -> bool:
        return bool(self.poses)

    @property
    def pose_only(self) -> bool:
        """No landmarks, observations or priors: the SE-Sync objective and certificate apply."""
        return not (self.landmarks or self.observations or self.priors)

    def landmark_ids(self) -> list[int]:
        """Every landmark id (vertex or observed), sorted."""
        return sorted(set(self.landmarks) | {o.landmark for o in self.observations})

    def vertex_ids(self) -> list[int]:
        """Every id that appears in a vertex, an edge, an observation or a prior, sorted."""
        if isinstance(self.edges, EdgeList) and self.edges.columnar:
            return self.vertex_id_array().tolist()  # type: ignore[no-any-return]
        ids = set(self.poses)
        for e in self.edges:
            ids.add(e.i)
            ids.add(e.j)
        ids.update(o.pose for o in self.observations)
        ids.update(p.pose for p in self.priors)
        return sorted(ids)

    def vertex_id_array(self) -> NDArray[np.int64]:
        """(k,) :meth:`vertex_ids` as an array (made from the columns, without Python ints, when the
        graph holds its edges as columns)."""
        if not (isinstance(self.edges, EdgeList) and self.edges.columnar):
            return np.array(self.vertex_ids(), dtype=np.int64)
        parts = [np.fromiter(self.poses, np.int64, len(self.poses)), *self._edge_ids()]
        parts.append(np.fromiter((o.pose for o in self.observations), np.int64, len(self.observations)))
        parts.append(np.fromiter((p.pose for p in self.priors), np.int64, len(self.priors)))
        return np.unique(np.concatenate(parts))

    def _edge_ids(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """``(i (m,), j (m,))`` of the edges (the columns, or read from the :class:`Edge` objects)."""
        if isinstance(self.edges, EdgeList) and self.edges.columnar:
            E = self.edges.arrays(self.dim)
            return E.i, E.j
        m = len(self.edges)
        return np.fromiter((e.i for e in self.edges), np.int64, m), np.fromiter((e.j for e in self.edges), np.int64, m)

    def edge_arrays(self) -> EdgeArrays:
        """The edges as columns (:class:`EdgeArrays`), without making :class:`Edge` objects if they are
        stored as columns (a graph read from a file). Do not write into the arrays."""
        if isinstance(self.edges, EdgeList):
            return self.edges.arrays(self.dim)
        return EdgeArrays.of_edges(self.edges, self.dim)

    def pose_arrays(self) -> tuple[NDArray[np.int64], FloatArray]:
        """``(ids (n,), poses (n, 3) or (n, 7))`` of the pose vertices, in the graph's order, without
        making a dict if they are stored as columns. Do not write into the arrays."""
        if isinstance(self.poses, PoseMap):
            return self.poses.arrays(self.dim)
        return PoseMap(self.poses).arrays(self.dim)

    def pose_matrix(self, vertex: int) -> FloatArray:
        """``T_world_vertex`` as a (3, 3) (2-D) or (4, 4) (3-D) homogeneous matrix."""
        return pose_matrix(self.poses[vertex])

    def unknown_tags(self) -> dict[str, int]:
        """Count of lines per unread tag."""
        out: dict[str, int] = {}
        for _, tag in self.unknown:
            out[tag] = out.get(tag, 0) + 1
        return out

    def warn_unknown(self, stream=None) -> None:  # type: ignore[no-untyped-def]
        """Print one warning line per unread tag (CLI level)."""
        for tag, n in self.unknown_tags().items():
            first = next(ln for ln, t in self.unknown if t == tag)
            print(
                f"warning: {self.source or 'pose graph'}: {n} line(s) with unread tag {tag!r} (first at line {first})",
                file=stream or sys.stderr,
            )

    def add_edge(
        self,
        i: int,
        j: int,
        measurement: ArrayLike,
        information: ArrayLike,
        kernel: tuple[str, float] | None = None,
    ) -> Edge:
        """Append a validated edge built in memory; returns it.

        ``measurement`` is ``T_i_j`` as a model pose ((3,) or (7,)) or a
        homogeneous matrix ((3, 3) or (4, 4)); ``information`` in g2o order
        (translation first).
        """
        m = np.array(measurement, dtype=float)
        if m.ndim == 2:
            m = pose_from_matrix(m)
        m = m.reshape(-1)
        if not np.all(np.isfinite(m)):
            raise InputError("measurement has non-finite entries", field="edge")
        info = np.array(information, dtype=float)
        n = 3 if self.dim == 2 else 6
        if m.shape != ((3,) if self.dim == 2 else (7,)):
            raise InputError(f"measurement must have {3 if self.dim == 2 else 7} entries, got {m.shape}", field="edge")
        if info.shape != (n, n):
            raise InputError(f"information must be {n}x{n}, got {info.shape}", field="edge")
        check_information(info[None], [0], None)
        e = Edge(int(i), int(j), m, info, kernel)
        self.edges.append(e)
        return e


def connected_components(ids: Sequence[int], edges: Iterable[tuple[int, int]]) -> list[list[int]]:
    """Connected components of the graph (vertex ids and edge pairs), largest first, ids sorted."""
    parent = {v: v for v in ids}

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in edges:
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
    comps: dict[int, list[int]] = {}
    for v in ids:
        comps.setdefault(find(v), []).append(v)
    return sorted((sorted(c) for c in comps.values()), key=lambda c: (-len(c), c[0]))


# --------------------------------------------------------------------------- model poses


def pose_matrix(pose: ArrayLike) -> FloatArray:
    """Homogeneous matrix of a model pose: (3,) -> (3, 3) SE(2); (7,) -> (4, 4) SE(3)."""
    p = np.asarray(pose, dtype=float)
    if p.shape == (3,):
        c, s = math.cos(p[2]), math.sin(p[2])
        return np.array([[c, -s, p[0]], [s, c, p[1]], [0.0, 0.0, 1.0]])
    if p.shape == (7,):
        T = np.eye(4)
        T[:3, :3] = matrices_from_quat_xyzw(p[3:])
        T[:3, 3] = p[:3]
        return T
    raise InputError(f"a pose has 3 (x, y, theta) or 7 (x, y, z, qx, qy, qz, qw) entries, got shape {p.shape}")


def pose_from_matrix(T: ArrayLike) -> FloatArray:
    """Model pose from a (3, 3) SE(2) or (4, 4) SE(3) homogeneous matrix."""
    T = np.asarray(T, dtype=float)
    if T.shape == (3, 3):
        return np.array([T[0, 2], T[1, 2], math.atan2(T[1, 0], T[0, 0])])
    if T.shape == (4, 4):
        return np.concatenate([T[:3, 3], quat_xyzw_from_matrices(T[:3, :3])])
    raise InputError(f"expected a 3x3 or 4x4 homogeneous matrix, got shape {T.shape}")


# --------------------------------------------------------------------------- checks and graph properties


def smallest_eigenvalues(info: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """``(eig_min (k,), positive_definite (k,))`` of (k, n, n) symmetric matrices.

    Positive definite: the smallest eigenvalue exceeds ``1e-12`` times the largest entry.
    """
    if len(info) == 0:
        return np.zeros(0), np.zeros(0, dtype=bool)
    eig_min: FloatArray = np.linalg.eigvalsh(info)[:, 0].astype(np.float64)
    scale = np.abs(info).max(axis=(1, 2))
    pd: NDArray[np.bool_] = eig_min > 1e-12 * np.maximum(scale, 1e-300)
    return eig_min, pd


def information_blocks(dim: int) -> tuple[tuple[str, slice], tuple[str, slice]]:
    """The translation and rotation diagonal blocks of a g2o-order information matrix."""
    return ("translation", slice(0, dim)), ("rotation", slice(dim, 3 if dim == 2 else 6))


def check_information(
    info: FloatArray, line_numbers: Sequence[int], path: Path | str | None, *, blocks_only: bool = False
) -> None:
    """Every (k, n, n) information matrix must be symmetric positive definite.

    ``line_numbers`` (k,) are the 1-based source lines named in the :class:`InputError`
    (0: built in memory), ``path`` the file (or None). ``blocks_only``: only the
    translation and rotation diagonal blocks must be positive definite (all that the
    SE-Sync weights use: the traces of the blocks' inverses); an indefinite whole
    matrix is then accepted (the reader's rule, so that ``--weights sesync`` reads it).
    """
    if len(info) == 0:
        return
    if not np.all(np.isfinite(info)):
        k = int(np.argwhere(~np.isfinite(info).all(axis=(1, 2)))[0, 0])
        raise InputError("information matrix has non-finite entries", path=path, line=line_numbers[k] or None)
    eig_min, pd = smallest_eigenvalues(info)
    if pd.all():
        return
    dim = 2 if info.shape[1] == 3 else 3
    for name, b in information_blocks(dim):
        eb, pdb = smallest_eigenvalues(info[:, b, b])
        if not pdb.all():
            k = int(np.argmin(pdb))
            raise InputError(
                f"information matrix is not positive definite (smallest eigenvalue {eig_min[k]:.3g}), "
                f"nor is its {name} block (smallest eigenvalue {eb[k]:.3g})",
                path=path,
                line=line_numbers[k] or None,
            )
    if not blocks_only:
        k = int(np.argmin(pd))
        raise InputError(
            f"information matrix is not positive definite (smallest eigenvalue {eig_min[k]:.3g}), as "
            "--weights file needs; --weights sesync reads it (it uses only the traces of the inverses of the "
            "translation and rotation blocks, which are positive definite)",
            path=path,
            line=line_numbers[k] or None,
        )


def check_pose_only(g: PoseGraph, what: str) -> None:
    """:class:`InputError` naming ``what`` if ``g`` has landmarks or priors (SE-Sync is for pose-only graphs)."""
    if g.pose_only:
        return
    parts = []
    if g.landmark_ids():
        parts.append(f"{len(g.landmark_ids())} landmarks ({len(g.observations)} observations)")
    if g.priors:
        parts.append(f"{len(g.priors)} pose priors")
    raise InputError(
        f"{what} is for pose-only graphs (poses and relative-pose edges); this graph has {' and '.join(parts)}: "
        "solve it with --weights file (no certificate)",
        path=g.source,
    )


#: the former name
check_no_landmarks = check_pose_only


def _one_component(nodes: NDArray[np.int64], a: NDArray[np.int64], b: NDArray[np.int64]) -> bool:
    """Whether the sorted ``nodes`` with edges ``a[k] - b[k]`` form one connected component (scipy, no per-vertex
    Python objects: bounded memory on large graphs)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as cc

    n = len(nodes)
    if n <= 1:
        return True
    ia, ib = np.searchsorted(nodes, a), np.searchsorted(nodes, b)
    adj = coo_matrix((np.ones(len(ia), dtype=np.int8), (ia, ib)), shape=(n, n))
    return bool(cc(adj, directed=False)[0] == 1)


def validate(g: PoseGraph, *, check_connected: bool = True, path: Path | None = None) -> None:
    """Check references and connectivity; :class:`InputError` naming the line or the components."""
    if not (g.edges or g.observations or g.priors):
        if not g.landmarks:
            raise InputError("pose graph has no edges", path=path)
        return  # a map (poses and landmarks, no measurements: gtsam's example_with_vertices.g2o); nothing to solve
    if len(g.poses):
        pids = np.sort(g.pose_arrays()[0])

        def missing(v: NDArray[np.int64]) -> NDArray[np.bool_]:
            at = np.minimum(np.searchsorted(pids, v), len(pids) - 1)
            return np.asarray(pids[at] != v)

        E = g.edge_arrays()
        bad_i, bad_j = missing(E.i), missing(E.j)
        if bad_i.any() or bad_j.any():
            r = int(np.argmax(bad_i | bad_j))  # the first such edge; its i before its j
            v = int(E.i[r] if bad_i[r] else E.j[r])
            raise InputError(
                f"edge refers to vertex {v}, which has no VERTEX line", path=path, line=int(E.line[r]) or None
            )
        for group in (g.observations, g.priors):
            if not group:
                continue
            bad = missing(np.fromiter((o.pose for o in group), np.int64, len(group)))
            if bad.any():
                o = group[int(np.argmax(bad))]
                raise InputError(
                    f"{o.tag} refers to pose {o.pose}, which has no VERTEX line", path=path, line=o.line or None
                )
    for o in g.observations:
        if o.offset is not None and o.offset not in g.offsets:
            raise InputError(
                f"{o.tag} refers to PARAMS_SE3OFFSET {o.offset}, which is not defined", path=path, line=o.line or None
            )
    for pr in g.priors:
        if pr.offset is not None and pr.offset not in g.offsets:
            raise InputError(
                f"{pr.tag} refers to PARAMS_SE3OFFSET {pr.offset}, which is not defined",
                path=path,
                line=pr.line or None,
            )
    if g.landmarks:
        for o in g.observations:
            if o.landmark not in g.landmarks:
                raise InputError(
                    f"{o.tag} refers to landmark {o.landmark}, which has no vertex line", path=path, line=o.line or None
                )
    if g.fixed and len(g.poses):
        in_poses = set(g.pose_arrays()[0][np.isin(g.pose_arrays()[0], list(g.fixed))].tolist())
        for f in g.fixed:
            if f not in in_poses:
                raise InputError(f"FIX refers to vertex {f}, which has no VERTEX line", path=path)
    if check_connected:
        ids = g.vertex_id_array()
        # landmarks join the poses that see them (named -1 - id here, to keep them apart from pose ids)
        lids = -1 - np.array(g.landmark_ids(), dtype=np.int64)
        E = g.edge_arrays()
        a, b = E.i, E.j
        if g.observations:
            a = np.concatenate([a, np.fromiter((o.pose for o in g.observations), np.int64, len(g.observations))])
            b = np.concatenate(
                [b, np.fromiter((-1 - o.landmark for o in g.observations), np.int64, len(g.observations))]
            )
        nodes = np.unique(np.concatenate([ids, lids]))
        comps = [nodes.tolist()] if _one_component(nodes, a, b) else None
        if comps is None:  # name the components (the slower, per-vertex way)
            comps = connected_components(ids.tolist() + lids.tolist(), zip(a.tolist(), b.tolist(), strict=True))
        anchored = {p.pose for p in g.priors}
        if len(comps) > 1 and not (anchored and all(anchored.intersection(c) for c in comps)):

            def name(v: int) -> str:
                return str(v) if v >= 0 else f"landmark {-1 - v}"

            def show(c: list[int]) -> str:
                return f"{len(c)} vertices [{', '.join(map(name, c[:5]))}{', ...' if len(c) > 5 else ''}]"

            raise InputError(
                f"pose graph is disconnected: {len(comps)} components: " + "; ".join(show(c) for c in comps[:5]),
                path=path,
            )


def odometry_edges(graph: PoseGraph) -> NDArray[np.bool_]:
    """(m,) True for edges between consecutive ids (odometry), False for loop closures."""
    E = graph.edge_arrays()
    return np.asarray(np.abs(E.j - E.i) == 1, dtype=bool)


def trajectory_positions(graph: PoseGraph, poses: dict[int, FloatArray]) -> FloatArray:
    """(n, 3) positions of the poses in id order (z = 0 in 2-D)."""
    ids = sorted(poses)
    P = np.stack([poses[v] for v in ids])
    if graph.dim == 2:
        return np.column_stack([P[:, :2], np.zeros(len(P))])
    return P[:, :3].copy()
