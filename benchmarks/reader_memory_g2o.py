"""Peak memory of the g2o reader on a large generated file (the ``g2o`` part of the bounded-memory goal).

Run: ``python -m benchmarks.reader_memory_g2o [--size-mb 200] [--dim 2 3]``; prints a markdown table.

A seeded pose graph (a chain of poses with odometry edges and a loop closure every 10 poses, every
float written at full precision) is written until the file reaches ``--size-mb``; a fresh Python
process then reads it with :func:`calgraph.datasets.posegraph_io.read_g2o` and reports its peak
resident set size (``getrusage``) before and after the read. "read / file" is the increase of the
peak caused by reading (the parsed graph included) over the file's size: the target is at most 3.
The graph keeps its edges and poses as columns; the last two columns are the peak and the time once
every :class:`Edge` object and the pose dict are made (what code that iterates ``graph.edges`` does
on first use).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

_MEASURE = """
import json, resource, sys, time
from calgraph.datasets.posegraph_io import read_g2o
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
t = time.perf_counter()
g = read_g2o(sys.argv[1])
dt = time.perf_counter() - t
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
t = time.perf_counter()
edges, poses = list(g.edges), dict(g.poses.items())  # what code that iterates the objects makes
dt_obj = time.perf_counter() - t
obj = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"base": base, "peak": peak, "objects": obj, "edges": len(edges), "poses": len(poses), "s": dt,
                  "s_objects": dt_obj}))
"""


def write_graph(path: Path, size_bytes: int, dim: int, seed: int = 0) -> tuple[int, int]:
    """Write a seeded ``dim``-D g2o pose graph of about ``size_bytes``; returns (poses, edges)."""
    rng = np.random.default_rng(seed)
    block = 20000
    poses = edges = 0
    with open(path, "w") as f:
        while f.tell() < size_bytes:
            ids = np.arange(poses, poses + block)
            if dim == 2:
                P = np.column_stack([rng.normal(0, 10, (block, 2)), rng.uniform(-np.pi, np.pi, block)])
                Z = np.column_stack([rng.normal(0, 1, (block, 2)), rng.normal(0, 0.1, block)])
                info = np.tile([100.0, 0.0, 0.0, 100.0, 0.0, 400.0], (block, 1))
                vtag, etag = "VERTEX_SE2", "EDGE_SE2"
            else:
                q = rng.normal(size=(block, 4))
                q /= np.linalg.norm(q, axis=1, keepdims=True)
                P = np.column_stack([rng.normal(0, 10, (block, 3)), q])
                qz = rng.normal(size=(block, 4))
                qz /= np.linalg.norm(qz, axis=1, keepdims=True)
                Z = np.column_stack([rng.normal(0, 1, (block, 3)), qz])
                info = np.tile(np.diag([100.0, 100, 100, 400, 400, 400])[np.triu_indices(6)], (block, 1))
                vtag, etag = "VERTEX_SE3:QUAT", "EDGE_SE3:QUAT"
            f.write(
                "".join(f"{vtag} {i} {' '.join(map(repr, p))}\n" for i, p in zip(ids.tolist(), P.tolist(), strict=True))
            )
            j = ids + 1
            j[-1] = ids[-1] + 1
            src = np.concatenate([ids, ids[::10]])
            dst = np.concatenate([j, np.maximum(ids[::10] - 7, 0)])
            keep = (src != dst) & (dst <= ids[-1])
            src, dst = src[keep], dst[keep]
            Zs = np.concatenate([Z, Z[::10]])[keep]
            Is = np.concatenate([info, info[::10]])[keep]
            f.write(
                "".join(
                    f"{etag} {a} {b} {' '.join(map(repr, z))} {' '.join(map(repr, w))}\n"
                    for a, b, z, w in zip(src.tolist(), dst.tolist(), Zs.tolist(), Is.tolist(), strict=True)
                )
            )
            poses += block
            edges += len(src)
    return poses, edges


def g2o(size_mb: float, dims: list[int]) -> str:
    rows = [
        "| file | size MB | poses | edges | peak RSS before read MB | peak RSS after read MB | read / file | read s "
        "| peak RSS with Edge objects MB | objects s |",
        "| --- | --: | --: | --: | --: | --: | --: | --: | --: | --: |",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        for dim in dims:
            path = Path(tmp) / f"gen{dim}d.g2o"
            t = time.perf_counter()
            write_graph(path, int(size_mb * 1e6), dim)
            print(f"wrote {path.stat().st_size / 1e6:.0f} MB in {time.perf_counter() - t:.0f} s", file=sys.stderr)
            env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[1])] + sys.path)}
            r = subprocess.run([sys.executable, "-c", _MEASURE, str(path)], capture_output=True, text=True, env=env)
            if r.returncode != 0:
                rows.append(f"| {dim}-D | failed: {r.stderr.strip().splitlines()[-1]} |")
                continue
            m = json.loads(r.stdout)
            size = path.stat().st_size
            rows.append(
                f"| generated {dim}-D g2o | {size / 1e6:.0f} | {m['poses']} | {m['edges']} | {m['base'] / 1e6:.0f} | "
                f"{m['peak'] / 1e6:.0f} | {(m['peak'] - m['base']) / size:.2f} | {m['s']:.1f} | "
                f"{m['objects'] / 1e6:.0f} | {m['s_objects']:.1f} |"
            )
            print(rows[-1], file=sys.stderr, flush=True)
            path.unlink()
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size-mb", type=float, default=200.0)
    ap.add_argument("--dim", type=int, nargs="+", default=[2, 3], choices=[2, 3])
    args = ap.parse_args()
    print("### g2o reader: peak memory on a generated file\n")
    print(g2o(args.size_mb, args.dim) + "\n")


if __name__ == "__main__":
    main()
