"""Pose-graph file formats: g2o, TORO and TUM trajectories (reading and writing).

Written here (not gtsam's ``readG2o``/``writeG2o``), because gtsam 4.3 silently
drops 2-D edges after a ``FIX`` line (after any line that is not a 2-D edge,
comments included), ignores robust kernels in 3-D, writes 6 significant digits
and loses key letters.

The in-memory model (:class:`~calgraph.estimation.posegraph.graph.PoseGraph`,
:class:`~calgraph.estimation.posegraph.graph.Edge`, poses ``T_world_i``, edges
``T_i_j`` with g2o-order information) lives in :mod:`calgraph.estimation.posegraph.graph`;
this module only reads and writes it. Lines with a tag the reader does not read are
kept in ``PoseGraph.unknown`` (reported with counts, never silently dropped).
Landmark lines (:data:`LANDMARK_TAGS`: ``VERTEX_XY``, ``EDGE_SE2_XY``,
``LANDMARK2``, ``LANDMARK``, ``BR``, ``VERTEX_TRACKXYZ``, ``EDGE_SE3_TRACKXYZ``)
are recognised and kept in ``PoseGraph.landmark_lines``; landmarks are not
modelled yet, so the solver refuses such a graph (naming the first line)
instead of returning a solution that ignores them.

Formats
-------
g2o: ``VERTEX_SE2 id x y th``, ``EDGE_SE2 i j x y th I11 I12 I13 I22 I23 I33``,
``VERTEX_SE3:QUAT id x y z qx qy qz qw``, ``EDGE_SE3:QUAT i j x y z qx qy qz qw``
followed by the 21 upper-triangular entries of the 6x6 information, row by
row, translation then rotation; ``FIX id ...``; ``#`` comments. Robust
kernels have no g2o syntax; they are written as comments
``# calgraph:kernel edge=K NAME PARAM`` after the edges (``K``: 0-based index
of the edge among the file's edge lines), so other readers still read the file
(and gtsam's 2-D reader, which stops at the first line that is not an edge,
still reads every edge). The older form ``# calgraph:kernel NAME PARAM`` on the
line before its edge is still read.

TORO (Grisetti et al., "A tree parameterization for efficiently computing
maximum likelihood maps", RSS 2007): ``VERTEX2 id x y th``,
``EDGE2 i j x y th Ixx Ixy Iyy Itt Ixt Iyt`` (note TORO's own order of the
information entries, unlike g2o's ``Ixx Ixy Ixt Iyy Iyt Itt``). Some files
write ``EDGE2`` lines in g2o's order (gtsam's ``w100_30.g2o`` and
``w20000.txt``); the order is told apart per line from the information's
definiteness: TORO's order, unless only g2o's order gives a positive-definite
matrix (``PoseGraph.edge2_g2o_order`` counts those lines). A diagonal
information is never ambiguous (read in the wrong order it has a zero on the
diagonal); when both orders are positive definite TORO's is kept.
``VERTEX3 id x y z roll pitch yaw``
(``R = Rz(yaw) Ry(pitch) Rx(roll)``), ``EDGE3 i j x y z roll pitch yaw``
followed by 21 upper-triangular information entries (none, as in
``sphere_smallnoise.graph``: the identity; gtsam 4.3 reads one edge of that
file) row by row in the order
``(x, y, z, roll, pitch, yaw)``, read as translation then rotation tangent
(the roll/pitch/yaw entries taken as the rotation tangent's: exact for
diagonal information near identity, which is what TORO files contain). The
SE-Sync benchmark's g2o copies of these files agree (``sphere2500.g2o``'s
translation information is ``sphere2500.txt``'s first three entries), and so
does the measurement noise of ``sphere2500.txt`` against its ground truth.
gtsam 4.3's ``readG2o`` reads them differently: it takes the 21 entries in its
own Pose3 tangent order (rotation first), so the first three go on rotation
and its costs on ``EDGE3`` files differ from calgraph's (tested).

Information matrices: the translation and rotation diagonal blocks must be
positive definite; the whole matrix may be indefinite (some public benchmark
files are): such a file is read, ``--weights sesync`` (which uses only the
traces of the blocks' inverses) solves it, and ``--weights file`` stops with an
:class:`InputError` naming the line and the eigenvalue.

``ODOMETRY i j x y th C11 C12 C13 C22 C23 C33`` (gtsam's ``victoria_park.txt``):
a 2-D edge with its covariance (upper triangle, g2o order), as gtsam reads it.

TUM trajectories: ``timestamp tx ty tz qx qy qz qw`` per line.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import read_bytes, write_atomic
from calgraph.estimation.geometry import matrices_from_quat_xyzw, quat_xyzw_from_matrices
from calgraph.estimation.posegraph.graph import Edge, PoseGraph, check_information, smallest_eigenvalues, validate
from calgraph.estimation.robust import KERNELS

__all__ = [
    "read_g2o",
    "write_g2o",
    "read_toro",
    "write_toro",
    "read_posegraph",
    "read_tum",
    "write_tum",
    "G2O_TAGS",
    "TORO_TAGS",
    "LANDMARK_TAGS",
]

FloatArray = NDArray[np.float64]

# tag -> (dimension, number of fields after the tag)
G2O_TAGS = {"VERTEX_SE2": (2, 4), "EDGE_SE2": (2, 11), "VERTEX_SE3:QUAT": (3, 8), "EDGE_SE3:QUAT": (3, 30)}
TORO_TAGS = {"VERTEX2": (2, 4), "EDGE2": (2, 11), "VERTEX3": (3, 7), "EDGE3": (3, 29), "ODOMETRY": (2, 11)}
#: landmark lines: recognised (kept in ``PoseGraph.landmark_lines``), not modelled yet; the solver refuses them
LANDMARK_TAGS = frozenset(
    {"VERTEX_XY", "EDGE_SE2_XY", "LANDMARK2", "LANDMARK", "BR", "VERTEX_TRACKXYZ", "EDGE_SE3_TRACKXYZ"}
)
_KERNEL_PREFIX = "# calgraph:kernel"

_IU3 = np.triu_indices(3)
_IU6 = np.triu_indices(6)
# TORO EDGE2 information order: xx xy yy tt xt yt
_TORO2 = (np.array([0, 0, 1, 2, 0, 1]), np.array([0, 1, 1, 2, 2, 2]))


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


# --------------------------------------------------------------------------- reading


def _split_lines(path: Path) -> list[str]:
    raw = read_bytes(path, max_bytes=None)  # InputError for a missing file, a directory, a bad name, ...
    try:
        text = raw.decode("utf-8", errors="strict")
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


def _check_ids(ids: NDArray[np.int64], idx: list[int], path: Path, tag: str) -> None:
    """Vertex ids (k, m) of the lines ``idx`` must be non-negative (gtsam keys are unsigned)."""
    bad = (ids < 0).any(axis=1)
    if bad.any():
        r = int(np.argmax(bad))
        raise InputError(
            f"{tag} vertex id {int(ids[r].min())} is negative; expected an integer >= 0", path=path, line=idx[r] + 1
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
    landmark_lines: list[tuple[int, str]] = []
    comments: list[str] = []
    fix_lines: list[int] = []
    kernel_at: dict[int, tuple[str, float]] = {}
    kernel_of_edge: dict[int, tuple[str, float, int]] = {}
    for k, line in enumerate(lines):
        s = line.lstrip()
        if not s:
            continue
        if s[0] == "#":
            if s.startswith(_KERNEL_PREFIX):
                parts = s[len(_KERNEL_PREFIX) :].split()
                edge_index = None
                if parts and parts[0].startswith("edge="):
                    try:
                        edge_index = int(parts[0][5:])
                    except ValueError:
                        edge_index = -1
                    if edge_index < 0:
                        raise InputError(f"kernel comment: bad edge index {parts[0]!r}", path=p, line=k + 1)
                    parts = parts[1:]
                if len(parts) != 2 or parts[0] not in KERNELS:
                    raise InputError(
                        f"kernel comment expects '[edge=K] NAME PARAM' with NAME in {KERNELS}", path=p, line=k + 1
                    )
                try:
                    kern = (parts[0], float(parts[1]))
                except ValueError:
                    raise InputError(f"kernel parameter is not a number: {parts[1]!r}", path=p, line=k + 1) from None
                if edge_index is None:
                    kernel_at[k + 1] = kern
                else:
                    kernel_of_edge[edge_index] = (*kern, k + 1)
            else:
                comments.append(line)
            continue
        tag = s.split(None, 1)[0]
        if tag in tags:
            by_tag.setdefault(tag, []).append(k)
        elif tag == "FIX":
            fix_lines.append(k)
        elif tag in LANDMARK_TAGS:
            landmark_lines.append((k + 1, tag))
        else:
            unknown.append((k + 1, tag))
    dims = {tags[t][0] for t in by_tag}
    if not dims:
        raise InputError(f"no pose-graph lines found (expected tags {sorted(tags)})", path=p)
    if len(dims) > 1:
        raise InputError("file mixes 2-D and 3-D tags", path=p)
    dim = dims.pop()
    g = PoseGraph(dim=dim, unknown=unknown, comments=comments, source=str(p), landmark_lines=landmark_lines)
    vertex_line: dict[int, int] = {}
    identity6 = " " + " ".join(map(str, np.eye(6)[_IU6].astype(int).tolist()))
    for k in by_tag.get("EDGE3", []):  # EDGE3 without information (sphere_smallnoise.graph): the identity
        if len(lines[k].split()) == 9:
            lines[k] = lines[k].rstrip() + identity6
    for tag, idx in by_tag.items():
        nfields = tags[tag][1]
        if tag.startswith("VERTEX"):
            ids2, vals = _fast_block(p, lines, idx, tag, nfields, 1)
            _check_ids(ids2, idx, p, tag)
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
            _check_ids(ij, idx, p, tag)
            if tag == "EDGE_SE2":
                meas, info = vals[:, :3], _symmetric_from_upper(vals[:, 3:], 3, _IU3)
            elif tag == "EDGE2":
                # per line: TORO's order, unless only g2o's order makes the information positive definite
                toro = _symmetric_from_upper(vals[:, 3:], 3, _TORO2)
                g2o = _symmetric_from_upper(vals[:, 3:], 3, _IU3)
                use_g2o = ~smallest_eigenvalues(toro)[1] & smallest_eigenvalues(g2o)[1]
                meas, info = vals[:, :3], np.where(use_g2o[:, None, None], g2o, toro)
                g.edge2_g2o_order += int(use_g2o.sum())
            elif tag == "ODOMETRY":  # victoria_park.txt: the covariance, upper triangle in g2o order (as gtsam)
                cov = _symmetric_from_upper(vals[:, 3:], 3, _IU3)
                if not smallest_eigenvalues(cov)[1].all():
                    k = idx[int(np.argmin(smallest_eigenvalues(cov)[1]))]
                    raise InputError("ODOMETRY covariance is not positive definite", path=p, line=k + 1)
                meas, info = vals[:, :3], np.linalg.inv(cov).astype(np.float64)
            elif tag == "EDGE_SE3:QUAT":
                _check_quaternions(vals[:, 3:7], idx, p, tag)
                meas, info = vals[:, :7], _symmetric_from_upper(vals[:, 7:], 6, _IU6)
            else:  # EDGE3
                R = _rpy_to_matrix(vals[:, 3:6])
                meas = np.concatenate([vals[:, :3], quat_xyzw_from_matrices(R)], axis=1)
                info = _symmetric_from_upper(vals[:, 6:], 6, _IU6)
            check_information(info, [k + 1 for k in idx], p, blocks_only=True)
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
    for r, (name, param, ln) in kernel_of_edge.items():
        if r >= len(g.edges):
            raise InputError(f"kernel comment names edge {r}, but the file has {len(g.edges)} edges", path=p, line=ln)
        e = g.edges[r]
        g.edges[r] = Edge(e.i, e.j, e.measurement, e.information, (name, param), e.line)
    for k in fix_lines:
        toks = lines[k].split()[1:]
        if not toks:
            raise InputError("FIX expects at least one vertex id", path=p, line=k + 1)
        for t in toks:
            try:
                vid = int(t)
            except ValueError:
                raise InputError(f"FIX id is not an integer: {t!r}", path=p, line=k + 1) from None
            if vid < 0:
                raise InputError(f"FIX id {vid} is negative; expected an integer >= 0", path=p, line=k + 1)
            g.fixed.add(vid)
    validate(g, check_connected=check_connected, path=p)
    return g


def read_g2o(path: str | os.PathLike[str], *, check_connected: bool = True) -> PoseGraph:
    """Read a g2o pose graph (SE2 or SE3:QUAT); see the module docstring for the format.

    Raises
    ------
    InputError
        Naming the file and line: wrong field count (truncated line), a
        non-number, NaN/inf, an information matrix whose translation or
        rotation block is not positive definite, a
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


def _kernel_trailer(g: PoseGraph) -> list[str]:
    """``# calgraph:kernel edge=K NAME PARAM`` for every edge with a kernel (written after the edges)."""
    return [f"{_KERNEL_PREFIX} edge={k} {e.kernel[0]} {e.kernel[1]!r}" for k, e in enumerate(g.edges) if e.kernel]


def write_g2o(g: PoseGraph, path: str | os.PathLike[str]) -> None:
    """Write ``g`` as g2o with every float at full precision (``repr``), atomically.

    Vertices (sorted by id) first, then the edges in order, then ``FIX``,
    the comments and the robust kernels (``# calgraph:kernel edge=K ...``):
    gtsam 4.3's ``readG2o`` stops reading 2-D edges at the first line that
    is not one (a ``FIX`` or a comment), so a file written here loads in
    gtsam with every edge.
    """
    vtag, etag, iu = ("VERTEX_SE2", "EDGE_SE2", _IU3) if g.dim == 2 else ("VERTEX_SE3:QUAT", "EDGE_SE3:QUAT", _IU6)
    lines = [f"{vtag} {v} {_fmt(g.poses[v].tolist())}" for v in sorted(g.poses)]
    lines += [f"{etag} {e.i} {e.j} {_fmt(e.measurement.tolist())} {_fmt(e.information[iu].tolist())}" for e in g.edges]
    if g.fixed:
        lines.append("FIX " + " ".join(map(str, sorted(g.fixed))))
    lines += list(g.comments) + _kernel_trailer(g)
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
