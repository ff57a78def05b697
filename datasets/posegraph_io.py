"""Pose graphs in memory and their file formats: g2o, TORO and TUM trajectories.

Written here (not gtsam's ``readG2o``/``writeG2o``), because gtsam 4.3 silently
drops 2-D edges after a ``FIX`` line, ignores robust kernels in 3-D, writes
6 significant digits and loses key letters.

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
- ``unknown``: ``(line, tag)`` of every line with a tag this module does not
  read (reported, never silently dropped), ``comments``: comment lines.

Formats
-------
g2o: ``VERTEX_SE2 id x y th``, ``EDGE_SE2 i j x y th I11 I12 I13 I22 I23 I33``,
``VERTEX_SE3:QUAT id x y z qx qy qz qw``, ``EDGE_SE3:QUAT i j x y z qx qy qz qw``
followed by the 21 upper-triangular entries of the 6x6 information, row by
row, translation then rotation; ``FIX id ...``; ``#`` comments. Robust
kernels have no g2o syntax; they are written as a comment
``# calgraph:kernel NAME PARAM`` on the line before the edge, so other
readers still read the file.

TORO (Grisetti et al., "A tree parameterization for efficiently computing
maximum likelihood maps", RSS 2007): ``VERTEX2 id x y th``,
``EDGE2 i j x y th Ixx Ixy Iyy Itt Ixt Iyt`` (note TORO's own order of the
information entries, unlike g2o's), ``VERTEX3 id x y z roll pitch yaw``
(``R = Rz(yaw) Ry(pitch) Rx(roll)``), ``EDGE3 i j x y z roll pitch yaw``
followed by 21 upper-triangular information entries row by row in the order
``(x, y, z, roll, pitch, yaw)``, read as translation then rotation tangent
(the interpretation gtsam's reader uses; exact for diagonal information near
identity, which is what TORO files contain).

TUM trajectories: ``timestamp tx ty tz qx qy qz qw`` per line.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import write_atomic
from calgraph.estimation.geometry import matrices_from_quat_xyzw, quat_xyzw_from_matrices

__all__ = [
    "Edge",
    "PoseGraph",
    "read_g2o",
    "write_g2o",
    "read_toro",
    "write_toro",
    "read_posegraph",
    "read_tum",
    "write_tum",
    "pose_matrix",
    "pose_from_matrix",
    "connected_components",
    "validate",
    "G2O_TAGS",
    "TORO_TAGS",
]

FloatArray = NDArray[np.float64]

# tag -> (dimension, number of fields after the tag)
G2O_TAGS = {"VERTEX_SE2": (2, 4), "EDGE_SE2": (2, 11), "VERTEX_SE3:QUAT": (3, 8), "EDGE_SE3:QUAT": (3, 30)}
TORO_TAGS = {"VERTEX2": (2, 4), "EDGE2": (2, 11), "VERTEX3": (3, 7), "EDGE3": (3, 29)}
_KERNEL_PREFIX = "# calgraph:kernel"
KERNELS = ("huber", "cauchy", "gemanmcclure", "tukey")

_IU3 = np.triu_indices(3)
_IU6 = np.triu_indices(6)
# TORO EDGE2 information order: xx xy yy tt xt yt
_TORO2 = (np.array([0, 0, 1, 2, 0, 1]), np.array([0, 1, 1, 2, 2, 2]))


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


@dataclass
class PoseGraph:
    """A pose graph: vertex poses, relative-pose edges, fixed ids (see the module docstring)."""

    dim: int
    poses: dict[int, FloatArray] = field(default_factory=dict)
    edges: list[Edge] = field(default_factory=list)
    fixed: set[int] = field(default_factory=set)
    unknown: list[tuple[int, str]] = field(default_factory=list)
    comments: list[str] = field(default_factory=list)
    source: str | None = None

    @property
    def has_vertices(self) -> bool:
        return bool(self.poses)

    def vertex_ids(self) -> list[int]:
        """Every id that appears in a vertex or an edge, sorted."""
        ids = set(self.poses)
        for e in self.edges:
            ids.add(e.i)
            ids.add(e.j)
        return sorted(ids)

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
        _check_information(info[None], [0], None)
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


# --------------------------------------------------------------------------- rotations


def _rpy_to_matrix(rpy: FloatArray) -> FloatArray:
    """(..., 3) roll, pitch, yaw -> (..., 3, 3) ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = rpy[..., 0], rpy[..., 1], rpy[..., 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty(rpy.shape[:-1] + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def _matrix_to_rpy(R: FloatArray) -> FloatArray:
    """Inverse of :func:`_rpy_to_matrix` (pitch in [-pi/2, pi/2])."""
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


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


# --------------------------------------------------------------------------- reading


def _split_lines(path: Path) -> list[str]:
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except FileNotFoundError:
        raise InputError("file not found", path=path) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not a text file ({exc.reason} at byte {exc.start})", path=path) from None
    return text.splitlines()


def _numeric_block(path: Path, lines: list[str], idx: list[int], tag: str, nfields: int) -> NDArray[np.str_]:
    """Fields (k, nfields) as strings of the lines ``idx`` (0-based) with ``tag``; InputError on a bad count."""
    toks = [lines[k].split()[1:] for k in idx]
    for k, t in zip(idx, toks, strict=True):
        if len(t) != nfields:
            raise InputError(
                f"{tag} expects {nfields} fields after the tag, found {len(t)}"
                + (" (truncated line?)" if len(t) < nfields else ""),
                path=path,
                line=k + 1,
            )
    return np.array(toks, dtype=str).reshape(len(idx), nfields)


def _fast_block(
    path: Path, lines: list[str], idx: list[int], tag: str, nfields: int, nids: int
) -> tuple[NDArray[np.int64], FloatArray]:
    """Parse the lines ``idx`` with ``tag`` as a block: ``(ids (k, nids), values (k, nfields - nids))``.

    Vectorised (one ``np.fromstring`` over the block); any irregularity falls
    back to the line-by-line path, which names the offending line.
    """
    k = len(idx)
    for r in idx:
        if len(lines[r].split()) != nfields + 1:
            break
    else:
        body = " ".join([lines[r].lstrip()[len(tag) :] for r in idx])
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                flat = np.fromstring(body, dtype=float, sep=" ")  # noqa: NPY201
            except (DeprecationWarning, ValueError):
                flat = np.empty(0)
        if flat.size == k * nfields:
            arr = flat.reshape(k, nfields)
            idv = arr[:, :nids]
            vals = arr[:, nids:]
            if np.all(np.isfinite(vals)) and np.all(np.abs(idv) < 2.0**52) and np.all(idv == np.round(idv)):
                return idv.astype(np.int64), np.ascontiguousarray(vals)
    fields = _numeric_block(path, lines, idx, tag, nfields)
    return _ints(path, fields[:, :nids], idx, tag), _floats(path, fields[:, nids:], idx, tag)


def _floats(path: Path, fields: NDArray[np.str_], idx: list[int], tag: str) -> FloatArray:
    try:
        vals = fields.astype(float)
    except ValueError:
        for r, k in enumerate(idx):
            for c, s in enumerate(fields[r]):
                try:
                    float(s)
                except ValueError:
                    raise InputError(f"{tag} field {c + 2} is not a number: {s!r}", path=path, line=k + 1) from None
        raise
    bad = ~np.isfinite(vals)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InputError(f"{tag} field {c + 2} is not finite: {fields[r, c]!r}", path=path, line=idx[r] + 1)
    return vals


def _ints(path: Path, fields: NDArray[np.str_], idx: list[int], tag: str) -> NDArray[np.int64]:
    try:
        return np.array([[int(s) for s in row] for row in fields.tolist()], dtype=np.int64).reshape(fields.shape)
    except (ValueError, OverflowError):
        for r, k in enumerate(idx):
            for c, s in enumerate(fields[r]):
                try:
                    int(s)
                except ValueError:
                    raise InputError(
                        f"{tag} id field {c + 2} is not an integer: {s!r}", path=path, line=k + 1
                    ) from None
                if not -(2**63) <= int(s) < 2**63:
                    raise InputError(
                        f"{tag} id field {c + 2} does not fit in 64 bits: {s}", path=path, line=k + 1
                    ) from None
        raise


def _check_information(info: FloatArray, line_numbers: Sequence[int], path: Path | None) -> None:
    """Every (k, n, n) information matrix must be symmetric positive definite."""
    if len(info) == 0:
        return
    if not np.all(np.isfinite(info)):
        k = int(np.argwhere(~np.isfinite(info).all(axis=(1, 2)))[0, 0])
        raise InputError("information matrix has non-finite entries", path=path, line=line_numbers[k] or None)
    eig_min = np.linalg.eigvalsh(info)[:, 0]
    scale = np.abs(info).max(axis=(1, 2))
    bad = eig_min <= 1e-12 * np.maximum(scale, 1e-300)
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(
            f"information matrix is not positive definite (smallest eigenvalue {eig_min[k]:.3g})",
            path=path,
            line=line_numbers[k] or None,
        )


def _check_quaternions(q: FloatArray, idx: list[int], path: Path, tag: str) -> None:
    n = np.linalg.norm(q, axis=1)
    bad = np.abs(n - 1.0) > 1e-3
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(f"{tag} quaternion has norm {n[k]:.6g}, expected 1", path=path, line=idx[k] + 1)


def _symmetric_from_upper(vals: FloatArray, n: int, order: tuple[NDArray[np.intp], NDArray[np.intp]]) -> FloatArray:
    info = np.zeros((len(vals), n, n))
    r, c = order
    info[:, r, c] = vals
    info[:, c, r] = vals
    return info


def _read(path: str | os.PathLike[str], tags: dict[str, tuple[int, int]], check_connected: bool) -> PoseGraph:
    p = Path(path)
    lines = _split_lines(p)
    by_tag: dict[str, list[int]] = {}
    unknown: list[tuple[int, str]] = []
    comments: list[str] = []
    fix_lines: list[int] = []
    kernel_at: dict[int, tuple[str, float]] = {}
    for k, line in enumerate(lines):
        s = line.lstrip()
        if not s:
            continue
        if s[0] == "#":
            if s.startswith(_KERNEL_PREFIX):
                parts = s[len(_KERNEL_PREFIX) :].split()
                if len(parts) != 2 or parts[0] not in KERNELS:
                    raise InputError(f"kernel comment expects 'NAME PARAM' with NAME in {KERNELS}", path=p, line=k + 1)
                try:
                    kernel_at[k + 1] = (parts[0], float(parts[1]))
                except ValueError:
                    raise InputError(f"kernel parameter is not a number: {parts[1]!r}", path=p, line=k + 1) from None
            else:
                comments.append(line)
            continue
        tag = s.split(None, 1)[0]
        if tag in tags:
            by_tag.setdefault(tag, []).append(k)
        elif tag == "FIX":
            fix_lines.append(k)
        else:
            unknown.append((k + 1, tag))
    dims = {tags[t][0] for t in by_tag}
    if not dims:
        raise InputError(f"no pose-graph lines found (expected tags {sorted(tags)})", path=p)
    if len(dims) > 1:
        raise InputError("file mixes 2-D and 3-D tags", path=p)
    dim = dims.pop()
    g = PoseGraph(dim=dim, unknown=unknown, comments=comments, source=str(p))
    vertex_line: dict[int, int] = {}
    for tag, idx in by_tag.items():
        nfields = tags[tag][1]
        if tag.startswith("VERTEX"):
            ids2, vals = _fast_block(p, lines, idx, tag, nfields, 1)
            ids = ids2[:, 0]
            if tag == "VERTEX3":
                R = _rpy_to_matrix(vals[:, 3:6])
                vals = np.concatenate([vals[:, :3], quat_xyzw_from_matrices(R)], axis=1)
            elif tag == "VERTEX_SE3:QUAT":
                _check_quaternions(vals[:, 3:], idx, p, tag)
            for r, (vid, k) in enumerate(zip(ids.tolist(), idx, strict=True)):
                if vid in vertex_line:
                    raise InputError(
                        f"duplicate vertex id {vid} (first defined at line {vertex_line[vid]})", path=p, line=k + 1
                    )
                vertex_line[vid] = k + 1
                g.poses[vid] = vals[r]
        else:
            ij, vals = _fast_block(p, lines, idx, tag, nfields, 2)
            if tag == "EDGE_SE2":
                meas, info = vals[:, :3], _symmetric_from_upper(vals[:, 3:], 3, _IU3)
            elif tag == "EDGE2":
                meas, info = vals[:, :3], _symmetric_from_upper(vals[:, 3:], 3, _TORO2)
            elif tag == "EDGE_SE3:QUAT":
                _check_quaternions(vals[:, 3:7], idx, p, tag)
                meas, info = vals[:, :7], _symmetric_from_upper(vals[:, 7:], 6, _IU6)
            else:  # EDGE3
                R = _rpy_to_matrix(vals[:, 3:6])
                meas = np.concatenate([vals[:, :3], quat_xyzw_from_matrices(R)], axis=1)
                info = _symmetric_from_upper(vals[:, 6:], 6, _IU6)
            _check_information(info, [k + 1 for k in idx], p)
            self_loop = ij[:, 0] == ij[:, 1]
            if self_loop.any():
                k = idx[int(np.argmax(self_loop))]
                raise InputError(f"edge from vertex {ij[self_loop][0, 0]} to itself", path=p, line=k + 1)
            ijl = ij.tolist()
            g.edges.extend(
                Edge(a, b, meas[r], info[r], kernel_at.get(k), k + 1)
                for r, ((a, b), k) in enumerate(zip(ijl, idx, strict=True))
            )
    g.edges.sort(key=lambda e: e.line)
    for k in fix_lines:
        toks = lines[k].split()[1:]
        if not toks:
            raise InputError("FIX expects at least one vertex id", path=p, line=k + 1)
        for t in toks:
            try:
                g.fixed.add(int(t))
            except ValueError:
                raise InputError(f"FIX id is not an integer: {t!r}", path=p, line=k + 1) from None
    validate(g, check_connected=check_connected, path=p)
    return g


def validate(g: PoseGraph, *, check_connected: bool = True, path: Path | None = None) -> None:
    """Check references and connectivity; :class:`InputError` naming the line or the components."""
    if not g.edges:
        raise InputError("pose graph has no edges", path=path)
    if g.poses:
        for e in g.edges:
            for v in (e.i, e.j):
                if v not in g.poses:
                    raise InputError(
                        f"edge refers to vertex {v}, which has no VERTEX line", path=path, line=e.line or None
                    )
    ids = g.vertex_ids()
    for f in g.fixed:
        if g.poses and f not in g.poses:
            raise InputError(f"FIX refers to vertex {f}, which has no VERTEX line", path=path)
    if check_connected:
        comps = connected_components(ids, ((e.i, e.j) for e in g.edges))
        if len(comps) > 1:

            def show(c: list[int]) -> str:
                return f"{len(c)} vertices [{', '.join(map(str, c[:5]))}{', ...' if len(c) > 5 else ''}]"

            raise InputError(
                f"pose graph is disconnected: {len(comps)} components: " + "; ".join(show(c) for c in comps[:5]),
                path=path,
            )


def read_g2o(path: str | os.PathLike[str], *, check_connected: bool = True) -> PoseGraph:
    """Read a g2o pose graph (SE2 or SE3:QUAT); see the module docstring for the format.

    Raises
    ------
    InputError
        Naming the file and line: wrong field count (truncated line), a
        non-number, NaN/inf, a non-positive-definite information matrix, a
        non-unit quaternion, a duplicate vertex id, an edge or FIX to a
        missing vertex, a disconnected graph (listing its components).
    """
    return _read(path, G2O_TAGS, check_connected)


def read_toro(path: str | os.PathLike[str], *, check_connected: bool = True) -> PoseGraph:
    """Read a TORO pose graph (VERTEX2/EDGE2, VERTEX3/EDGE3); errors as :func:`read_g2o`."""
    return _read(path, TORO_TAGS, check_connected)


def read_posegraph(path: str | os.PathLike[str], *, check_connected: bool = True) -> PoseGraph:
    """Read g2o or TORO, chosen by the tags the file contains (both sets accepted)."""
    return _read(path, {**G2O_TAGS, **TORO_TAGS}, check_connected)


# --------------------------------------------------------------------------- writing


def _fmt(row: Iterable[float]) -> str:
    return " ".join(map(repr, row))


def _atomic_write(path: str | os.PathLike[str], text: str) -> None:
    write_atomic(path, text, field="path")


def _edge_lines(g: PoseGraph, tag: str, info_of) -> list[str]:  # type: ignore[no-untyped-def]
    out = []
    for e in g.edges:
        if e.kernel is not None:
            out.append(f"{_KERNEL_PREFIX} {e.kernel[0]} {e.kernel[1]!r}")
        out.append(f"{tag} {e.i} {e.j} {_fmt(e.measurement.tolist())} {_fmt(info_of(e))}")
    return out


def write_g2o(g: PoseGraph, path: str | os.PathLike[str]) -> None:
    """Write ``g`` as g2o with every float at full precision (``repr``), atomically.

    Comments are written first, then vertices (sorted by id), ``FIX``, and
    edges in order; robust kernels as ``# calgraph:kernel`` comments.
    """
    vtag, etag, iu = ("VERTEX_SE2", "EDGE_SE2", _IU3) if g.dim == 2 else ("VERTEX_SE3:QUAT", "EDGE_SE3:QUAT", _IU6)
    lines = list(g.comments)
    lines += [f"{vtag} {v} {_fmt(g.poses[v].tolist())}" for v in sorted(g.poses)]
    if g.fixed:
        lines.append("FIX " + " ".join(map(str, sorted(g.fixed))))
    lines += _edge_lines(g, etag, lambda e: e.information[iu].tolist())
    _atomic_write(path, "\n".join(lines) + "\n")


def write_toro(g: PoseGraph, path: str | os.PathLike[str]) -> None:
    """Write ``g`` in TORO format (EDGE2 information in TORO's order; 3-D rotations as roll, pitch, yaw).

    TORO has no FIX line: fixed ids are written as a ``# FIX`` comment. A 3-D
    round trip through TORO is exact up to the quaternion <-> Euler conversion (~1e-16).
    """
    lines = list(g.comments)
    if g.dim == 2:
        lines += [f"VERTEX2 {v} {_fmt(g.poses[v].tolist())}" for v in sorted(g.poses)]
        lines += _edge_lines(g, "EDGE2", lambda e: e.information[_TORO2].tolist())
    else:

        def rpy(p: FloatArray) -> list[float]:
            return p[:3].tolist() + _matrix_to_rpy(matrices_from_quat_xyzw(p[3:])).tolist()

        lines += [f"VERTEX3 {v} {_fmt(rpy(g.poses[v]))}" for v in sorted(g.poses)]
        for e in g.edges:
            if e.kernel is not None:
                lines.append(f"{_KERNEL_PREFIX} {e.kernel[0]} {e.kernel[1]!r}")
            lines.append(f"EDGE3 {e.i} {e.j} {_fmt(rpy(e.measurement))} {_fmt(e.information[_IU6].tolist())}")
    if g.fixed:
        lines.append("# FIX " + " ".join(map(str, sorted(g.fixed))))
    _atomic_write(path, "\n".join(lines) + "\n")


# --------------------------------------------------------------------------- TUM


def read_tum(path: str | os.PathLike[str]) -> tuple[FloatArray, FloatArray]:
    """Read a TUM trajectory: ``(stamps_s (n,), poses (n, 7) x y z qx qy qz qw)``; ``#`` lines are comments."""
    p = Path(path)
    lines = _split_lines(p)
    idx = [k for k, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    if not idx:
        raise InputError("no trajectory lines", path=p)
    fields = _numeric_block(p, [f"TUM {line}" for line in lines], idx, "TUM line", 8)
    vals = _floats(p, fields, idx, "TUM line")
    _check_quaternions(vals[:, 4:], idx, p, "TUM line")
    return vals[:, 0], vals[:, 1:]


def write_tum(path: str | os.PathLike[str], stamps_s: ArrayLike, poses: ArrayLike) -> None:
    """Write a TUM trajectory (full precision, atomically); ``poses`` (n, 7) or (n, 4, 4)."""
    t = np.asarray(stamps_s, dtype=float).reshape(-1)
    P = np.asarray(poses, dtype=float)
    if P.ndim == 3:
        P = np.concatenate([P[:, :3, 3], quat_xyzw_from_matrices(P[:, :3, :3])], axis=1)
    if P.shape != (len(t), 7):
        raise InputError(f"expected poses of shape ({len(t)}, 7) or ({len(t)}, 4, 4), got {np.shape(poses)}")
    _atomic_write(path, "".join(f"{_fmt([ti, *row])}\n" for ti, row in zip(t.tolist(), P.tolist(), strict=True)))
