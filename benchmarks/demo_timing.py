"""How long `calgraph demo` takes, per stage, against a baseline checkout measured in the same run.

Run: python -m benchmarks.demo_timing [--baseline-rev fd6a103] [--repeats 3] [--seed 0] [--warmup 1]

The baseline is the tree at ``--baseline-rev`` (``git archive`` into a temporary folder; or
``--baseline-path DIR``, a checkout). Each repeat runs, in turn, the baseline and this tree, full
world and ``--small``, as ``python -m calgraph demo --json --quiet`` subprocesses (fresh
interpreters, so imports count, as a user waits for them), and reads each stage's time from the
JSON. Prints medians over the repeats and the ratio of this tree's wall time to the baseline's,
and the CPU time of each run (user + system, all threads: on a loaded machine nearer to what a quiet
one takes than the wall time, though shared caches inflate it too); the load average is printed with
the table (the machine is shared: the ratio is the figure). Progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
STAGES = ["hand_eye", "range_from_flow", "clustering", "map_integration", "pose_graph", "planning"]


def export_rev(rev: str, dest: Path) -> Path:
    """The tree at git revision ``rev`` of this repository, extracted into ``dest``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_once(tree: Path, seed: int, small: bool, workdir: Path) -> tuple[float, float, dict[str, float]]:
    """Wall and CPU seconds of one `calgraph demo` run from ``tree``, and its per-stage (wall) times."""
    cmd = [sys.executable, "-m", "calgraph", "demo", "--json", "--quiet", "--seed", str(seed)]
    if small:
        cmd.append("--small")
    env = dict(os.environ, PYTHONPATH=str(tree))
    c0, t0 = _children_cpu_s(), time.perf_counter()
    out = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu_s() - c0
    if out.returncode != 0:
        raise SystemExit(f"{tree}: demo exit {out.returncode}: {out.stderr[-2000:]}")
    d = json.loads(out.stdout)
    return wall, cpu, {k: float(d["stages"][k]["time_s"]) for k in STAGES}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline-rev", default="fd6a103", help="git revision of the baseline demo")
    ap.add_argument("--baseline-path", help="a checkout of the baseline instead of --baseline-rev")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--warmup",
        type=int,
        default=1,
        help="untimed runs of each tree first (the first run of a checkout compiles its .pyc files and numba kernels)",
    )
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmpd = Path(tmp)
        if args.baseline_path:
            base = Path(args.baseline_path).resolve()
            base_name = str(base)
        else:
            base = export_rev(args.baseline_rev, _mk(tmpd / "baseline"))
            base_name = f"baseline ({args.baseline_rev})"
        work = _mk(tmpd / "work")
        trees = [(base_name, base), ("this tree", ROOT)]
        results: dict[tuple[str, bool], list[tuple[float, float, dict[str, float]]]] = {}
        load0 = os.getloadavg()
        for _ in tqdm(range(args.warmup), desc="warm-up", file=sys.stderr):
            for _, tree in trees:
                run_once(tree, args.seed, True, work)
        jobs = [(name, tree, small) for _ in range(args.repeats) for small in (False, True) for name, tree in trees]
        for name, tree, small in tqdm(jobs, desc="demo runs", file=sys.stderr):
            results.setdefault((name, small), []).append(run_once(tree, args.seed, small, work))
        load1 = os.getloadavg()
    print(
        f"`calgraph demo --seed {args.seed}`, {args.warmup} untimed warm-up run(s) of each tree, then "
        f"{args.repeats} repeats each, alternating; medians; wall = the "
        f"subprocess from start to exit (imports included); load average {load0[0]:.2f} before, {load1[0]:.2f} after; "
        f"{os.cpu_count()} cores"
    )
    print()
    print("| world | tree | wall (s) | ratio to baseline | CPU (s) | CPU ratio | " + " | ".join(STAGES) + " |")
    print("| --- " * (6 + len(STAGES)) + "|")
    for small in (False, True):
        base_wall = statistics.median(w for w, _, _ in results[(base_name, small)])
        base_cpu = statistics.median(c for _, c, _ in results[(base_name, small)])
        for name, _ in trees:
            runs = results[(name, small)]
            wall = statistics.median(w for w, _, _ in runs)
            cpu = statistics.median(c for _, c, _ in runs)
            stages = [statistics.median(s[k] for _, _, s in runs) for k in STAGES]
            print(
                f"| {'small' if small else 'full'} | {name} | {wall:.2f} | {wall / base_wall:.2f} | {cpu:.2f} | "
                f"{cpu / base_cpu:.2f} | " + " | ".join(f"{v:.2f}" for v in stages) + " |"
            )


def _mk(p: Path) -> Path:
    p.mkdir(parents=True, exist_ok=True)
    return p


if __name__ == "__main__":
    main()
