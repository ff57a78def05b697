"""Real pose graphs shipped inside the gtsam wheel (``site-packages/gtsam/Data``).

They are located at run time through the installed gtsam package and never
copied into this repository. Formats: g2o (``VERTEX_SE2``/``EDGE_SE2``,
``VERTEX_SE3:QUAT``/``EDGE_SE3:QUAT``) and TORO (``VERTEX2``/``EDGE2``,
``VERTEX3``/``EDGE3``). Units: metres and radians; each edge is the relative
pose ``T_i_j`` of vertex j in vertex i's frame. ``datasets.load(name)`` returns
a parsed :class:`calgraph.estimation.posegraph.graph.PoseGraph`; :func:`posegraph_file`
gives the file.
"""

from __future__ import annotations

import importlib.util
import re
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, partial
from pathlib import Path

from calgraph.datasets.posegraph_io import read_posegraph
from calgraph.datasets.registry import DatasetInfo, register, shared_dir
from calgraph.estimation.posegraph.graph import PoseGraph

__all__ = [
    "gtsam_data_dir",
    "posegraph_file",
    "PoseGraphFile",
    "count_tags",
    "SHIPPED_POSE_GRAPHS",
    "SHARED_POSE_GRAPHS",
]


@cache
def gtsam_data_dir() -> Path | None:
    """The ``Data/`` folder of the installed gtsam wheel, or None if absent."""
    spec = importlib.util.find_spec("gtsam")
    if spec is None or spec.origin is None:
        return None
    d = Path(spec.origin).parent / "Data"
    return d if d.is_dir() else None


def shared_posegraph_dir() -> Path | None:
    """``../shared/datasets/posegraph`` relative to the project root, if present (developer machines and CI)."""
    d = shared_dir() / "datasets" / "posegraph"
    return d if d.is_dir() else None


@dataclass(frozen=True)
class PoseGraphFile:
    """A pose-graph file on disk and its format ("g2o" or "toro"), plus ground truth if shipped."""

    path: Path
    format: str
    ground_truth: Path | None = None


@cache
def count_tags(path: Path) -> tuple[int, int]:
    """(vertices, edges) in a g2o/TORO file, counted by line tag (no parsing)."""
    data = path.read_bytes().replace(b"\r\n", b"\n")
    if re.search(rb"\n[ \t\f\v]+\S", data) is None and not data[:1].isspace():  # no indented line: count in C
        data = b"\n" + data
        return data.count(b"\nVERTEX"), data.count(b"\nEDGE")
    v = e = 0
    for line in data.split(b"\n"):
        tag = line.lstrip()
        v += tag.startswith(b"VERTEX")
        e += tag.startswith(b"EDGE")
    return v, e


# name -> (file name, format, dimension, description, ground truth file)
SHIPPED_POSE_GRAPHS: dict[str, tuple[str, str, int, str, str | None]] = {
    "sphere2500": (
        "sphere2500.txt",
        "toro",
        3,
        "Sphere of 2500 poses (TORO EDGE3, no vertices)",
        "sphere2500_groundtruth.txt",
    ),
    "w10000": ("w10000.graph", "toro", 2, "Manhattan-world grid, 10000 poses (TORO EDGE2)", None),
    "w100": ("w100.graph", "toro", 2, "Manhattan-world grid, 100 poses (TORO)", None),
    "w20000": ("w20000.txt", "toro", 2, "Manhattan-world grid, 20000 poses (TORO)", None),
    "pose2example": ("pose2example.txt", "g2o", 2, "Small 2-D example graph", None),
    "pose3example": ("pose3example.txt", "g2o", 3, "Small 3-D example graph (g2o SE3:QUAT)", None),
    "pose3example-grid": ("pose3example-grid.txt", "g2o", 3, "3-D grid example (g2o SE3:QUAT)", None),
    "pose3example-offdiagonal": (
        "pose3example-offdiagonal.txt",
        "g2o",
        3,
        "3-D example with off-diagonal information",
        None,
    ),
    "noisyToyGraph": ("noisyToyGraph.txt", "g2o", 2, "2-D toy graph with noise (g2o SE2)", None),
    "Klaus3": ("Klaus3.g2o", "g2o", 3, "Small 3-D graph (g2o SE3:QUAT)", None),
}

#: SE-Sync benchmarks in ../shared/datasets/posegraph (not shipped; developer machines and CI only).
SHARED_POSE_GRAPHS: dict[str, int] = {
    "CSAIL": 2,
    "MIT": 2,
    "intel": 2,
    "manhattan": 2,
    "sphere2500_sesync": 3,
    "smallGrid3D": 3,
    "tinyGrid3D": 3,
    "kitti_00": 2,
    "sphere_bignoise_vertex3": 3,
}


def _shipped_posegraph(name: str) -> PoseGraph:
    return read_posegraph(_shipped_file(name).path)


def _shared_posegraph(name: str) -> PoseGraph:
    return read_posegraph(_shared_file(name).path)


def _shipped_file(name: str) -> PoseGraphFile:
    fname, fmt, _, _, gt = SHIPPED_POSE_GRAPHS[name]
    d = gtsam_data_dir()
    assert d is not None
    return PoseGraphFile(d / fname, fmt, None if gt is None else d / gt)


def _shared_file(name: str) -> PoseGraphFile:
    d = shared_posegraph_dir()
    assert d is not None
    fname = "sphere2500.g2o" if name == "sphere2500_sesync" else f"{name}.g2o"
    return PoseGraphFile(d / fname, "g2o")


def posegraph_file(name: str) -> PoseGraphFile:
    """The file behind a registered pose-graph dataset (shipped or shared)."""
    if name in SHIPPED_POSE_GRAPHS:
        return _shipped_file(name)
    if name in SHARED_POSE_GRAPHS:
        return _shared_file(name)
    raise KeyError(name)


def _size(path_fn: Callable[[], PoseGraphFile]) -> str:
    f = path_fn()
    if not f.path.exists():
        return "missing"
    v, e = count_tags(f.path)
    return f"{v} vertices, {e} edges" if v else f"{e} edges (no vertices)"


def _shipped_exists(fname: str) -> bool:
    d = gtsam_data_dir()
    return d is not None and (d / fname).exists()


def _shared_exists() -> bool:
    return shared_posegraph_dir() is not None


def _register_all() -> None:
    for name, (fname, _fmt, dim, desc, gt) in SHIPPED_POSE_GRAPHS.items():
        register(
            DatasetInfo(
                name=name,
                kind="posegraph",
                description=f"{desc}, {dim}-D" + (", with ground truth" if gt else ""),
                units_frames="metres, radians; edges are T_i_j (pose j in frame i)",
                source=f"gtsam wheel Data/{fname}",
                loader=partial(_shipped_posegraph, name),
                size_fn=partial(_size, partial(_shipped_file, name)),
                available_fn=partial(_shipped_exists, fname),
            )
        )
    for name, dim in SHARED_POSE_GRAPHS.items():
        register(
            DatasetInfo(
                name=name,
                kind="posegraph",
                description=f"SE-Sync benchmark {name.removesuffix('_sesync')}, {dim}-D (g2o)",
                units_frames="metres, radians; edges are T_i_j (pose j in frame i)",
                source="../shared/datasets/posegraph (SE-Sync, Rosen et al. 2019)",
                loader=partial(_shared_posegraph, name),
                size_fn=partial(_size, partial(_shared_file, name)),
                available_fn=_shared_exists,
            )
        )


_register_all()
