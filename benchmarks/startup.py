"""Start-up time of the command line: ``calgraph --help`` and ``calgraph datasets list`` as fresh processes.

Run: python -m benchmarks.startup [--runs 15]
Each command runs as a subprocess (the same Python, stdout and stderr discarded), the commands
interleaved run by run; the peer is ``python -c "import numpy"``, measured in the same run. Prints a
markdown table: median and p90 wall time, and the median's ratio to the peer's.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

#: label -> arguments after the Python executable
COMMANDS: dict[str, list[str]] = {
    'python -c "import numpy" (peer)': ["-c", "import numpy"],
    "calgraph --help": ["-m", "calgraph", "--help"],
    "calgraph datasets list": ["-m", "calgraph", "datasets", "list"],
    "calgraph datasets list --json": ["-m", "calgraph", "datasets", "list", "--json"],
    "calgraph posegraph --help": ["-m", "calgraph", "posegraph", "--help"],
}


def _time(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15, help="runs of each command (default 15)")
    args = ap.parse_args()
    load_before = os.getloadavg()[0]
    times: dict[str, list[float]] = {label: [] for label in COMMANDS}
    for argv in COMMANDS.values():  # warm the file cache once
        _time(argv)
    for _ in range(args.runs):
        for label, argv in COMMANDS.items():
            times[label].append(_time(argv))
    peer = statistics.median(next(iter(times.values())))
    print(
        f"{args.runs} runs of each command, interleaved; {os.cpu_count()} cores; Python {sys.version.split()[0]}; "
        f"load average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after\n"
    )
    print("| command | median (s) | p90 (s) | median / peer | under 0.5 s |")
    print("| --- | --- | --- | --- | --- |")
    for label, ts in times.items():
        med = statistics.median(ts)
        p90 = statistics.quantiles(ts, n=10, method="inclusive")[8]
        print(f"| {label} | {med:.3f} | {p90:.3f} | {med / peer:.2f} | {'yes' if med < 0.5 else 'no'} |")


if __name__ == "__main__":
    main()
