"""Benchmark: mountain-method clustering (speed of the mountain function, centre accuracy, FCM start).

Prints markdown tables (paste them into docs/benchmarks.md under "## Clustering (mountain method)"):

1. the mountain function of n = 100,000 2-D points on a 100 x 100 grid: exact paths (cache-blocked
   broadcasting, GEMM expansion, separable kernels) and the approximate mode (cloud-in-cell binning
   + FFT) with its measured and reported relative error, against a chunked scipy ``cdist`` + ``exp``
   peer in the same run;
2. centre accuracy and time on seeded blobs: mountain method (exact, approx, + FCM), subtractive
   clustering, scikit-learn MeanShift and KMeans++ (k given to KMeans only);
3. FCM iterations to convergence from random memberships vs from the mountain centres.

Times are medians over repeats. Run: ``nice -n 10 python benchmarks/perception_cluster.py [--quick]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from calgraph.datasets.cluster_synth import make_blobs
from calgraph.perception.mountain import (
    FuzzyCMeans,
    MountainClustering,
    SubtractiveClustering,
    approx_mountain,
    grid_axes,
    grid_mountain,
    grid_nodes,
    kernel_sums,
    suggest_parameters,
)


def timed(fn: Callable[[], Any], repeats: int) -> tuple[float, float, Any]:
    """Median wall-clock and median CPU (process) time of ``repeats`` calls, and the last result.

    The machine is shared: CPU time is the steadier figure, wall time is what a user waits.
    """
    walls, cpus, out = [], [], None
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        cpus.append(time.process_time() - c)
        walls.append(time.perf_counter() - t)
    return statistics.median(walls), statistics.median(cpus), out


def cdist_peer(X: np.ndarray, nodes: np.ndarray, alpha: float) -> np.ndarray:
    """The obvious implementation: scipy cdist in chunks of points, exp, sum."""
    from scipy.spatial.distance import cdist

    out = np.zeros(len(nodes))
    for a in range(0, len(X), 500):
        out += np.exp(-alpha * cdist(X[a : a + 500], nodes)).sum(axis=0)
    return out


def speed_table(quick: bool) -> str:
    rng = np.random.default_rng(0)
    data = make_blobs(n_clusters=5, dim=2, n_per_cluster=19_000, spread=0.05, n_background=5_000, seed=0)
    X = data.points[rng.permutation(len(data.points))]
    assert X.shape == (100_000, 2)
    axes = grid_axes(X, 100)
    nodes = grid_nodes(axes)
    H = float(axes[0][1] - axes[0][0])
    sp = suggest_parameters(X)
    rep_exact = 1 if quick else 3
    rep_fast = 5 if quick else 15
    out = [
        f"n = {len(X):,} points (5 blobs of sigma 0.05 + 5,000 uniform) in the unit square, 100 x 100 grid "
        f"(spacing H = {H:.4f}). Peer: scipy `cdist` + `exp` in chunks of 500 points. CPU = process time "
        "(the machine is shared by several jobs; wall time in brackets).",
        "",
        "| kernel rate | evaluation | CPU s (wall s) | speed-up vs peer (CPU) "
        "| max rel. error vs exact | rigorous bound |",
        "| --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for label, alpha in (
        (f"scale rule, alpha = {sp.alpha:.1f} (1/e radius {1 / sp.alpha / H:.1f} H)", sp.alpha),
        (f"wide, alpha = {0.1 / H:.1f} (1/e radius 10 H)", 0.1 / H),
    ):
        w_peer, c_peer, M_peer = timed(lambda alpha=alpha: cdist_peer(X, nodes, alpha), rep_exact)
        rows: list[tuple[str, float, float, float | None, float | None]] = [
            ("peer: scipy cdist + exp", w_peer, c_peer, None, None)
        ]
        w, c, M = timed(lambda alpha=alpha: grid_mountain(X, axes, alpha), rep_exact)
        M = M.ravel()
        rows.append(("exact: cache-blocked broadcasting", w, c, np.abs(M - M_peer).max() / M_peer.max(), None))
        if alpha == sp.alpha:
            w, c, Mg = timed(lambda alpha=alpha: kernel_sums(X, nodes, alpha), rep_exact)
            rows.append(("exact: GEMM ‖x‖²+‖N‖²−2x·N (+ repair)", w, c, np.abs(Mg - M_peer).max() / M_peer.max(), None))
        for refine in (2, 4, None):
            w, c, res = timed(
                lambda alpha=alpha, refine=refine: approx_mountain(X, axes, alpha, refine=refine), rep_fast
            )
            err = np.abs(res.mountain.ravel() - M).max() / M.max()
            name = f"approx: CIC + FFT, refine {res.refine}" + (" (auto: bound ≤ 1e-3)" if refine is None else "")
            rows.append((name, w, c, err, res.relative_error_bound))
        for name, w, c, err, bound in rows:
            e = "" if err is None else f"{err:.1e}"
            b = "" if bound is None else f"{bound:.1e}"
            out.append(f"| {label} | {name} | {c:.3f} ({w:.3f}) | {c_peer / c:.1f}x | {e} | {b} |")
    # separable kernels (exact by a GEMM contraction) at the scale-rule rate
    for name, kw in (("p = 1, exp(-a d)", {"p": 1}), ("p = 2, exp(-a d²)", {"kernel": "squared"})):
        alpha = suggest_parameters(X, **kw).alpha  # type: ignore[arg-type]
        w, c, _ = timed(lambda alpha=alpha, kw=kw: grid_mountain(X, axes, alpha, **kw), rep_exact)
        out.append(f"| scale rule, {name} | exact: separable GEMM contraction | {c:.3f} ({w:.3f}) | | | |")
    return "\n".join(out)


def match(found: np.ndarray, truth: np.ndarray) -> tuple[float, int]:
    if len(found) == 0:
        return float("inf"), 0
    d = np.linalg.norm(truth[:, None] - found[None], axis=2).min(axis=1)
    return float(d.max()), len(found)


def accuracy_table(quick: bool) -> tuple[str, str]:
    from sklearn.cluster import KMeans, MeanShift, estimate_bandwidth

    seeds = range(3 if quick else 10)
    configs = [("2-D, 5 blobs x 400", 2, 5, 400, 25), ("3-D, 5 blobs x 300", 3, 5, 300, 15)]
    acc_lines = [
        "| data | method | median CPU time (s) | median max centre error | runs with k centres found |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    fcm_lines = [
        "| data | FCM start | median iterations | median final J_m | median max centre error |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    for label, dim, k, n_per, grid in configs:
        res: dict[str, list[tuple[float, float, int]]] = {}
        fcm: dict[str, list[tuple[int, float, float]]] = {"random": [], "mountain": []}
        for seed in seeds:
            d = make_blobs(n_clusters=k, dim=dim, n_per_cluster=n_per, spread=0.04, seed=seed)
            X, truth = d.points, d.centers

            def mountain(mode: str, kernel: str, X=X, grid=grid) -> np.ndarray:
                return MountainClustering(grid, mode=mode, kernel=kernel).fit(X).cluster_centers_

            def mountain_fcm(X=X, grid=grid) -> np.ndarray:
                c = MountainClustering(grid, kernel="squared").fit(X).cluster_centers_
                return FuzzyCMeans(init=c).fit(X).cluster_centers_

            def meanshift(X=X, seed=seed) -> np.ndarray:
                bw = estimate_bandwidth(X, quantile=0.2, random_state=seed)
                return MeanShift(bandwidth=bw, bin_seeding=True).fit(X).cluster_centers_

            def kmeans(X=X, seed=seed, k=k) -> np.ndarray:
                return KMeans(k, init="k-means++", n_init=1, random_state=seed).fit(X).cluster_centers_

            methods: dict[str, Callable[[], np.ndarray]] = {
                "mountain, exp(-a d) (paper), exact": lambda: mountain("exact", "distance"),
                "mountain, exp(-a d²), exact": lambda: mountain("exact", "squared"),
                "mountain, exp(-a d²), approx": lambda: mountain("approx", "squared"),
                "mountain exp(-a d²) + FCM": mountain_fcm,
                "subtractive (Chiu, ra 0.3)": lambda X=X: SubtractiveClustering(ra=0.3).fit(X).cluster_centers_,
                "sklearn MeanShift (bin seeding)": meanshift,
                "sklearn KMeans++ (k given)": kmeans,
            }
            if dim > 2:
                methods.pop("mountain, exp(-a d²), approx")  # 3-D fine grids: use the exact path
            for name, fn in methods.items():
                _, t, C = timed(fn, 1)
                e, kk = match(C, truth)
                res.setdefault(name, []).append((t, e, kk))
            # FCM: random memberships vs mountain centres
            c0 = MountainClustering(grid, kernel="squared").fit(X).cluster_centers_
            for start, init in (("random", "random"), ("mountain", c0)):
                f = FuzzyCMeans(len(truth), init=init, seed=seed, tol=1e-6).fit(X)
                e, _ = match(f.cluster_centers_, truth)
                fcm[start].append((f.n_iter_, float(f.objective_[-1]), e))
        for name, vals in res.items():
            t = statistics.median(v[0] for v in vals)
            e = statistics.median(v[1] for v in vals)
            ok = sum(v[2] == k for v in vals)
            acc_lines.append(f"| {label} | {name} | {t:.3f} | {e:.4f} | {ok}/{len(vals)} |")
        for start, vals in fcm.items():
            it = statistics.median(v[0] for v in vals)
            J = statistics.median(v[1] for v in vals)
            e = statistics.median(v[2] for v in vals)
            fcm_lines.append(f"| {label} | {start} | {it:g} | {J:.3f} | {e:.4f} |")
    return "\n".join(acc_lines), "\n".join(fcm_lines)


def figure(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = make_blobs(n_clusters=4, dim=2, n_per_cluster=300, spread=0.05, n_background=200, seed=3)
    m = MountainClustering(60, kernel="squared").fit(d.points)
    k = len(m.mountains_)
    fig, axs = plt.subplots(1, k, figsize=(3.2 * k, 3.2))
    ax_x, ax_y = m.grid_axes_
    for i, ax in enumerate(np.atleast_1d(axs)):
        ax.imshow(m.mountains_[i].T, origin="lower", extent=[ax_x[0], ax_x[-1], ax_y[0], ax_y[-1]], cmap="viridis")
        ax.plot(*m.cluster_centers_[i], "r+", ms=12, mew=2)
        ax.set_title(f"M_{i + 1}, peak {m.peaks_[i]:.0f}")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and seeds")
    ap.add_argument("--figure", default="docs/img/mountain_steps.png", help="PNG of the destruction steps")
    args = ap.parse_args()
    print("### Mountain function: n = 100,000, 100 x 100 grid\n")
    print(speed_table(args.quick))
    acc, fcm = accuracy_table(args.quick)
    print("\n### Centre accuracy (seeded blobs, sigma 0.04 in the unit box)\n")
    print(acc)
    print("\n### FCM: iterations to convergence (max membership change < 1e-6)\n")
    print(fcm)
    if args.quick and args.figure == "docs/img/mountain_steps.png":
        args.figure = ""  # a quick run does not replace the published figure
    if args.figure:
        figure(Path(args.figure))
        print(f"\n![mountain destruction steps]({Path(args.figure).relative_to('docs')})")


if __name__ == "__main__":
    main()
