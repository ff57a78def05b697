"""Point sets for clustering: seeded Gaussian blobs (2-D and s-D) and a CSV point loader.

Units are whatever the points are in (metres for point clouds); the blobs live in the unit
hypercube by default. Ground truth (the blob centres and each point's blob) comes with the
synthetic sets so that benchmarks and tests can score the centres found.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calgraph.datasets.registry import DatasetInfo, register
from calgraph.estimation.errors import InputError
from calgraph.estimation.files import MAX_ABS_VALUE, iter_line_blocks

__all__ = ["ClusterData", "make_blobs", "load_points_csv", "EXAMPLES_DIR"]

#: Small example files shipped with the repository.
EXAMPLES_DIR = Path(__file__).resolve().parent / "examples"


@dataclass(frozen=True)
class ClusterData:
    """Points to cluster: ``points`` (n, s); ``centers`` (k, s) true centres and ``labels`` (n,) if known."""

    points: NDArray[np.float64]
    centers: NDArray[np.float64] | None = None
    labels: NDArray[np.int64] | None = None
    name: str = ""


def make_blobs(
    *,
    n_clusters: int = 4,
    dim: int = 2,
    n_per_cluster: int | list[int] = 200,
    spread: float = 0.04,
    min_separation: float = 0.25,
    n_background: int = 0,
    seed: int = 0,
) -> ClusterData:
    """Isotropic Gaussian blobs in the unit hypercube, centres at least ``min_separation`` apart.

    Parameters
    ----------
    n_clusters, dim
        k blobs in s = ``dim`` dimensions.
    n_per_cluster
        points per blob (one number, or one per blob).
    spread
        standard deviation of each blob, per axis.
    min_separation
        minimum Euclidean distance between centres (rejection sampling, seeded).
    n_background
        extra points uniform in the unit hypercube (label -1).
    """
    if n_clusters < 1 or dim < 1:
        raise InputError(f"need n_clusters >= 1 and dim >= 1, got {n_clusters}, {dim}", field="n_clusters")
    if not (math.isfinite(spread) and spread > 0):
        raise InputError(f"spread must be > 0, got {spread}", field="spread")
    sizes = [n_per_cluster] * n_clusters if isinstance(n_per_cluster, int) else list(n_per_cluster)
    if len(sizes) != n_clusters or min(sizes) < 1:
        raise InputError(f"need {n_clusters} positive blob sizes, got {sizes}", field="n_per_cluster")
    rng = np.random.default_rng([seed, 5150])
    centers: list[NDArray[np.float64]] = []
    for _ in range(10_000):
        c = rng.uniform(0.15, 0.85, dim)
        if all(np.linalg.norm(c - o) >= min_separation for o in centers):
            centers.append(c)
            if len(centers) == n_clusters:
                break
    else:
        raise InputError(f"cannot place {n_clusters} centres {min_separation} apart in {dim}-D", field="min_separation")
    C = np.array(centers)
    pts = [C[i] + spread * rng.standard_normal((sizes[i], dim)) for i in range(n_clusters)]
    labels = [np.full(sizes[i], i) for i in range(n_clusters)]
    if n_background:
        pts.append(rng.uniform(0.0, 1.0, (n_background, dim)))
        labels.append(np.full(n_background, -1))
    return ClusterData(np.vstack(pts), C, np.concatenate(labels).astype(np.int64), name=f"blobs{dim}d")


def load_points_csv(path: str | os.PathLike[str]) -> NDArray[np.float64]:
    """Read points from a CSV file: one point per row, s numeric columns.

    Blank lines and lines starting with ``#`` are skipped; a first non-comment row that is
    not numeric is taken as a header. Every row must have the same number of finite values, none
    larger in magnitude than :data:`calgraph.estimation.files.MAX_ABS_VALUE`.
    The file is streamed in blocks of lines (:func:`calgraph.estimation.files.iter_line_blocks`),
    each packed into a float array, so memory stays near the size of the points (8 bytes per value);
    a line over :data:`calgraph.estimation.files.MAX_LINE_BYTES` is an error.

    Raises
    ------
    InputError naming the file and line of the first bad row.
    """
    p = Path(path)
    chunks: list[NDArray[np.float64]] = []
    width: int | None = None
    header_allowed = True
    for first, lines in iter_line_blocks(p, what="points file"):
        rows: list[list[float]] = []
        linenos: list[int] = []
        reader = csv.reader(lines)
        while True:
            try:
                row = next(reader)
            except StopIteration:
                break
            except csv.Error as exc:
                raise InputError(f"not a CSV row: {exc}", path=p, line=first + reader.line_num - 1) from None
            lineno = first + reader.line_num - 1
            if not row or row[0].lstrip().startswith("#") or all(not c.strip() for c in row):
                continue
            try:
                values = [float(c) for c in row]
            except ValueError:
                if header_allowed:
                    header_allowed = False
                    continue
                shown = ",".join(c.strip() for c in row)
                shown = shown if len(shown) <= 80 else shown[:77] + "..."
                raise InputError(f"expected {width or 's'} numbers, got {shown!r}", path=p, line=lineno) from None
            header_allowed = False
            if width is None:
                width = len(values)
            elif len(values) != width:
                raise InputError(f"expected {width} columns, got {len(values)}", path=p, line=lineno)
            rows.append(values)
            linenos.append(lineno)
        if not rows:
            continue
        block = np.array(rows, dtype=float)
        finite = np.isfinite(block).all(axis=1)
        if not finite.all():
            k = int(np.argmin(finite))
            shown = ",".join(map(repr, rows[k]))
            shown = shown if len(shown) <= 80 else shown[:77] + "..."
            raise InputError(f"non-finite coordinate in {shown!r}", path=p, line=linenos[k])
        small = (np.abs(block) <= MAX_ABS_VALUE).all(axis=1)
        if not small.all():
            k = int(np.argmin(small))
            raise InputError(f"coordinate magnitude over the limit of {MAX_ABS_VALUE:g}", path=p, line=linenos[k])
        chunks.append(block)
    if not chunks:
        raise InputError("no points in file", path=p)
    return chunks[0] if len(chunks) == 1 else np.concatenate(chunks)


def _example(name: str) -> ClusterData:
    f = EXAMPLES_DIR / name
    return ClusterData(load_points_csv(f), name=f.stem)


register(
    DatasetInfo(
        name="blobs2d",
        kind="cluster",
        description="4 Gaussian blobs of 200 points in the unit square (sigma 0.04), with true centres",
        units_frames="unitless, unit square",
        source="synthetic, seeded",
        loader=lambda seed=0, **kw: make_blobs(n_clusters=4, dim=2, seed=seed, **kw),
        size_fn=lambda: "800 points, 2-D",
    )
)
register(
    DatasetInfo(
        name="blobs3d",
        kind="cluster",
        description="5 Gaussian blobs of 150 points in the unit cube (sigma 0.04): a 3-D point cloud of objects",
        units_frames="metres, world frame (unit cube)",
        source="synthetic, seeded",
        loader=lambda seed=0, **kw: make_blobs(n_clusters=5, dim=3, n_per_cluster=150, seed=seed, **kw),
        size_fn=lambda: "750 points, 3-D",
    )
)
register(
    DatasetInfo(
        name="blobs8d",
        kind="cluster",
        description="6 Gaussian blobs of 100 points in the 8-D unit hypercube (for subtractive clustering)",
        units_frames="unitless, unit hypercube",
        source="synthetic, seeded",
        loader=lambda seed=0, **kw: make_blobs(
            n_clusters=6, dim=8, n_per_cluster=100, min_separation=0.5, seed=seed, **kw
        ),
        size_fn=lambda: "600 points, 8-D",
    )
)
register(
    DatasetInfo(
        name="cluster-example",
        kind="cluster",
        description="small 2-D example CSV (3 blobs of 20 points), datasets/examples/cluster_example.csv",
        units_frames="unitless",
        source="repository file",
        loader=lambda seed=0: _example("cluster_example.csv"),
        size_fn=lambda: "60 points, 2-D",
    )
)
