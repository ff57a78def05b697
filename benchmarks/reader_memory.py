"""Peak memory of the streaming readers on a large input, one section per reader (issue 16.4).

Run: python -m benchmarks.reader_memory [--mb 200] [--readers csv,jsonl] [--repeats 1]

For each reader, a seeded input of about ``--mb`` MB is written to a temporary folder, then read in
a fresh subprocess that imports everything first and reports its peak RSS (``ru_maxrss``) before
and after the read. The figure is the growth of the peak over the input's size (the limit is 3x);
the peer is a plain reader of the same file measured in the same run (CSV: ``numpy.loadtxt``;
JSONL: ``json.loads`` of each line of ``readlines()``). Prints a markdown table.

Sections (add one per reader: a ``write`` function making the input, and the read statements):

- ``csv``: :func:`calgraph.datasets.cluster_synth.load_points_csv` (``calgraph cluster --input``)
- ``jsonl``: :func:`calgraph.estimation.batch.read_results` (``calgraph batch-summary``)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Section:
    """One reader: how to write its input, the imports, the read statement and its peer's."""

    name: str
    write: Callable[[Path, int], None]
    setup: str
    read: str
    peer_name: str
    peer_setup: str
    peer: str


def _write_csv(path: Path, n_bytes: int) -> None:
    """3-D points, 12 significant digits: about 60 bytes a row."""
    rng = np.random.default_rng(0)
    with open(path, "w") as f:
        f.write("x,y,z\n")
        while f.tell() < n_bytes:
            np.savetxt(f, rng.normal(size=(100_000, 3)), fmt="%.12g", delimiter=",")


def _write_jsonl(path: Path, n_bytes: int) -> None:
    """Batch records like ``calgraph batch`` writes for a hand/eye sweep (about 700 bytes each)."""
    rng = np.random.default_rng(0)
    methods = ["graph", "tsai", "park", "daniilidis"]
    with open(path, "w") as f:
        i = 0
        while f.tell() < n_bytes:
            lines = []
            for _ in range(10_000):
                rec = {
                    "task_id": f"{i:016x}",
                    "job": "handeye_trial",
                    "params": {"rot_deg": float(rng.choice([0.02, 0.05, 0.1])), "method": methods[i % 4]},
                    "seed": i,
                    "repetition": 0,
                    "status": "ok",
                    "result": {
                        f"{k}_err_{u}": float(rng.lognormal())
                        for k in ("X_rot", "X_trans", "Y_rot", "Y_trans")
                        for u in ("deg", "mm", "max")
                    },
                    "timings": {"solve_time_s": float(rng.random()), "time_s": float(rng.random())},
                    "finished_at": 1.7e9 + i,
                    "worker": "host:1234",
                }
                lines.append(json.dumps(rec, sort_keys=True))
                i += 1
            f.write("\n".join(lines) + "\n")


SECTIONS: dict[str, Section] = {
    "csv": Section(
        "csv",
        _write_csv,
        "from calgraph.datasets.cluster_synth import load_points_csv",
        "out = load_points_csv(PATH)",
        "numpy.loadtxt",
        "import numpy as np",
        "out = np.loadtxt(PATH, delimiter=',', skiprows=1)",
    ),
    "jsonl": Section(
        "jsonl",
        _write_jsonl,
        "from calgraph.estimation.batch import read_results",
        "out = read_results(PATH)",
        "json.loads per line",
        "import json",
        "out = [json.loads(line) for line in open(PATH).readlines()]",
    ),
}

_CHILD = """
import resource, sys, time
{setup}
PATH = sys.argv[1]
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
t0 = time.perf_counter()
{read}
t = time.perf_counter() - t0
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(before, after, t, len(out))
"""


def _measure(setup: str, read: str, path: Path) -> tuple[int, int, float, int]:
    code = _CHILD.format(setup=setup, read=read)
    r = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True)
    before, after, t, n = r.stdout.split()
    return int(before), int(after), float(t), int(n)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=200.0, help="input size in MB (default 200)")
    ap.add_argument("--readers", default=",".join(SECTIONS), help=f"sections to run (default {','.join(SECTIONS)})")
    ap.add_argument("--repeats", type=int, default=1, help="runs of each reader (median reported; default 1)")
    ap.add_argument("--no-peer", action="store_true", help="skip the peers")
    args = ap.parse_args()
    rows = []
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        for name in args.readers.split(","):
            sec = SECTIONS[name]
            path = Path(d) / f"input.{name}"
            sec.write(path, int(args.mb * 1e6))
            size = path.stat().st_size
            for label, setup, read in [
                (f"calgraph {name}", sec.setup, sec.read),
                *([] if args.no_peer else [(f"peer: {sec.peer_name}", sec.peer_setup, sec.peer)]),
            ]:
                runs = [_measure(setup, read, path) for _ in range(args.repeats)]
                growth = statistics.median(a - b for b, a, _, _ in runs)
                peak = statistics.median(a for _, a, _, _ in runs)
                t = statistics.median(r[2] for r in runs)
                rows.append((label, size, runs[0][3], peak, growth, t))
            path.unlink()
    print(f"load average at start: {load:.1f}; input about {args.mb:g} MB; {args.repeats} run(s) each, median\n")
    print("| reader | input MB | items | peak RSS MB | growth MB | growth / input | time s |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for label, size, n, peak, growth, t in rows:
        mb = f"{size / 1e6:.0f} | {n} | {peak / 1e6:.0f} | {growth / 1e6:.0f}"
        print(f"| {label} | {mb} | {growth / size:.2f}x | {t:.1f} |")


if __name__ == "__main__":
    main()
