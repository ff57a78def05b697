"""Speed-up of 2 local workers over 1 for a fixed sweep, on local processes and on a Dask LocalCluster.

Usage::

    nice -n 10 /work/venv/bin/python benchmarks/batch.py [--quick] [--task NAME] [--reps R]

Each configuration runs the same sweep (``calgraph.estimation.batch.run_sweep``) ``R`` times; times are medians.
"total" is the wall time of the whole call (pool or cluster start-up included), "start-up" the median
time to start and stop the same pool/cluster around one task of the sweep (imports included), and
"speed-up" is the 1-worker time over the 2-worker time of the same executor, measured in the same run.
Every configuration must produce the same records as the in-process run (checked). The load average
is printed because the machine is shared: the ratios are only as good as the idle cores were.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

from calgraph.estimation import batch


def sweep_spec(task: str, quick: bool) -> batch.SweepSpec:
    n = 40 if quick else (300 if task == "handeye_trial" else 120)
    if task == "handeye_trial":
        return batch.parse_spec(
            {
                "job": "handeye_trial",
                "params": {"n_stations": 30, "trans_mm": 1.0},
                "axes": {"rot_deg": [0.1, 0.5]},
                "seeds": {"start": 0, "count": n // 2},
            }
        )
    if task == "linear_fit":
        return batch.parse_spec(
            {
                "job": "linear_fit",
                "params": {"n_points": 300_000},
                "axes": {"noise_sigma": [0.01, 0.1]},
                "seeds": {"start": 0, "count": n // 2},
            }
        )
    raise SystemExit(f"unknown task {task!r}")


def startup_time(executor: str, workers: int, task: batch.Task) -> float:
    """Start a pool/cluster, run one task of the sweep (its imports included) on it, stop it."""
    t0 = time.perf_counter()
    batch.run_sweep([task], executor=executor, workers=workers)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="40 tasks, 2 repetitions")
    ap.add_argument(
        "--task", default="handeye_trial", choices=["handeye_trial", "linear_fit"], help="task of batch.TASKS to sweep"
    )
    ap.add_argument("--reps", type=int, default=None, help="repetitions per configuration (default 3, quick 2)")
    args = ap.parse_args()
    reps = args.reps or (2 if args.quick else 3)
    spec = sweep_spec(args.task, args.quick)
    configs = [("inprocess", 1), ("processes", 1), ("processes", 2), ("dask", 1), ("dask", 2)]
    load0 = os.getloadavg()
    ref = batch.run_sweep(spec)
    first = batch.expand(spec)[0]
    ref_records = batch.comparable(ref.records)
    serial_task_s = statistics.median(r["time_s"] for r in ref.records)
    totals: dict[tuple[str, int], list[float]] = {c: [] for c in configs}
    starts: dict[tuple[str, int], list[float]] = {c: [] for c in configs}
    task_s: dict[tuple[str, int], list[float]] = {c: [] for c in configs}
    for _ in range(reps):
        for ex, w in configs:
            t0 = time.perf_counter()
            rep = batch.run_sweep(spec, executor=ex, workers=w)
            totals[(ex, w)].append(time.perf_counter() - t0)
            task_s[(ex, w)] += [r["time_s"] for r in rep.records]
            if batch.comparable(rep.records) != ref_records:
                raise SystemExit(f"{ex} x{w} gave different records than in-process")
            starts[(ex, w)].append(startup_time(ex, w, first) if ex != "inprocess" else 0.0)
    load1 = os.getloadavg()

    med = {c: statistics.median(v) for c, v in totals.items()}
    st = {c: statistics.median(v) for c, v in starts.items()}
    print(
        f"sweep: {spec.n_tasks} x `{spec.job}` ({spec.params}), median task {serial_task_s * 1e3:.1f} ms "
        f"in-process; {reps} repetitions; {os.cpu_count()} cores; Python {platform.python_version()}; "
        f"load average {load0[0]:.2f} before, {load1[0]:.2f} after\n"
    )
    print(
        "| executor | workers | total s (median) | start-up s | total - start-up s | median task ms | "
        "speed-up vs 1 worker (total) | speed-up (excl. start-up) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for ex, w in configs:
        one = (ex, 1)
        sp = med[one] / med[(ex, w)]
        sp_ex = (med[one] - st[one]) / max(med[(ex, w)] - st[(ex, w)], 1e-9)
        print(
            f"| {ex} | {w} | {med[(ex, w)]:.2f} | {st[(ex, w)]:.2f} | {med[(ex, w)] - st[(ex, w)]:.2f} | "
            f"{1e3 * statistics.median(task_s[(ex, w)]):.1f} | {sp:.2f} | {sp_ex:.2f} |"
        )
    serial = sum(r["time_s"] for r in ref.records)
    print(
        f"\nsum of the in-process task times: {serial:.2f} s (the serial work). All executors gave records "
        "identical to the in-process run (timing fields excluded). 'median task ms' is the wall time of one "
        "task inside its worker: when it grows with the number of workers, the workers were sharing cores "
        "(with each other or with other users of the machine)."
    )


if __name__ == "__main__":
    main()
