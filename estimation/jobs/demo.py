"""The end-to-end run on the embedded, seeded, synthetic demo world: the ``calgraph demo`` job.

The pipeline itself is :func:`calgraph.estimation.demo.run_demo`; this module picks the world,
shows progress, and returns the stage table (and draws the optional top-down picture).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from calgraph.datasets.demo_world import DemoConfig
from calgraph.estimation.demo import DemoResult, map_in_world, odometry_poses, optimised_poses, run_demo
from calgraph.estimation.errors import InputError
from calgraph.estimation.files import write_atomic
from calgraph.estimation.jobs import _check
from calgraph.estimation.jobs.context import LogFn, ProgressFn, RunContext
from calgraph.estimation.state.store import SharedState

__all__ = ["demo", "plot_demo"]


def demo(
    *,
    small: bool = False,
    plot: str | None = None,
    seed: int = 0,
    state: SharedState | None = None,
    log: LogFn | None = None,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Run every stage of the demo (``small``: a reduced world) into ``state``; returns the stage table.

    ``plot`` (a ``.png`` path) also saves a top-down picture of the run. The result has ``stages``
    (per stage: key_result, error, time_s and its metrics) and ``table`` (rows of the summary).
    """
    _check.flag(small, "--small")
    _check.output(plot, "--plot")
    seed = _check.integer(seed, "--seed")
    ctx = RunContext.make(seed, state, log, progress)
    cfg = DemoConfig.small(seed) if small else replace(DemoConfig(), seed=seed)
    ctx.log(f"calgraph demo: seed {cfg.seed}, {'small' if small else 'full'} world")
    if plot and not plot.endswith(".png"):
        raise InputError(f"plot file must end in .png, got {plot!r}", field="--plot")
    result = run_demo(cfg, ctx.state, progress=ctx.progress)
    if plot:
        plot_demo(result, plot)
    stages = {
        r.stage.replace("/", "_").replace(" ", "_"): {
            "key_result": r.key_result,
            "error": r.error,
            "time_s": r.time_s,
            **r.metrics,
        }
        for r in result.reports
    }
    out: dict[str, Any] = {
        "stages": stages,
        "table": [[r.stage, r.key_result, r.error, round(r.time_s, 2)] for r in result.reports],
    }
    if plot:
        out["plot"] = plot
    return out


def plot_demo(result: DemoResult, path: str) -> None:
    """Top-down picture: true and perceived objects, the base's paths, the planned paths (PNG, atomic)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w = result.world
    fig, ax = plt.subplots(figsize=(10, 5.2), dpi=110)
    for c in w.objects_center_m:
        ax.add_patch(plt.Circle((c[0], c[1]), w.object_radius_m, color="0.8", zorder=1))
    for wall in w.walls:
        ax.fill(wall[:, 0], wall[:, 1], color="0.3")
    odom = odometry_poses(w)
    opt = optimised_poses(result.posegraph, len(odom))
    ax.plot(w.base_true[:, 0], w.base_true[:, 1], "k-", lw=1, label="base, true")
    ax.plot(odom[:, 0], odom[:, 1], "r--", lw=1, label="base, odometry")
    ax.plot(opt[:, 0], opt[:, 1], "b-", lw=1, label="base, pose graph")
    merged = map_in_world(result.merge, result.posegraph)
    ax.plot(merged[:, 0], merged[:, 1], "g+", ms=9, mew=2, label="merged map (perceived objects)")
    ax.plot(result.static_plan.path[:, 0], result.static_plan.path[:, 1], "m-", lw=2, label="V*GRAPH path")
    if result.moving_plan.found:
        ax.plot(result.moving_plan.path[:, 0], result.moving_plan.path[:, 1], "c-", lw=1.5, label="E*GRAPH path")
    for sq, v in w.people:
        ax.fill(sq[:, 0], sq[:, 1], color="orange", alpha=0.5)
        ax.arrow(*sq.mean(axis=0), *(2 * v), head_width=0.1, color="orange")
    ax.axvline(w.split_x_m, color="0.6", ls=":", lw=1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"calgraph demo (seed {w.config.seed}): areas A | B, grey = true objects")
    ax.legend(loc="lower right", fontsize=7, ncol=2)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    write_atomic(path, buf.getvalue(), field="--plot")
