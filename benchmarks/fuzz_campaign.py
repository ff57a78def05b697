"""The hostile-input campaign: every kept corpus file, the generic hostile files and seeded mutations,
through the eight subcommands that read files, with the table of docs/robustness.md (issue 16.7).

Run: python -m benchmarks.fuzz_campaign [--mutations 60] [--seeds 0,1] [--long-line-mb 10] [--subprocess 8]

Each input runs in-process through the CLI's entry point (``calgraph.estimation.cli.main``, what the
console script calls) as ``calgraph COMMAND ... --json``, with a hang limit of 60 s. A sample of
``--subprocess`` inputs also runs as a real process, whose peak RSS is sampled (the in-process runs
share one process, in which Rerun keeps two threads per recording's blueprint stream: see docs/robustness.md).
Counted per format: inputs tried, exit codes, tracebacks, hangs, wrong exits (not 0, 2 or 3) and
runs without exactly one JSON object on stdout. The inputs come from ``tests/fuzz/hostile.py``, the
fuzz suite's own generator.
"""

from __future__ import annotations

import argparse
import collections
import os
import random
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mutations", type=int, default=60, help="seeded mutations per format and seed (default 60)")
    ap.add_argument("--seeds", default="0,1", help="mutation seeds (default 0,1)")
    ap.add_argument("--long-line-mb", type=float, default=10.0, help="size of the long-line file (default 10 MB)")
    ap.add_argument("--subprocess", type=int, default=8, help="inputs also run as real processes (default 8)")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from tests.fuzz import hostile as H

    cases = H.valid_cases() + H.corpus_cases(long_line_bytes=int(args.long_line_mb * 1e6))
    for s in (int(x) for x in args.seeds.split(",") if x):
        cases += H.mutation_cases(args.mutations, seed=s)
    tried: collections.Counter[str] = collections.Counter()
    bad: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    exits: dict[str, collections.Counter[int]] = collections.defaultdict(collections.Counter)
    slowest: dict[str, float] = collections.defaultdict(float)
    failures: list[str] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        for i, case in enumerate(cases):
            o = H.run_case(case, Path(d) / str(i))
            tried[case.format] += 1
            exits[case.format][o.code] += 1
            slowest[case.format] = max(slowest[case.format], o.seconds)
            found = H.problems(o)
            if case.name == "valid" and o.code != 0:
                found.append("valid input failed")
            for p in found:
                key = "wrong exit" if p.startswith("exit") else p
                bad[case.format][key] += 1
            if found:
                failures.append(f"{case.format} {case.name}: {found} exit {o.code}")
            if (i + 1) % 100 == 0:
                print(f"{i + 1}/{len(cases)} inputs", file=sys.stderr, flush=True)
        wall = time.perf_counter() - t0
        sub_rows = _subprocess_sample(H, cases, args.subprocess, Path(d) / "sub")
    print(f"{len(cases)} inputs in {wall:.0f} s (load average {os.getloadavg()[0]:.1f})\n")
    head = "| format (subcommand) | inputs | exit 0 | exit 2 | exit 3 | tracebacks | hangs | wrong exits | no JSON |"
    print(head + " slowest s |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    total = collections.Counter()
    for fmt in H.FORMATS:
        e, b = exits[fmt], bad[fmt]
        row = [tried[fmt], e[0], e[2], e[3], b["traceback"], b["hang"], b["wrong exit"], b["json"]]
        total.update(dict(zip(range(8), row, strict=True)))
        cells = " | ".join(str(x) for x in row)
        print(f"| {fmt} (`{H.FORMATS[fmt][0]}`) | {cells} | {slowest[fmt]:.1f} |")
    print(f"| **all** | {' | '.join(str(total[k]) for k in range(8))} | {max(slowest.values()):.1f} |")
    if sub_rows:
        print("\n| subprocess sample | exit | traceback | peak RSS MB | s |")
        print("| --- | ---: | --- | ---: | ---: |")
        for name, code, tb, peak, secs in sub_rows:
            print(f"| {name} | {code} | {'yes' if tb else 'no'} | {peak / 1e6:.0f} | {secs:.1f} |")
    if failures:
        print("\nfailures:")
        for f in failures:
            print(f"- {f}")


def _subprocess_sample(H, cases, n: int, folder: Path) -> list[tuple[str, int, bool, int, float]]:  # noqa: ANN001
    """``n`` inputs (the largest generic ones first, then a seeded sample) as real processes, peak RSS sampled."""
    import subprocess

    import psutil

    big = [
        c for c in cases if c.name in ("long_line", "deep_json", "binary") and c.format in ("points_csv", "plan_json")
    ]
    rest = [c for c in cases if c not in big]
    sample = big + random.Random(0).sample(rest, max(0, min(len(rest), n - len(big))))
    rows = []
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for i, case in enumerate(sample[:n]):
        d = folder / str(i)
        d.mkdir(parents=True)
        path = case.make(d)
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "calgraph", *H.argv_for(case.format, path, d)],
            cwd=d,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        ps, peak = psutil.Process(proc.pid), 0
        while proc.poll() is None:
            try:
                peak = max(peak, ps.memory_info().rss)
            except psutil.Error:
                break
            if time.perf_counter() - t0 > H.HANG_S:
                proc.kill()
                break
            time.sleep(0.02)
        _, err = proc.communicate()
        rows.append(
            (f"{case.format} {case.name[:50]}", proc.returncode, "Traceback" in err, peak, time.perf_counter() - t0)
        )
    return rows


if __name__ == "__main__":
    main()
