"""Speed-up of 2 local workers over the in-process run, on local processes and on a Dask LocalCluster.

Usage::

    nice -n 10 python -m benchmarks.batch [--quick] [--task NAME] [--reps R] [--tasks N]

Each configuration runs the same sweep (``calgraph.estimation.batch.run_sweep``) ``R`` times; times are medians.
"chunk" is the chunk size sent to a worker ("1": one task per submission, as before chunking; "auto": the
adaptive default, about 0.25 s of work per chunk). "total" is the wall time of the whole call (pool or
cluster start-up included), "start-up" the median time to start and stop the same pool/cluster around one
task of the sweep (imports included); "rate vs in-process" is the in-process time over the configuration's
time (total, and total less start-up), measured in the same run.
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


def sweep_spec(task: str, quick: bool, n_tasks: int | None = None) -> batch.SweepSpec:
    n = n_tasks or (40 if quick else (600 if task == "handeye_trial" else 120))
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
    ap.add_argument("--tasks", type=int, default=None, help="tasks in the sweep (default 600 hand/eye, 120 line fit)")
    args = ap.parse_args()
    reps = args.reps or (2 if args.quick else 3)
    spec = sweep_spec(args.task, args.quick, args.tasks)
    configs: list[tuple[str, int, int | None]] = [
        ("inprocess", 1, None),
        ("processes", 1, None),
        ("processes", 2, 1),
        ("processes", 2, None),
        ("dask", 1, None),
        ("dask", 2, 1),
        ("dask", 2, None),
    ]
    load0 = os.getloadavg()
    ref = batch.run_sweep(spec)
    first = batch.expand(spec)[0]
    ref_records = batch.comparable(ref.records)
    serial_task_s = statistics.median(r["time_s"] for r in ref.records)
    totals: dict[tuple[str, int, int | None], list[float]] = {c: [] for c in configs}
    starts: dict[tuple[str, int, int | None], list[float]] = {c: [] for c in configs}
    task_s: dict[tuple[str, int, int | None], list[float]] = {c: [] for c in configs}
    for _ in range(reps):
        for ex, w, chunk in configs:
            t0 = time.perf_counter()
            rep = batch.run_sweep(spec, executor=ex, workers=w, chunk_size=chunk)
            totals[(ex, w, chunk)].append(time.perf_counter() - t0)
            task_s[(ex, w, chunk)] += [r["time_s"] for r in rep.records]
            if batch.comparable(rep.records) != ref_records:
                raise SystemExit(f"{ex} x{w} gave different records than in-process")
            starts[(ex, w, chunk)].append(startup_time(ex, w, first) if ex != "inprocess" else 0.0)
    load1 = os.getloadavg()

    med = {c: statistics.median(v) for c, v in totals.items()}
    st = {c: statistics.median(v) for c, v in starts.items()}
    print(
        f"sweep: {spec.n_tasks} x `{spec.job}` ({spec.params}), median task {serial_task_s * 1e3:.1f} ms "
        f"in-process; {reps} repetitions; {os.cpu_count()} cores; Python {platform.python_version()}; "
        f"load average {load0[0]:.2f} before, {load1[0]:.2f} after\n"
    )
    print(
        "| executor | workers | chunk | total s (median) | start-up s | total - start-up s | median task ms | "
        "rate vs in-process (total) | rate vs in-process (excl. start-up) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    base = med[configs[0]]
    for c in configs:
        ex, w, chunk = c
        print(
            f"| {ex} | {w} | {'auto' if chunk is None else chunk} | {med[c]:.2f} | {st[c]:.2f} | "
            f"{med[c] - st[c]:.2f} | {1e3 * statistics.median(task_s[c]):.1f} | {base / med[c]:.2f} | "
            f"{base / max(med[c] - st[c], 1e-9):.2f} |"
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
