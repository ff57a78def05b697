"""Benchmark: range from image flow (Raviv & Albus closed form) vs OpenCV DIS optical flow + two-ray triangulation.

Both methods get the same frames (0, 1, 2 of a rendered sequence), the same
known camera poses, and estimate the range of frame 0. Ours fuses pairs
(0, 1) and (0, 2); the peer computes DIS flow 0->1 and 0->2 (medium preset),
triangulates each pixel's two rays (midpoint method) and fuses the two
pairs in inverse range, with a confidence from its own forward-backward flow
consistency and the triangulation geometry (std(1/rho) = sigma_flow / |d pixel / d(1/rho)|).
Methods are compared at matched valid shares: each keeps its own
most-confident pixels.

Speed is measured with 1 and with 2 threads (``numba.set_num_threads`` for our kernels and
``cv2.setNumThreads`` for OpenCV: our filters and warps and the peer's DIS alike), and the one-off
cost of the first call in a fresh process: compiling the kernels (empty numba cache) or loading
them from the cache.

Run: ``python benchmarks/perception_range.py [--quick] [--speed]``; prints markdown tables
and saves ``docs/img/perception_range.png`` (``--speed``: only the speed table and the first-call costs).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numba
import numpy as np

from calgraph.datasets.flow_synth import make_sequence
from calgraph.estimation.geometry import camera_model, invert_transform
from calgraph.perception.flow_range import (
    MIN_PIXELS_PER_THREAD,
    CameraVelocity,
    fuse_inverse_range,
    motion_field,
    range_from_flow,
)

FRACTIONS = (0.25, 0.5, 0.75, 0.9)


def _u8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)


def dis_range(frames: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, partners=(1, 2), with_conf=True):
    """Peer: DIS flow 0->k, midpoint triangulation with the known motion, inverse-variance fusion over k.

    Returns (range (H, W) NaN invalid, confidence (H, W) 0 invalid, flow time s).
    """
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    h, w = frames.shape[1:]
    cam = camera_model(K=K)
    fx, sk, cx, fy, cy = (np.float32(v) for v in (K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]))
    cols = np.arange(w, dtype=np.float32)[None, :]
    rows = np.arange(h, dtype=np.float32)[:, None]
    yn0 = (rows - cy) / fy
    xn0 = (cols - cx - sk * yn0) / fx
    n0 = 1.0 / np.sqrt(xn0 * xn0 + yn0 * yn0 + 1.0)
    d0 = (xn0 * n0, yn0 * n0, np.broadcast_to(n0, (h, w)))  # unit rays of frame 0
    invs, stds = [], []
    flow_time = 0.0
    f0 = _u8(frames[0])
    for k in partners:
        fk = _u8(frames[k])
        t0 = time.perf_counter()
        flow = dis.calc(f0, fk, None)
        flow_time += time.perf_counter() - t0
        T0k = (invert_transform(T_world_cam[0]) @ T_world_cam[k]).astype(np.float32)
        R, c1 = T0k[:3, :3], T0k[:3, 3]
        yn1 = (rows + flow[..., 1] - cy) / fy
        xn1 = (cols + flow[..., 0] - cx - sk * yn1) / fx
        d1 = [R[i, 0] * xn1 + R[i, 1] * yn1 + R[i, 2] for i in range(3)]  # ray of frame k, in frame 0
        # Midpoint triangulation: minimise |l0 d0 - c1 - l1 d1|^2 (d0 unit); range = l0.
        b = d0[0] * d1[0] + d0[1] * d1[1] + d0[2] * d1[2]
        dd = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2]
        e = d0[0] * c1[0] + d0[1] * c1[1] + d0[2] * c1[2]
        f = d1[0] * c1[0] + d1[1] * c1[1] + d1[2] * c1[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            l0 = (dd * e - b * f) / (dd - b * b)
            inv = np.where(l0 > 0, 1.0 / l0, np.nan)
        if with_conf:
            back = dis.calc(fk, f0, None)
            mx = (cols + flow[..., 0]).astype(np.float32)
            my = (rows + flow[..., 1]).astype(np.float32)
            back_at = cv2.remap(back, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            fb = np.linalg.norm(flow + back_at, axis=-1)
            xi = CameraVelocity.from_poses(T_world_cam[0], T_world_cam[k])
            _, trans = motion_field(cam, (h, w), xi)
            sens = np.linalg.norm(trans, axis=-1)  # px per (1/m) along the epipolar line
            std = (0.05 + fb) / sens
            inside = (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)
            inv = np.where(inside, inv, np.nan)
        else:
            std = np.ones((h, w))
        invs.append(inv)
        stds.append(std)
    inv, std = fuse_inverse_range(invs, stds)
    ok = np.isfinite(inv) & (inv > 0)
    rng = np.where(ok, 1.0 / np.where(ok, inv, 1.0), np.nan)
    conf = np.where(ok, 1.0 / (1.0 + std / np.where(ok, inv, 1.0)), 0.0)
    return rng, conf, flow_time


def at_fraction(err: np.ndarray, conf: np.ndarray, valid: np.ndarray, fraction: float) -> float:
    """Median relative error of the ``fraction`` most confident pixels of the image (NaN if fewer are valid)."""
    n = int(round(fraction * err.size))
    if valid.sum() < n or n == 0:
        return float("nan")
    order = np.argsort(-np.where(valid, conf, -np.inf), axis=None)[:n]
    return float(np.median(err.ravel()[order]))


_FIRST_CALL = """
import time
t0 = time.perf_counter()
from calgraph.datasets.flow_synth import make_sequence
from calgraph.estimation.geometry import camera_model
from calgraph.perception.flow_range import range_from_flow
t_import = time.perf_counter() - t0
seq = make_sequence("spheres", seed=0, frames=3)
cam = camera_model(K=seq.K)
t0, c0 = time.perf_counter(), time.process_time()
range_from_flow(seq.frames, cam, T_world_cam=seq.T_world_cam)
first, first_cpu = time.perf_counter() - t0, time.process_time() - c0
t0, c0 = time.perf_counter(), time.process_time()
range_from_flow(seq.frames, cam, T_world_cam=seq.T_world_cam)
print(t_import, first, time.perf_counter() - t0, first_cpu, time.process_time() - c0)
"""


def first_call_costs() -> dict[str, tuple[float, float, float]]:
    """One-off costs of a fresh process, s: (import, first call minus a later call, the same in CPU time), with
    an empty numba cache (the kernels compile) and again with the cache it left (they load)."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("empty cache (compile)", "warm cache (load)"):
            res = subprocess.run(
                [sys.executable, "-c", _FIRST_CALL], env=env, capture_output=True, text=True, check=True
            )
            t_import, first, later, first_cpu, later_cpu = (float(x) for x in res.stdout.split())
            out[label] = (t_import, first - later, first_cpu - later_cpu)
    return out


def fmt(x: float) -> str:
    return "n/a" if not np.isfinite(x) else f"{100 * x:.2f} %"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one seed, fewer noise levels, smaller timing images")
    ap.add_argument(
        "--speed", action="store_true", help="only the table of speed and accuracy per method and the first-call costs"
    )
    args = ap.parse_args()
    seeds = [0] if args.quick else [0, 1, 2]
    noises = [0.0, 0.005, 0.02] if args.quick else [0.0, 0.002, 0.005, 0.01, 0.02]
    print(f"# Range from image flow ({'quick' if args.quick else 'full'}: seeds {seeds}, 160x120 px, 1 px/frame)\n")

    if not args.speed:
        accuracy_tables(seeds, noises, args.quick)
    speed_table(seeds, args.quick)


def accuracy_tables(seeds: list[int], noises: list[float], quick: bool) -> None:
    """The accuracy tables (by noise level, at matched share, by confidence decile, by image motion) and the plot."""
    rows_noise = []
    curves: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    decile_err: list[list[float]] = []
    zs = []
    for scene in ("planes", "spheres"):
        for noise in noises:
            acc: dict[str, list] = {"ours_v": [], "ours_e": [], "pure_v": [], "pure_e": [], "dis_v": [], "dis_e": []}
            frac_ours = {f: [] for f in FRACTIONS}
            frac_dis = {f: [] for f in FRACTIONS}
            for seed in seeds:
                seq = make_sequence(scene, seed=seed, noise_sigma=noise, frames=3)
                truth = seq.range_m[0]
                cam = camera_model(K=seq.K)
                res = range_from_flow(seq.frames, cam, T_world_cam=seq.T_world_cam, ref=0)
                pure = range_from_flow(
                    seq.frames,
                    cam,
                    T_world_cam=seq.T_world_cam,
                    ref=0,
                    max_gap=1,
                    window_sigma_px=0,
                    iterations=0,
                    pyramid_levels=1,
                )
                d_rng, d_conf, _ = dis_range(seq.frames, seq.K, seq.T_world_cam)
                e_ours = np.abs(res.inv_range_per_m * truth - 1.0)  # |1/rho_hat - 1/rho| rho, all pixels
                e_ours = np.where(res.valid, np.abs(res.range_m - truth) / truth, np.inf)
                e_dis = np.where(np.isfinite(d_rng), np.abs(d_rng - truth) / truth, np.inf)
                e_pure = np.abs(pure.range_m - truth) / truth
                acc["ours_v"].append(res.valid_fraction)
                acc["ours_e"].append(np.median(e_ours[res.valid]))
                acc["pure_v"].append(pure.valid_fraction)
                acc["pure_e"].append(np.nanmedian(e_pure))
                acc["dis_v"].append(np.isfinite(d_rng).mean())
                acc["dis_e"].append(np.median(e_dis[np.isfinite(d_rng)]))
                for f in FRACTIONS:
                    frac_ours[f].append(at_fraction(e_ours, res.confidence, res.valid, f))
                    frac_dis[f].append(at_fraction(e_dis, d_conf, np.isfinite(d_rng), f))
                if noise == 0.005:
                    c = res.confidence[res.valid]
                    e = e_ours[res.valid]
                    edges = np.quantile(c, np.linspace(0, 1, 11))
                    idx = np.clip(np.searchsorted(edges, c, side="right") - 1, 0, 9)
                    decile_err.append([float(np.median(e[idx == i])) for i in range(10)])
                    z = np.abs(1.0 / truth - res.inv_range_per_m)[res.valid] / res.inv_range_std_per_m[res.valid]
                    zs.append(float(np.median(z)))
                    curves.setdefault((scene, "ours"), []).append((e_ours, res.confidence, res.valid))
                    curves.setdefault((scene, "dis"), []).append((e_dis, d_conf, np.isfinite(d_rng)))
            rows_noise.append(
                (
                    scene,
                    noise,
                    {k: float(np.median(v)) for k, v in acc.items()},
                    {f: float(np.median(v)) for f, v in frac_ours.items()},
                    {f: float(np.median(v)) for f, v in frac_dis.items()},
                )
            )

    print("## Accuracy by noise level (median relative range error on valid pixels; median over seeds)\n")
    print(
        "| scene | noise std | ours valid | ours error | closed form only valid | closed form only error "
        "| DIS valid | DIS error |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for scene, noise, a, _, _ in rows_noise:
        print(
            f"| {scene} | {noise:g} | {100 * a['ours_v']:.1f} % | {fmt(a['ours_e'])} | {100 * a['pure_v']:.1f} % "
            f"| {fmt(a['pure_e'])} | {100 * a['dis_v']:.1f} % | {fmt(a['dis_e'])} |"
        )
    print("\n## At matched valid share (each method keeps its own most confident pixels)\n")
    head = " | ".join(f"{int(100 * f)} % ours / DIS" for f in FRACTIONS)
    print(f"| scene | noise std | {head} |")
    print("| --- | --- |" + " --- |" * len(FRACTIONS))
    for scene, noise, _, fo, fd in rows_noise:
        cells = " | ".join(f"{fmt(fo[f])} / {fmt(fd[f])}" for f in FRACTIONS)
        print(f"| {scene} | {noise:g} | {cells} |")
    print("\n## Ours by confidence decile (noise 0.005, both scenes, median over scenes and seeds)\n")
    dec = np.median(np.array(decile_err), axis=0)
    print("| decile (1 = least confident) | " + " | ".join(str(i + 1) for i in range(10)) + " |")
    print("| --- |" + " --- |" * 10)
    print("| median relative error | " + " | ".join(f"{100 * x:.2f} %" for x in dec) + " |")
    print(f"\nMedian |error| / propagated std of the inverse range: {np.median(zs):.2f} (Gaussian ideal 0.67).\n")

    # Motion per frame: the linearisation limit.
    print("## Image motion per frame (planes, noise 0.005, seed 0)\n")
    print(
        "| px / frame | closed form only (1 pair) | + window, 2 pairs | + 1 warped Gauss-Newton step "
        "| + 2-level pyramid (ours default) | + 3-level pyramid | DIS |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for pm in (0.25, 0.5, 1.0, 2.0, 4.0, 6.0):
        seq = make_sequence("planes", seed=0, noise_sigma=0.005, frames=3, pixel_motion=pm)
        cam = camera_model(K=seq.K)
        truth = seq.range_m[0]
        cells = []
        for kw in (
            dict(max_gap=1, window_sigma_px=0.0, iterations=0, pyramid_levels=1),
            dict(iterations=0, pyramid_levels=1),
            dict(pyramid_levels=1),
            dict(),
            dict(pyramid_levels=3),
        ):
            r = range_from_flow(seq.frames, cam, T_world_cam=seq.T_world_cam, **kw)
            cells.append(
                f"{fmt(float(np.nanmedian(np.abs(r.range_m - truth) / truth)))} ({100 * r.valid_fraction:.0f} %)"
            )
        d_rng, _, _ = dis_range(seq.frames, seq.K, seq.T_world_cam, with_conf=False)
        cells.append(
            f"{fmt(float(np.nanmedian(np.abs(d_rng - truth) / truth)))} ({100 * np.isfinite(d_rng).mean():.0f} %)"
        )
        print(f"| {pm:g} | " + " | ".join(cells) + " |")

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        fr = np.linspace(0.05, 0.95, 19)
        for ax, scene in zip(axes, ("planes", "spheres"), strict=True):
            for method, label in (("ours", "range from flow (ours)"), ("dis", "DIS + triangulation")):
                ys = [np.median([at_fraction(e, c, v, f) for e, c, v in curves[(scene, method)]]) for f in fr]
                ax.plot(100 * fr, 100 * np.array(ys), marker="o", label=label)
            ax.set_title(f"{scene}, noise 0.005")
            ax.set_xlabel("share of pixels kept (most confident first), %")
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
        axes[0].set_ylabel("median relative range error, %")
        axes[0].legend()
        # a quick run does not replace the published figure
        out = Path(__file__).resolve().parents[1] / ("benchmarks/out" if quick else "docs/img") / "perception_range.png"
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.tight_layout()
        fig.savefig(out, dpi=110)
        print(f"\nPlot: docs/img/{out.name}")
    except Exception as exc:  # pragma: no cover - plotting is optional
        print(f"\n(no plot: {exc})")


def speed_table(seeds: list[int], quick: bool) -> None:
    """The table of speed (1 and 2 threads, interleaved with the peer) and accuracy per method; first-call costs."""
    # Speed and accuracy per preset: accuracy on the 160x120 scenes (noise 0.005), time at a larger size.
    presets = {
        "ours default (2 pairs, window, 2-level pyramid, 1 warped step per level)": dict(),
        "ours fast (1 pair, window, 1 level, 1 warped step)": dict(max_gap=1, pyramid_levels=1),
        "closed form only (1 pair, per pixel, no warping)": dict(
            max_gap=1, window_sigma_px=0.0, iterations=0, pyramid_levels=1
        ),
    }
    peers = {"DIS medium flow + triangulation (2 pairs)": (1, 2), "DIS medium flow + triangulation (1 pair)": (1,)}
    acc_rows: dict[str, list[tuple[float, float, float]]] = {k: [] for k in list(presets) + list(peers)}
    for scene in ("planes", "spheres"):
        for seed in seeds:
            seq = make_sequence(scene, seed=seed, noise_sigma=0.005, frames=3)
            truth = seq.range_m[0]
            cam = camera_model(K=seq.K)
            for name, kw in presets.items():
                r = range_from_flow(seq.frames, cam, T_world_cam=seq.T_world_cam, **kw)
                e = np.where(r.valid, np.abs(r.range_m - truth) / truth, np.inf)
                acc_rows[name].append(
                    (r.valid_fraction, float(np.median(e[r.valid])), at_fraction(e, r.confidence, r.valid, 0.5))
                )
            for name, partners in peers.items():
                d_rng, d_conf, _ = dis_range(seq.frames, seq.K, seq.T_world_cam, partners=partners)
                ok = np.isfinite(d_rng)
                e = np.where(ok, np.abs(d_rng - truth) / truth, np.inf)
                acc_rows[name].append((float(ok.mean()), float(np.median(e[ok])), at_fraction(e, d_conf, ok, 0.5)))
    w, h = (320, 240) if quick else (640, 480)
    seq = make_sequence("spheres", seed=0, width=w, height=h, frames=3, supersample=2)
    cam = camera_model(K=seq.K)
    mp = w * h / 1e6
    ref_name = "DIS medium flow + triangulation (2 pairs)"
    threads0 = (numba.get_num_threads(), cv2.getNumThreads())
    repeats = 5 if quick else 9
    by_threads: dict[int, tuple[dict[str, list[float]], dict[str, list[float]]]] = {}
    for n_threads in (1, 2):
        numba.set_num_threads(min(n_threads, numba.config.NUMBA_NUM_THREADS))
        cv2.setNumThreads(n_threads)
        times: dict[str, list[float]] = {k: [] for k in list(presets) + list(peers)}
        flow_only: dict[str, list[float]] = {k: [] for k in peers}
        for kw in presets.values():  # warm: the kernels are compiled (or loaded) once per process
            range_from_flow(seq.frames, cam, T_world_cam=seq.T_world_cam, **kw)
        for _ in range(repeats):  # interleaved, so load changes on the shared machine hit every method alike
            for name, kw in presets.items():
                t0 = time.perf_counter()
                range_from_flow(seq.frames, cam, T_world_cam=seq.T_world_cam, **kw)
                times[name].append(time.perf_counter() - t0)
            for name, partners in peers.items():
                t0 = time.perf_counter()
                _, _, ft = dis_range(seq.frames, seq.K, seq.T_world_cam, partners=partners, with_conf=False)
                times[name].append(time.perf_counter() - t0)
                flow_only[name].append(ft)
        by_threads[n_threads] = (times, flow_only)
    numba.set_num_threads(threads0[0])
    cv2.setNumThreads(threads0[1])
    jit = first_call_costs()
    print(
        f"\n## Speed and accuracy per method (time: {w}x{h}, 3 frames, median of {repeats} interleaved runs, "
        "same run)\n"
    )
    print("Accuracy: noise 0.005, both scenes, median over scenes and seeds. The peer's time is shown with and")
    print("without its triangulation step (numpy, like ours); the ratio is against DIS + triangulation (2 pairs)")
    print("with the same number of threads.\n")
    print(
        "| method | valid | median error | error at 50 % share | 1 thread: s / MP | ratio | 2 threads: s / MP | ratio |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    md = {n: np.median(by_threads[n][0][ref_name]) / mp for n in by_threads}
    for name in list(presets) + list(peers):
        v, e, e50 = (float(np.median([row[i] for row in acc_rows[name]])) for i in range(3))
        cells = " | ".join(
            f"{np.median(by_threads[n][0][name]) / mp:.3f} | {np.median(by_threads[n][0][name]) / mp / md[n]:.2f}"
            for n in (1, 2)
        )
        print(f"| {name} | {100 * v:.1f} % | {fmt(e)} | {fmt(e50)} | {cells} |")
    for name in peers:
        cells = " | ".join(
            f"{np.median(by_threads[n][1][name]) / mp:.3f} | {np.median(by_threads[n][1][name]) / mp / md[n]:.2f}"
            for n in (1, 2)
        )
        print(f"| {name.replace(' + triangulation', '')}: flow only | | | | {cells} |")
    load = os.getloadavg()
    print(
        f"\nThreads: numba ({numba.threading_layer()} layer) for our kernels and OpenCV for our filters and warps "
        "and for the peer's DIS, set alike to 1 and to 2 (ours: at most one numba thread per "
        f"{MIN_PIXELS_PER_THREAD} pixels of a pyramid level); the peer's triangulation is numpy (single-threaded). "
        f"{os.cpu_count()} cores; load average {load[0]:.1f} after the run."
    )
    print("\nOne-off cost of a fresh process (160x120 default call; time beyond a later call), s:\n")
    print("| numba cache | import | first call | first call, CPU time |")
    print("| --- | --- | --- | --- |")
    for label, (t_import, extra, extra_cpu) in jit.items():
        print(f"| {label} | {t_import:.2f} | {extra:.2f} | {extra_cpu:.2f} |")


if __name__ == "__main__":
    main()
