"""Shared by the batch tests: the linear-fit sweep spec most of them run."""

from __future__ import annotations

from typing import Any

from calgraph.estimation import batch


def linear_fit_spec(**over: Any) -> batch.SweepSpec:
    """40 linear_fit tasks (4 noise levels x 10 seeds, 25 points), with ``over`` replacing spec keys."""
    raw: dict[str, Any] = {
        "job": "linear_fit",
        "params": {"n_points": 25},
        "axes": {"noise_sigma": [0.01, 0.1, 1.0, 3.0]},
        "seeds": {"start": 0, "count": 10},
    }
    raw.update(over)
    return batch.parse_spec(raw)


def kill_worker_once(*, seed: int, marker_dir: str, kill_seed: int) -> dict[str, Any]:
    """Task that kills its own worker process the first time it runs ``kill_seed`` (a marker file says so).

    What a worker lost to the OOM killer or a node going down looks like to the sweep; the task itself is
    fine and gives ``2 * seed`` when run again.
    """
    import os
    import signal
    from pathlib import Path

    marker = Path(marker_dir) / f"killed-{seed}"
    if seed == kill_seed and not marker.exists():
        marker.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return {"value": 2 * seed, "pid": os.getpid()}


def kill_worker_always(*, seed: int, kill_seed: int) -> dict[str, Any]:
    """Task that kills its worker every time it runs ``kill_seed`` (a task that crashes its process)."""
    import os
    import signal

    if seed == kill_seed:
        os.kill(os.getpid(), signal.SIGKILL)
    return {"value": 2 * seed}


def sleepy(*, seed: int, sleep_s: float) -> dict[str, Any]:
    """Task that sleeps, for interrupting a sweep in the middle."""
    import time

    time.sleep(sleep_s)
    return {"value": 2 * seed}
