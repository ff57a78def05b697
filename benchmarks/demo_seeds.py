"""The end-to-end demo over several seeds: each stage's error against the simulated truth.

Run: python -m benchmarks.demo_seeds [--seeds 8] [--small]
Prints one markdown row per seed (a failed stage prints its error and the row stops there).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from calgraph.datasets.demo_world import DemoConfig
from calgraph.estimation.demo import run_demo
from calgraph.estimation.errors import CalgraphError


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--small", action="store_true")
    args = ap.parse_args()
    cols = [
        ("hand/eye", "rot_err_deg", "X rot err (deg)"),
        ("hand/eye", "trans_err_mm", "X trans err (mm)"),
        ("range from flow", "median_rel_range_err", "range err (median, rel)"),
        ("clustering", "median_center_err_m", "centre err (median, m)"),
        ("map integration", "matches", "common points"),
        ("map integration", "rot_err_deg", "T_a_b rot err (deg)"),
        ("map integration", "sigma_rot_deg", "T_a_b 1-sigma rot (deg)"),
        ("map integration", "trans_err_m", "T_a_b trans err (m)"),
        ("map integration", "prior_trans_err_m", "odometry prior trans err (m)"),
        ("pose graph", "ate_before_m", "ATE odometry (m)"),
        ("pose graph", "ate_after_m", "ATE pose graph (m)"),
        ("planning", "true_clearance_m", "clearance to true objects (m)"),
        ("planning", "estar_collisions", "E*GRAPH collisions"),
    ]
    print("| seed | " + " | ".join(c[2] for c in cols) + " | time (s) |")
    print("| --- " * (len(cols) + 2) + "|")
    for seed in range(args.seeds):
        cfg = DemoConfig.small(seed) if args.small else replace(DemoConfig(), seed=seed)
        t0 = time.perf_counter()
        try:
            res = run_demo(cfg)
        except CalgraphError as exc:
            print(f"| {seed} | failed: {exc} |")
            continue
        m = {r.stage: r.metrics for r in res.reports}
        cells = [f"{m[s][k]:.3g}" for s, k, _ in cols]
        print(f"| {seed} | " + " | ".join(cells) + f" | {time.perf_counter() - t0:.1f} |", flush=True)


if __name__ == "__main__":
    main()
