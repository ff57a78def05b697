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
Files are read as a stream, line by line, parsed in blocks of lines per tag: memory
is bounded by the parsed graph, not the file's text.

Landmarks and priors (:data:`LANDMARK_TAGS`, every reader): ``VERTEX_XY id x y``,
``VERTEX_TRACKXYZ id x y z`` (landmark positions, world frame);
``EDGE_SE2_XY i l x y I11 I12 I22`` and ``LANDMARK2 i l x y I11 I12 I22`` (landmark
``l`` at ``(x, y)`` in pose ``i``'s frame, information), ``LANDMARK i l x y C11 C12 C22``
(the same with a covariance, gtsam's ``victoria_park.txt``), ``BR i l bearing range
sigma_bearing sigma_range``, ``EDGE_SE3_TRACKXYZ i l offset x y z I11 I12 I13 I22 I23 I33``
(in the frame of the sensor ``PARAMS_SE3OFFSET offset x y z qx qy qz qw`` on pose ``i``),
``EDGE_SE3_PRIOR i offset x y z qx qy qz qw I(21)`` and ``EDGE_PRIOR_SE2 i x y theta I(6)``
(pose priors). Observation lines keep their fields as read and are written back with
their own tag (exact round trip).

Multi-hypothesis ``EDGE2 i 1 j 0 n x1 y1 th1 ... xn yn thn`` (gtsam's
``T1_city10000_04.txt``, read by its City10000 examples): the first hypothesis is read,
with those examples' pose noise (sigmas 1/30 m, 1/30 m, 1/100 rad; the file has no
information), and ``PoseGraph.hypotheses_dropped`` counts the others.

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
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import iter_lines, read_bytes, write_atomic
from calgraph.estimation.geometry import matrices_from_quat_xyzw, quat_xyzw_from_matrices
from calgraph.estimation.posegraph.graph import (
    OBSERVATION_TAGS,
    EdgeArrays,
    EdgeList,
    Observation,
    PoseGraph,
    PoseMap,
    Prior,
    check_information,
    landmark_key,
    smallest_eigenvalues,
    validate,
)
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
#: landmark, sensor-offset and prior tags (read by every reader): tag -> (dimension, fields after the tag, ids)
_EXTRA_TAGS: dict[str, tuple[int, int, int]] = {
    "VERTEX_XY": (2, 3, 1),
    "VERTEX_TRACKXYZ": (3, 4, 1),
    "PARAMS_SE3OFFSET": (0, 8, 1),  # any dimension (unread, reported, in a 2-D file)
    "EDGE_SE3_PRIOR": (3, 30, 2),  # id offset x y z qx qy qz qw I(21)
    "EDGE_PRIOR_SE2": (2, 10, 1),  # id x y theta I(6)
    **{
        t: (d, n + (3 if t == "EDGE_SE3_TRACKXYZ" else 2), 3 if t == "EDGE_SE3_TRACKXYZ" else 2)
        for t, (d, _, n) in OBSERVATION_TAGS.items()
    },
}
#: landmark and prior tags
LANDMARK_TAGS = frozenset(_EXTRA_TAGS)
#: lines parsed per block while streaming a file
_CHUNK = 1 << 15
#: information of gtsam's City10000 examples' pose noise (sigmas 1/30 m, 1/30 m, 1/100 rad); that file has none
_CITY_INFORMATION = np.diag([900.0, 900.0, 10000.0])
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


def _numeric_block(path: Path, texts: list[str], lines: list[int], tag: str, nfields: int) -> NDArray[np.str_]:
    """Fields (k, nfields) as strings of ``texts`` (the lines after their tag, at 1-based ``lines``); InputError
    on a bad count."""
    toks = [t.split() for t in texts]
    for ln, t in zip(lines, toks, strict=True):
        if len(t) != nfields:
            raise InputError(
                f"{tag} expects {nfields} fields after the tag, found {len(t)}"
                + (" (truncated line?)" if len(t) < nfields else ""),
                path=path,
                line=ln,
            )
    return np.array(toks, dtype=str).reshape(len(texts), nfields)


def _fast_block(
    path: Path, texts: list[str], lines: list[int], tag: str, nfields: int, nids: int
) -> tuple[NDArray[np.int64], FloatArray]:
    """Parse ``texts`` (lines after their ``tag``) as a block: ``(ids (k, nids), values (k, nfields - nids))``.

    Vectorised (one ``np.fromstring`` over the block); any irregularity falls
    back to the field-by-field path, which names the offending line.
    """
    k = len(texts)
    for t in texts:
        if len(t.split()) != nfields:
            break
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                flat = np.fromstring(" ".join(texts), dtype=float, sep=" ")  # noqa: NPY201
            except (DeprecationWarning, ValueError):
                flat = np.empty(0)
        if flat.size == k * nfields:
            arr = flat.reshape(k, nfields)
            idv = arr[:, :nids]
            vals = arr[:, nids:]
            if np.all(np.isfinite(vals)) and np.all(np.abs(idv) < 2.0**52) and np.all(idv == np.round(idv)):
                return idv.astype(np.int64), np.ascontiguousarray(vals)
    fields = _numeric_block(path, texts, lines, tag, nfields)
    return _ints(path, fields[:, :nids], lines, tag), _floats(path, fields[:, nids:], lines, tag, nids)


def _floats(path: Path, fields: NDArray[np.str_], lines: list[int], tag: str, first: int = 0) -> FloatArray:
    """Float values of string fields; ``first``: how many fields precede them on the line (after the tag)."""
    try:
        vals = fields.astype(float)
    except ValueError:
        for r, ln in enumerate(lines):
            for c, s in enumerate(fields[r]):
                try:
                    float(s)
                except ValueError:
                    raise InputError(
                        f"{tag} field {first + c + 2} is not a number: {s!r}", path=path, line=ln
                    ) from None
        raise
    bad = ~np.isfinite(vals)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InputError(f"{tag} field {first + c + 2} is not finite: {fields[r, c]!r}", path=path, line=lines[r])
    return vals


def _ints(path: Path, fields: NDArray[np.str_], lines: list[int], tag: str) -> NDArray[np.int64]:
    try:
        return np.array([[int(s) for s in row] for row in fields.tolist()], dtype=np.int64).reshape(fields.shape)
    except (ValueError, OverflowError):
        for r, ln in enumerate(lines):
            for c, s in enumerate(fields[r]):
                try:
                    int(s)
                except ValueError:
                    raise InputError(f"{tag} id field {c + 2} is not an integer: {s!r}", path=path, line=ln) from None
                if not -(2**63) <= int(s) < 2**63:
                    raise InputError(
                        f"{tag} id field {c + 2} does not fit in 64 bits: {s}", path=path, line=ln
                    ) from None
        raise


def _check_ids(ids: NDArray[np.int64], lines: NDArray[np.int64], path: Path, tag: str) -> None:
    """Ids (k, m) of the lines ``lines`` must be non-negative (gtsam keys are unsigned)."""
    bad = (ids < 0).any(axis=1)
    if bad.any():
        r = int(np.argmax(bad))
        raise InputError(
            f"{tag} vertex id {int(ids[r].min())} is negative; expected an integer >= 0", path=path, line=int(lines[r])
        )


def _check_quaternions(q: FloatArray, lines: Sequence[int], path: Path, tag: str) -> None:
    n = np.linalg.norm(q, axis=1)
    bad = np.abs(n - 1.0) > 1e-3
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(f"{tag} quaternion has norm {n[k]:.6g}, expected 1", path=path, line=int(lines[k]))


def _symmetric_from_upper(vals: FloatArray, n: int, order: tuple[NDArray[np.intp], NDArray[np.intp]]) -> FloatArray:
    info = np.zeros((len(vals), n, n))
    r, c = order
    info[:, r, c] = vals
    info[:, c, r] = vals
    return info


def _check_positive(mats: FloatArray, lines: NDArray[np.int64], path: Path, tag: str, what: str) -> None:
    """Every (k, n, n) matrix must be positive definite; InputError naming the line and the eigenvalue."""
    eig, pd = smallest_eigenvalues(mats)
    if not pd.all():
        r = int(np.argmin(pd))
        raise InputError(
            f"{tag} {what} is not positive definite (smallest eigenvalue {eig[r]:.3g})", path=path, line=int(lines[r])
        )


def _kernel_comment(s: str, p: Path, ln: int) -> tuple[int | None, tuple[str, float]]:
    """``(edge index or None, (name, parameter))`` of a ``# calgraph:kernel [edge=K] NAME PARAM`` comment."""
    parts = s[len(_KERNEL_PREFIX) :].split()
    edge_index = None
    if parts and parts[0].startswith("edge="):
        try:
            edge_index = int(parts[0][5:])
        except ValueError:
            edge_index = -1
        if edge_index < 0:
            raise InputError(f"kernel comment: bad edge index {parts[0]!r}", path=p, line=ln)
        parts = parts[1:]
    if len(parts) != 2 or parts[0] not in KERNELS:
        raise InputError(f"kernel comment expects '[edge=K] NAME PARAM' with NAME in {KERNELS}", path=p, line=ln)
    try:
        return edge_index, (parts[0], float(parts[1]))
    except ValueError:
        raise InputError(f"kernel parameter is not a number: {parts[1]!r}", path=p, line=ln) from None


def _city_edge2(path: Path, texts: list[str], lines: list[int]) -> tuple[NDArray[np.int64], FloatArray, int]:
    """Multi-hypothesis ``EDGE2 i 1 j 0 n x1 y1 th1 [x2 y2 th2 ...]`` lines (gtsam's ``T1_city10000_04.txt``).

    Returns ``(ij (k, 2), first hypothesis (k, 3), alternatives dropped)``.
    """
    ij = np.zeros((len(texts), 2), dtype=np.int64)
    meas = np.zeros((len(texts), 3))
    dropped = 0
    for r, (t, ln) in enumerate(zip(texts, lines, strict=True)):
        f = t.split()
        try:
            n = int(f[4])
            ok = f[1] == "1" and f[3] == "0" and n >= 1 and len(f) == 5 + 3 * n
        except (IndexError, ValueError):
            ok = False
        if not ok:
            raise InputError(
                "EDGE2 in the multi-hypothesis layout of the file (i 1 j 0 n, then n times x y theta) expected, "
                f"found {len(f)} fields",
                path=path,
                line=ln,
            )
        ids = _ints(path, np.array([[f[0], f[2]]]), [ln], "EDGE2")
        ij[r] = ids[0]
        meas[r] = _floats(path, np.array([f[5:8]]), [ln], "EDGE2", 5)[0]
        _floats(path, np.array([f[5:]]), [ln], "EDGE2", 5)
        dropped += n - 1
    return ij, meas, dropped


class _Buckets:
    """Lines after their tag, per tag, parsed in chunks of ``_CHUNK`` lines (bounded memory)."""

    def __init__(self, path: Path, layouts: dict[str, tuple[int, int]]) -> None:
        self.path = path
        self.layouts = layouts  # tag -> (fields after the tag, of which ids)
        self.texts: dict[str, list[str]] = {}
        self.lines: dict[str, list[int]] = {}
        self.parsed: dict[str, list[tuple[NDArray[np.int64], FloatArray, NDArray[np.int64]]]] = {}

    def add(self, tag: str, text: str, line: int) -> None:
        t = self.texts.get(tag)
        if t is None:
            t = self.texts[tag] = []
            self.lines[tag] = []
        t.append(text)
        self.lines[tag].append(line)
        if len(t) >= _CHUNK:
            self.flush(tag)

    def flush(self, tag: str) -> None:
        texts, lines = self.texts.get(tag), self.lines.get(tag)
        if not texts or lines is None:
            return
        nfields, nids = self.layouts[tag]
        ids, vals = _fast_block(self.path, texts, lines, tag, nfields, nids)
        self.parsed.setdefault(tag, []).append((ids, vals, np.asarray(lines, dtype=np.int64)))
        self.texts[tag], self.lines[tag] = [], []

    def tags(self) -> list[str]:
        """The tags read, in the order of their first line."""
        return list(self.texts)

    def chunks(self, tag: str) -> Iterable[tuple[NDArray[np.int64], FloatArray, NDArray[np.int64]]]:
        """The parsed blocks of ``tag`` one at a time, each dropped once consumed (bounded memory)."""
        self.flush(tag)
        blocks = self.parsed.pop(tag, [])
        blocks.reverse()
        while blocks:
            yield blocks.pop()

    def take(self, tag: str) -> tuple[NDArray[np.int64], FloatArray, NDArray[np.int64]]:
        """All lines of ``tag``: ``(ids (k, nids), values (k, n), line numbers (k,))``."""
        self.flush(tag)
        chunks = self.parsed.pop(tag, [])
        nfields, nids = self.layouts[tag]
        if not chunks:
            return np.zeros((0, nids), np.int64), np.zeros((0, nfields - nids)), np.zeros(0, np.int64)
        if len(chunks) == 1:
            return chunks[0]
        return (
            np.concatenate([c[0] for c in chunks]),
            np.concatenate([c[1] for c in chunks]),
            np.concatenate([c[2] for c in chunks]),
        )


def _read(path: str | os.PathLike[str], tags: dict[str, tuple[int, int]], check_connected: bool) -> PoseGraph:
    p = Path(path)
    layouts = {t: (n, 1 if t.startswith("VERTEX") else 2) for t, (_, n) in tags.items()}
    layouts.update({t: (n, nids) for t, (_, n, nids) in _EXTRA_TAGS.items()})
    buckets = _Buckets(p, layouts)
    unknown: list[tuple[int, str]] = []
    comments: list[str] = []
    fix_lines: list[tuple[int, str]] = []
    kernel_at: dict[int, tuple[str, float]] = {}
    kernel_of_edge: dict[int, tuple[str, float, int]] = {}
    city: tuple[list[str], list[int]] = ([], [])  # multi-hypothesis EDGE2 lines
    city_like: tuple[list[str], list[int]] = ([], [])  # 11-field EDGE2 lines that fit both layouts
    dims: dict[int, tuple[str, int]] = {}  # dimension -> (first tag, line) that implies it
    identity6 = " " + " ".join(map(str, np.eye(6)[_IU6].astype(int).tolist()))
    for ln, _, text in iter_lines(p):
        line = text or ""  # None only for a torn tail with keep_torn_tail=False
        s = line.strip()
        if not s:
            continue
        if s[0] == "#":
            if s.startswith(_KERNEL_PREFIX):
                edge_index, kern = _kernel_comment(s, p, ln)
                if edge_index is None:
                    kernel_at[ln + 1] = kern  # the older form: the kernel of the edge on the next line
                else:
                    kernel_of_edge[edge_index] = (*kern, ln)
            else:
                comments.append(line.rstrip("\r\n"))
            continue
        parts = s.split(None, 1)
        tag = parts[0]
        rest = parts[1] if len(parts) > 1 else ""
        layout = tags.get(tag) or _EXTRA_TAGS.get(tag)
        if layout is not None:
            if layout[0] and layout[0] not in dims:
                dims[layout[0]] = (tag, ln)
            if tag == "EDGE3" and len(rest.split()) == 8:  # no information (sphere_smallnoise.graph): the identity
                rest += identity6
            elif tag == "EDGE2":
                f = rest.split()
                if len(f) == 8:
                    city[0].append(rest)
                    city[1].append(ln)
                    continue
                if len(f) == 11 and f[1] == "1" and f[3] == "0" and f[4] == "2":
                    city_like[0].append(rest)
                    city_like[1].append(ln)
                    continue
            buckets.add(tag, rest, ln)
        elif tag == "FIX":
            fix_lines.append((ln, rest))
        else:
            unknown.append((ln, tag))
    if city_like[0]:
        if city[0]:  # the file is in the multi-hypothesis layout: these lines are two-hypothesis edges
            city[0].extend(city_like[0])
            city[1].extend(city_like[1])
        else:
            for text, ln in zip(*city_like, strict=True):
                buckets.add("EDGE2", text, ln)
    if not dims:
        known = sorted(set(tags) | set(_EXTRA_TAGS))
        raise InputError(f"no pose-graph lines found (expected tags {known})", path=p)
    if len(dims) > 1:
        (t2, l2), (t3, l3) = dims[2], dims[3]
        raise InputError(f"file mixes 2-D and 3-D tags ({t2} at line {l2}, {t3} at line {l3})", path=p)
    dim = next(iter(dims))
    g = PoseGraph(dim=dim, unknown=unknown, comments=comments, source=str(p))
    present = buckets.tags()
    vblocks: list[tuple[NDArray[np.int64], FloatArray, NDArray[np.int64]]] = []
    for tag in (t for t in present if t in tags and t.startswith("VERTEX")):
        ids2, vals, lines = buckets.take(tag)
        _check_ids(ids2, lines, p, tag)
        if tag == "VERTEX3":
            R = _rpy_to_matrix(vals[:, 3:6])
            vals = np.concatenate([vals[:, :3], quat_xyzw_from_matrices(R)], axis=1)
        elif tag == "VERTEX_SE3:QUAT":
            _check_quaternions(vals[:, 3:], lines.tolist(), p, tag)
        vblocks.append((ids2[:, 0], np.ascontiguousarray(vals, dtype=np.float64), lines))
    if vblocks:
        vids, vvals, vlines = (np.concatenate([blk[k] for blk in vblocks]) for k in range(3))
        _check_unique_vertices(vids, vlines, p)
        g.poses = PoseMap.from_arrays(vids, vvals)
    del vblocks
    edges = _EdgeColumns(dim)
    sources = 0
    for tag in (t for t in present if t in tags and not t.startswith("VERTEX")):
        sources += 1
        for ij, vals, lines in buckets.chunks(tag):  # one block of lines at a time: bounded temporaries
            _check_ids(ij, lines, p, tag)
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
                _check_positive(cov, lines, p, tag, "covariance")
                meas, info = vals[:, :3], np.linalg.inv(cov).astype(np.float64)
            elif tag == "EDGE_SE3:QUAT":
                _check_quaternions(vals[:, 3:7], lines.tolist(), p, tag)
                meas, info = vals[:, :7], _symmetric_from_upper(vals[:, 7:], 6, _IU6)
            else:  # EDGE3
                R = _rpy_to_matrix(vals[:, 3:6])
                meas = np.concatenate([vals[:, :3], quat_xyzw_from_matrices(R)], axis=1)
                info = _symmetric_from_upper(vals[:, 6:], 6, _IU6)
            edges.add(ij, np.ascontiguousarray(meas), info, lines, p)
    if city[0]:
        ij, meas, dropped = _city_edge2(p, *city)
        lines = np.asarray(city[1], dtype=np.int64)
        _check_ids(ij, lines, p, "EDGE2")
        edges.add(ij, meas, np.broadcast_to(_CITY_INFORMATION, (len(ij), 3, 3)), lines, p)
        g.hypotheses_dropped = dropped
        sources += 1
    cols = edges.finish(sorted_by_line=sources > 1)  # several edge tags: back to file order
    for ln, kern in kernel_at.items():  # the older form: the kernel of the edge on the line after it
        r = int(np.searchsorted(cols.line, ln))
        if r < len(cols) and cols.line[r] == ln:
            cols.kernels[r] = kern
    for r, (name, param, ln) in kernel_of_edge.items():
        if r >= len(cols):
            raise InputError(f"kernel comment names edge {r}, but the file has {len(cols)} edges", path=p, line=ln)
        cols.kernels[r] = (name, param)
    g.edges = EdgeList.from_arrays(cols)
    _read_landmarks(g, buckets, present, p)
    for ln, rest in fix_lines:
        toks = rest.split()
        if not toks:
            raise InputError("FIX expects at least one vertex id", path=p, line=ln)
        for t in toks:
            try:
                vid = int(t)
            except ValueError:
                raise InputError(f"FIX id is not an integer: {t!r}", path=p, line=ln) from None
            if vid < 0:
                raise InputError(f"FIX id {vid} is negative; expected an integer >= 0", path=p, line=ln)
            g.fixed.add(vid)
    validate(g, check_connected=check_connected, path=p)
    return g


def _check_unique_vertices(ids: NDArray[np.int64], lines: NDArray[np.int64], p: Path) -> None:
    """:class:`InputError` at the first line (in reading order) whose vertex id was defined before."""
    order = np.argsort(ids, kind="stable")
    sid = ids[order]
    rep = np.flatnonzero(sid[1:] == sid[:-1]) + 1
    if rep.size:
        k = int(order[rep].min())  # the first repeat
        first = int(order[np.searchsorted(sid, ids[k])])  # stable: the earliest definition
        raise InputError(
            f"duplicate vertex id {int(ids[k])} (first defined at line {int(lines[first])})", path=p, line=int(lines[k])
        )


class _EdgeColumns:
    """The edge blocks of a file, checked and kept as arrays, joined into :class:`EdgeArrays` at the end."""

    def __init__(self, dim: int) -> None:
        self.dim = dim
        self.blocks: list[tuple[NDArray[np.int64], FloatArray, FloatArray, NDArray[np.intp], NDArray[np.int64]]] = []

    def add(self, ij: NDArray[np.int64], meas: FloatArray, info: FloatArray, lines: NDArray[np.int64], p: Path) -> None:
        """Check one block of edges (information, self loops) and keep it."""
        ln_list = lines.tolist()
        check_information(info, ln_list, p, blocks_only=True)
        self_loop = ij[:, 0] == ij[:, 1]
        if self_loop.any():
            r = int(np.argmax(self_loop))
            raise InputError(f"edge from vertex {ij[r, 0]} to itself", path=p, line=ln_list[r])
        table, index = _distinct_rows(info)
        self.blocks.append((np.ascontiguousarray(ij), meas, table, index, lines))

    def finish(self, *, sorted_by_line: bool) -> EdgeArrays:
        """Every block as one :class:`EdgeArrays` (in file order if ``sorted_by_line``); identical
        information matrices (bit for bit) shared by all their edges, read-only."""
        if not self.blocks:
            return EdgeArrays.of_edges([], self.dim)
        offsets = np.cumsum([0] + [len(b[2]) for b in self.blocks])
        ij = np.concatenate([b[0] for b in self.blocks])
        meas = np.concatenate([b[1] for b in self.blocks])
        table = np.concatenate([b[2] for b in self.blocks])
        index = np.concatenate([b[3] + off for b, off in zip(self.blocks, offsets[:-1].tolist(), strict=True)])
        lines = np.concatenate([b[4] for b in self.blocks])
        several = len(self.blocks) > 1
        self.blocks = []
        if several and len(table) > 1:  # the same matrix in several blocks: one copy
            u, inv = _unique_bitwise(table)
            if len(u) < len(table):
                table, index = u, inv[index]
        if len(table) < len(index):
            table.flags.writeable = False  # shared: a write to one edge's matrix must not change the others'
        if sorted_by_line:
            order = np.argsort(lines, kind="stable")
            ij, meas, index, lines = ij[order], meas[order], index[order], lines[order]
        return EdgeArrays(
            np.ascontiguousarray(ij[:, 0]),
            np.ascontiguousarray(ij[:, 1]),
            np.ascontiguousarray(meas, dtype=np.float64),
            table,
            index.astype(np.intp, copy=False),
            lines,
            {},
        )


def _unique_bitwise(mats: FloatArray) -> tuple[FloatArray, NDArray[np.intp]]:
    """``(distinct matrices, index of each input in them)``, matrices compared bit for bit (so -0.0 and
    0.0 stay apart and a round trip writes what was read)."""
    k = len(mats)
    bits = np.ascontiguousarray(mats).reshape(k, -1).view(np.uint64)
    _, first, inverse = np.unique(bits, axis=0, return_index=True, return_inverse=True)
    return np.ascontiguousarray(mats[first]), inverse.reshape(-1).astype(np.intp)


def _distinct_rows(info: FloatArray) -> tuple[FloatArray, NDArray[np.intp]]:
    """A block's (k, n, n) information matrices as ``(table (u, n, n), index (k,))``.

    Most files give every edge one of a few information matrices (intel, kitti_00, sphere2500: one):
    a table of the distinct ones and an index per edge saves a matrix per edge.
    """
    k = len(info)
    if k >= 64:
        u, inv = _unique_bitwise(info)
        if len(u) <= k // 4:
            return u, inv
    return np.array(info, dtype=np.float64), np.arange(k, dtype=np.intp)


def _read_landmarks(g: PoseGraph, buckets: _Buckets, present: list[str], p: Path) -> None:
    """Landmark vertices, observations, sensor offsets and pose priors of the file into ``g``."""
    if "PARAMS_SE3OFFSET" in present and g.dim == 2:  # sensor offsets of 3-D observations: not read in 2-D
        g.unknown = sorted(
            g.unknown + [(ln, "PARAMS_SE3OFFSET") for ln in buckets.take("PARAMS_SE3OFFSET")[2].tolist()]
        )
    elif "PARAMS_SE3OFFSET" in present:
        ids, vals, lines = buckets.take("PARAMS_SE3OFFSET")
        _check_ids(ids, lines, p, "PARAMS_SE3OFFSET")
        _check_quaternions(vals[:, 3:], lines.tolist(), p, "PARAMS_SE3OFFSET")
        for r, oid in enumerate(ids[:, 0].tolist()):
            if oid in g.offsets:
                raise InputError(f"duplicate PARAMS_SE3OFFSET id {oid}", path=p, line=int(lines[r]))
            g.offsets[oid] = vals[r]
    for tag in ("VERTEX_XY", "VERTEX_TRACKXYZ"):
        if tag not in present:
            continue
        ids, vals, lines = buckets.take(tag)
        _check_ids(ids, lines, p, tag)
        for r, lid in enumerate(ids[:, 0].tolist()):
            if lid in g.landmarks:
                raise InputError(f"duplicate landmark id {lid}", path=p, line=int(lines[r]))
            g.landmarks[lid] = vals[r]
    obs: list[Observation] = []
    for tag, (_, kind, _n) in OBSERVATION_TAGS.items():
        if tag not in present:
            continue
        ids, vals, lines = buckets.take(tag)
        _check_ids(ids, lines, p, tag)
        if kind == "bearing_range":
            bad = ~((vals[:, 1] > 0) & (vals[:, 2] > 0) & (vals[:, 3] > 0))
            if bad.any():
                r = int(np.argmax(bad))
                raise InputError(f"{tag} range and sigmas must be > 0", path=p, line=int(lines[r]))
        else:
            d = 3 if tag == "EDGE_SE3_TRACKXYZ" else 2
            m = _symmetric_from_upper(vals[:, d:], d, np.triu_indices(d))
            _check_positive(m, lines, p, tag, "covariance" if tag == "LANDMARK" else "information")
        offset = ids[:, 2].tolist() if ids.shape[1] == 3 else [None] * len(ids)
        obs += [
            Observation(tag, a, b, vals[r], ln, off)
            for r, ((a, b), ln, off) in enumerate(zip(ids[:, :2].tolist(), lines.tolist(), offset, strict=True))
        ]
    obs.sort(key=lambda o: o.line)
    g.observations = obs
    priors: list[Prior] = []
    for tag in ("EDGE_SE3_PRIOR", "EDGE_PRIOR_SE2"):
        if tag not in present:
            continue
        ids, vals, lines = buckets.take(tag)
        _check_ids(ids, lines, p, tag)
        if tag == "EDGE_SE3_PRIOR":
            _check_quaternions(vals[:, 3:7], lines.tolist(), p, tag)
            meas, info = vals[:, :7], _symmetric_from_upper(vals[:, 7:], 6, _IU6)
        else:
            meas, info = vals[:, :3], _symmetric_from_upper(vals[:, 3:], 3, _IU3)
        check_information(info, lines.tolist(), p)
        offset = ids[:, 1].tolist() if ids.shape[1] == 2 else [None] * len(ids)
        priors += [
            Prior(tag, a, meas[r], info[r], ln, off)
            for r, (a, ln, off) in enumerate(zip(ids[:, 0].tolist(), lines.tolist(), offset, strict=True))
        ]
    priors.sort(key=lambda q: q.line)
    g.priors = priors
    lids = g.landmark_ids()
    keys = np.array([landmark_key(v) for v in lids], dtype=np.int64)
    clash = [v for v, hit in zip(lids, np.isin(keys, g.vertex_id_array()).tolist(), strict=True) if hit] if lids else []
    if clash:
        raise InputError(f"landmark {clash[0]} has the same gtsam key as a pose (L({clash[0]}))", path=p)


def read_g2o(path: str | os.PathLike[str], *, check_connected: bool = True) -> PoseGraph:
    """Read a g2o pose graph (SE2 or SE3:QUAT, landmarks and priors); see the module docstring for the format.

    The file is read as a stream (memory bounded by the parsed graph, not the file's text).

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
    """Read a TORO pose graph (VERTEX2/EDGE2, VERTEX3/EDGE3, landmarks); errors as :func:`read_g2o`."""
    return _read(path, TORO_TAGS, check_connected)


def read_posegraph(path: str | os.PathLike[str], *, check_connected: bool = True) -> PoseGraph:
    """Read g2o or TORO, chosen by the tags the file contains (both sets accepted)."""
    return _read(path, {**G2O_TAGS, **TORO_TAGS}, check_connected)


# --------------------------------------------------------------------------- writing


def _fmt(row: Iterable[float]) -> str:
    return " ".join(map(repr, row))


def _atomic_write(path: str | os.PathLike[str], text: str) -> None:
    write_atomic(path, text, field="path")


def _kernel_trailer(E: EdgeArrays) -> list[str]:
    """``# calgraph:kernel edge=K NAME PARAM`` for every edge with a kernel (written after the edges)."""
    return [f"{_KERNEL_PREFIX} edge={k} {name} {param!r}" for k, (name, param) in sorted(E.kernels.items())]


def _vertex_rows(g: PoseGraph) -> tuple[list[int], FloatArray]:
    """``(ids sorted, poses in that order)`` from the graph's columns (no per-pose objects)."""
    ids, P = g.pose_arrays()
    order = np.argsort(ids, kind="stable")
    return ids[order].tolist(), P[order]


def _edge_rows(E: EdgeArrays, order: tuple[NDArray[np.intp], NDArray[np.intp]]) -> list[list[float]]:
    """The information entries of every edge in ``order`` (upper triangle or TORO's), as lists of floats."""
    per_matrix = E.information[:, order[0], order[1]].tolist()
    return [per_matrix[x] for x in E.information_index.tolist()]


def _landmark_lines(g: PoseGraph) -> tuple[list[str], list[str]]:
    """``(vertex lines, measurement lines)`` of the landmarks, sensor offsets, observations and priors.

    Observations are written with their own tag and fields as read (an exact round trip); landmark
    positions as ``VERTEX_XY`` / ``VERTEX_TRACKXYZ`` (gtsam's writeG2o tags).
    """
    vtag = "VERTEX_XY" if g.dim == 2 else "VERTEX_TRACKXYZ"
    offsets = dict(g.offsets)
    free = max(offsets, default=-1) + 1
    if any(pr.offset is None and pr.tag == "EDGE_SE3_PRIOR" for pr in g.priors):
        offsets[free] = np.array([0, 0, 0, 0, 0, 0, 1.0])
    head = [f"{vtag} {k} {_fmt(np.asarray(g.landmarks[k]).tolist())}" for k in sorted(g.landmarks)]
    head += [f"PARAMS_SE3OFFSET {k} {_fmt(offsets[k].tolist())}" for k in sorted(offsets)]
    body = []
    for o in g.observations:
        off = "" if o.offset is None else f" {o.offset}"
        body.append(f"{o.tag} {o.pose} {o.landmark}{off} {_fmt(o.values.tolist())}")
    for pr in g.priors:
        if pr.tag == "EDGE_SE3_PRIOR":
            oid = free if pr.offset is None else pr.offset
            body.append(
                f"EDGE_SE3_PRIOR {pr.pose} {oid} {_fmt(pr.measurement.tolist())} {_fmt(pr.information[_IU6].tolist())}"
            )
        else:
            body.append(
                f"EDGE_PRIOR_SE2 {pr.pose} {_fmt(pr.measurement.tolist())} {_fmt(pr.information[_IU3].tolist())}"
            )
    return head, body


def write_g2o(g: PoseGraph, path: str | os.PathLike[str]) -> None:
    """Write ``g`` as g2o with every float at full precision (``repr``), atomically.

    Pose vertices (sorted by id), landmark vertices and sensor offsets first, then the edges
    in order, the landmark observations and pose priors (each with its own tag and fields),
    then ``FIX``, the comments and the robust kernels (``# calgraph:kernel edge=K ...``):
    gtsam 4.3's ``readG2o`` stops reading 2-D edges at the first comment or ``FIX`` line, so a
    file written here loads in gtsam with every edge.
    """
    vtag, etag, iu = ("VERTEX_SE2", "EDGE_SE2", _IU3) if g.dim == 2 else ("VERTEX_SE3:QUAT", "EDGE_SE3:QUAT", _IU6)
    head, body = _landmark_lines(g)
    E = g.edge_arrays()
    vids, P = _vertex_rows(g)
    lines = [f"{vtag} {v} {_fmt(p)}" for v, p in zip(vids, P.tolist(), strict=True)] + head
    lines += [
        f"{etag} {a} {b} {_fmt(z)} {_fmt(w)}"
        for a, b, z, w in zip(E.i.tolist(), E.j.tolist(), E.measurement.tolist(), _edge_rows(E, iu), strict=True)
    ]
    lines += body
    if g.fixed:
        lines.append("FIX " + " ".join(map(str, sorted(g.fixed))))
    lines += list(g.comments) + _kernel_trailer(E)
    _atomic_write(path, "\n".join(lines) + "\n")


def write_toro(g: PoseGraph, path: str | os.PathLike[str]) -> None:
    """Write ``g`` in TORO format (EDGE2 information in TORO's order; 3-D rotations as roll, pitch, yaw).

    Order as :func:`write_g2o` (comments, ``# FIX`` -- TORO has no FIX line -- and the robust
    kernels after every edge: gtsam's ``load2D`` drops the 2-D edges after a comment). Landmark
    lines keep their tags. A 3-D round trip through TORO is exact up to the quaternion <-> Euler
    conversion (~1e-16).
    """
    head, body = _landmark_lines(g)
    E = g.edge_arrays()
    vids, P = _vertex_rows(g)
    if g.dim == 2:
        lines = [f"VERTEX2 {v} {_fmt(p)}" for v, p in zip(vids, P.tolist(), strict=True)] + head
        lines += [
            f"EDGE2 {a} {b} {_fmt(z)} {_fmt(w)}"
            for a, b, z, w in zip(
                E.i.tolist(), E.j.tolist(), E.measurement.tolist(), _edge_rows(E, _TORO2), strict=True
            )
        ]
    else:

        def rpy(p: FloatArray) -> list[float]:
            return p[:3].tolist() + _matrix_to_rpy(matrices_from_quat_xyzw(p[3:])).tolist()

        lines = [f"VERTEX3 {v} {_fmt(rpy(p))}" for v, p in zip(vids, P, strict=True)] + head
        lines += [
            f"EDGE3 {a} {b} {_fmt(rpy(z))} {_fmt(w)}"
            for a, b, z, w in zip(E.i.tolist(), E.j.tolist(), E.measurement, _edge_rows(E, _IU6), strict=True)
        ]
    lines += body
    if g.fixed:
        lines.append("# FIX " + " ".join(map(str, sorted(g.fixed))))
    lines += list(g.comments) + _kernel_trailer(E)
    _atomic_write(path, "\n".join(lines) + "\n")


# --------------------------------------------------------------------------- TUM


def read_tum(path: str | os.PathLike[str]) -> tuple[FloatArray, FloatArray]:
    """Read a TUM trajectory: ``(stamps_s (n,), poses (n, 7) x y z qx qy qz qw)``; ``#`` lines are comments."""
    p = Path(path)
    lines = _split_lines(p)
    idx = [k for k, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    if not idx:
        raise InputError("no trajectory lines", path=p)
    texts, numbers = [lines[k] for k in idx], [k + 1 for k in idx]
    fields = _numeric_block(p, texts, numbers, "TUM line", 8)
    vals = _floats(p, fields, numbers, "TUM line", -1)
    _check_quaternions(vals[:, 4:], numbers, p, "TUM line")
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
