"""The end-to-end demo over many seeds: each stage's error against the simulated truth, and a summary.

Run: python -m benchmarks.demo_seeds [--seeds 8] [--first 0] [--small] [--summary-only] [--records FILE]
     python -m benchmarks.demo_seeds --from-records FILE [FILE ...]   (the summary of shards run apart)

Prints one markdown row per seed (a failed run prints its exit code and error), then a summary:
runs that failed (the exit code ``calgraph demo`` would give), merges with a wrong pair (a pair of
centres nearest to two different true objects), loop closures that make ATE worse, and worse by more
than the pose graph's own predicted 1-sigma of ATE, the closures' NEES (3 dof), ATE before / after.
Progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from calgraph.datasets.demo_world import DemoConfig
from calgraph.estimation.demo import run_demo
from calgraph.estimation.errors import CalgraphError

COLS = [
    ("hand/eye", "rot_err_deg", "X rot err (deg)"),
    ("hand/eye", "trans_err_mm", "X trans err (mm)"),
    ("range from flow", "median_rel_range_err", "range err (median, rel)"),
    ("clustering", "median_center_err_m", "centre err (median, m)"),
    ("clustering", "max_center_err_m", "centre err (max, m)"),
    ("clustering", "spurious_centers", "spurious centres"),
    ("map integration", "matches", "common points"),
    ("map integration", "wrong_matches", "wrong pairs"),
    ("map integration", "rot_err_deg", "T_a_b rot err (deg)"),
    ("map integration", "trans_err_m", "T_a_b trans err (m)"),
    ("map integration", "prior_trans_err_m", "odometry prior trans err (m)"),
    ("pose graph", "closure_nees", "closure NEES"),
    ("pose graph", "ate_before_m", "ATE odometry (m)"),
    ("pose graph", "ate_after_m", "ATE pose graph (m)"),
    ("pose graph", "ate_sigma_m", "ATE predicted 1-sigma (m)"),
    ("planning", "true_clearance_m", "clearance to true objects (m)"),
    ("planning", "estar_collisions", "E*GRAPH collisions"),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8, help="how many seeds")
    ap.add_argument("--first", type=int, default=0, help="the first seed")
    ap.add_argument("--small", action="store_true", help="the reduced world of `calgraph demo --small`")
    ap.add_argument("--summary-only", action="store_true", help="print only the failed rows and the summary")
    ap.add_argument("--records", help="also write one JSON line per seed (its metrics, or its failure) here")
    ap.add_argument("--from-records", nargs="+", help="print the summary of these record files and stop")
    args = ap.parse_args()
    if args.from_records:
        recs = [json.loads(line) for f in args.from_records for line in open(f) if line.strip()]
        ok = [r for r in recs if "metrics" in r]
        bad = [f"| {r['seed']} | failed (exit {r['exit']}): {r['error']} |" for r in recs if "metrics" not in r]
        print("\n".join(bad))
        print(summary([r["metrics"] for r in ok], bad, len(recs), [r["time_s"] for r in ok], small=recs[0]["small"]))
        return
    out = open(args.records, "w") if args.records else None
    if not args.summary_only:
        print("| seed | " + " | ".join(c[2] for c in COLS) + " | time (s) |")
        print("| --- " * (len(COLS) + 2) + "|", flush=True)
    failed: list[str] = []
    rows: list[dict[str, dict[str, float]]] = []
    times = []
    seeds = range(args.first, args.first + args.seeds)
    for seed in tqdm(seeds, desc="demo seeds", file=sys.stderr):
        cfg = DemoConfig.small(seed) if args.small else replace(DemoConfig(), seed=seed)
        t0 = time.perf_counter()
        try:
            res = run_demo(cfg)
        except CalgraphError as exc:
            failed.append(f"| {seed} | failed (exit {exc.exit_code}): {exc} |")
            print(failed[-1], flush=True)
            if out:
                rec = {"seed": seed, "small": args.small, "exit": exc.exit_code, "error": str(exc)}
                out.write(json.dumps(rec) + "\n")
                out.flush()
            continue
        times.append(time.perf_counter() - t0)
        m = {r.stage: {k: v for k, v in r.metrics.items() if k != "objects"} for r in res.reports}
        rows.append(m)
        if out:
            out.write(json.dumps({"seed": seed, "small": args.small, "metrics": m, "time_s": times[-1]}) + "\n")
            out.flush()
        if not args.summary_only:
            cells = [f"{m[s][k]:.3g}" for s, k, _ in COLS]
            print(f"| {seed} | " + " | ".join(cells) + f" | {times[-1]:.1f} |", flush=True)
    n = len(seeds)
    print()
    print(summary(rows, failed, n, times, small=args.small))


def summary(rows: list[dict[str, dict[str, float]]], failed: list[str], n: int, times: list[float], small: bool) -> str:
    """The markdown summary table over the seeds that ran."""
    if not rows:
        return f"all {n} runs failed"
    pg = [r["pose graph"] for r in rows]
    before = np.array([p["ate_before_m"] for p in pg])
    after = np.array([p["ate_after_m"] for p in pg])
    sigma = np.array([p["ate_sigma_m"] for p in pg])
    nees = np.array([p["closure_nees"] for p in pg])
    wrong = np.array([r["map integration"]["wrong_matches"] for r in rows])
    centre_med = np.array([r["clustering"]["median_center_err_m"] for r in rows])
    spurious = np.array([r["clustering"]["spurious_centers"] for r in rows])
    lines = [
        "| world | seeds | failed | merges with a wrong pair | ATE worse after closure | worse by > predicted "
        "1-sigma | closure NEES median (p90) | NEES > 7.81 (chi2 3 dof, 95 %) | ATE before median (max), m | "
        "ATE after median (max), m | centre err median (worst seed), m | spurious centres (seeds with any) | "
        "time median (s) |",
        "| --- " * 13 + "|",
        f"| {'small' if small else 'full'} | {n} | {len(failed)} | {int((wrong > 0).sum())} | "
        f"{int((after > before).sum())} | {int((after - before > sigma).sum())} | "
        f"{np.median(nees):.2f} ({np.percentile(nees, 90):.2f}) | {int((nees > 7.81).sum())} | "
        f"{np.median(before):.3f} ({before.max():.3f}) | {np.median(after):.3f} ({after.max():.3f}) | "
        f"{np.median(centre_med):.3f} ({centre_med.max():.3f}) | {int(spurious.sum())} ({int((spurious > 0).sum())}) | "
        f"{np.median(times):.1f} |",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
