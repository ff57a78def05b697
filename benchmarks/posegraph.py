"""Pose-graph benchmark: published optima + certificates, pipeline overhead vs plain gtsam, GNC robustness.

Run: ``nice -n 10 python -m benchmarks.posegraph [--quick]``; prints markdown tables.

1. Optima: every pose graph in ``../shared/datasets/posegraph`` and the gtsam-shipped ones, solved
   with SE-Sync weights (chordal init, LM); the SE-Sync objective against the published optimum
   (Rosen et al. 2019, Tables 1-2) to 4 significant digits, and the certificate's verdict.
2. Overhead: our whole pipeline (parse, initial estimate, build, LM) against a plain script
   (``gtsam.readG2o`` + LM with the same tolerances) on the same file in the same run; ratio of
   medians. Parse rate (edges/s) of our reader beside ``gtsam.readG2o``.
3. Robustness: 10% seeded random wrong loop closures added to manhattan and intel; GNC solution
   against the clean least-squares solution (mean position difference / trajectory extent) and
   precision/recall of the flagged edges.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gtsam
import numpy as np

from calgraph.datasets.gtsam_data import gtsam_data_dir, shared_posegraph_dir
from calgraph.datasets.posegraph_io import read_g2o, read_posegraph
from calgraph.estimation.posegraph import PoseGraph, certify, polish_and_certify, solve_and_certify, solve_posegraph

PUBLISHED = {"manhattan": 6.432e3, "CSAIL": 3.170e1, "intel": 5.235e1, "sphere2500": 1.687e3}
SHIPPED = [
    "pose2example.txt",
    "noisyToyGraph.txt",
    "pose3example.txt",
    "pose3example-grid.txt",
    "pose3example-offdiagonal.txt",
    "Klaus3.g2o",
    "w100.graph",
    "sphere2500.txt",
]
SHARED = [
    "CSAIL",
    "MIT",
    "intel",
    "manhattan",
    "kitti_00",
    "tinyGrid3D",
    "smallGrid3D",
    "sphere2500",
    "sphere_bignoise_vertex3",
]


def sig4(x: float) -> str:
    return f"{x:.4g}"


def optima(quick: bool) -> str:
    rows = [
        "| graph | dim | poses | edges | init | iterations | SE-Sync f | published f* | 4-digit match "
        "| certified | duality gap | solve s | certify (+ polish, retry) s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    files: list[tuple[str, Path]] = []
    sd = shared_posegraph_dir()
    if sd is not None:
        files += [(n, sd / f"{n}.g2o") for n in SHARED if not (quick and n in ("sphere_bignoise_vertex3",))]
    gd = gtsam_data_dir()
    if gd is not None:
        files += [(f"gtsam:{n}", gd / n) for n in SHIPPED]
    for name, path in files:
        g = read_posegraph(path)
        t0 = time.perf_counter()
        sol = solve_posegraph(g, init="chordal", weights="sesync", max_iterations=300)
        t1 = time.perf_counter()
        cert = certify(g, sol.poses)
        sol, cert = polish_and_certify(g, sol, cert, max_iterations=300)  # LM stopped short of stationarity
        t2 = time.perf_counter()
        if cert.certified is not True:  # the library's retry: Shonan initialisation
            sol, cert = solve_and_certify(g, init="shonan", max_iterations=300)
            t2 = time.perf_counter()
        verdict = {True: "yes", False: "**no**", None: "undecided"}[cert.certified]
        gap = f"{cert.duality_gap:.2e}"
        pub = PUBLISHED.get(name)
        match = (
            "" if pub is None else ("yes" if sig4(sol.final_cost) == sig4(pub) else f"**no** ({sig4(sol.final_cost)})")
        )
        how = "" if sol.optimizer == "lm" else f" ({sol.optimizer})"
        rows.append(
            f"| {name} | {g.dim} | {len(sol.poses)} | {len(g.edges)} | {sol.init_method.split(' ')[0]} | "
            f"{sol.iterations}{how} | {sol.final_cost:.6g} | {'' if pub is None else f'{pub:.4g}'} | {match} | "
            f"{verdict} | {gap} | {t1 - t0:.2f} | {t2 - t1:.2f} |"
        )
        print(rows[-1], file=sys.stderr, flush=True)
    return "\n".join(rows)


def _lm_params() -> gtsam.LevenbergMarquardtParams:
    p = gtsam.LevenbergMarquardtParams()
    p.setMaxIterations(100)
    p.setRelativeErrorTol(1e-10)
    p.setAbsoluteErrorTol(1e-12)
    return p


def _plain_gtsam(path: Path, is3d: bool) -> float:
    graph, initial = gtsam.readG2o(str(path), is3d)
    if is3d:
        graph.add(gtsam.PriorFactorPose3(0, initial.atPose3(0), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    else:
        graph.add(gtsam.PriorFactorPose2(0, initial.atPose2(0), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    result = gtsam.LevenbergMarquardtOptimizer(graph, initial, _lm_params()).optimize()
    return float(graph.error(result))


def _ours(path: Path) -> float:
    g = read_g2o(path)
    return solve_posegraph(g, init="file", optimizer="lm").final_cost


def overhead(quick: bool) -> str:
    sd = shared_posegraph_dir()
    if sd is None:
        return "(shared datasets missing)"
    reps = 3 if quick else 5
    rows = [
        "| graph | edges | plain gtsam s (median) | ours s (median) | ratio | final cost gtsam | final cost ours "
        "| gtsam readG2o edges/s | our reader edges/s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in ("sphere2500", "manhattan", "intel"):
        path = sd / f"{name}.g2o"
        is3d = name == "sphere2500"
        tg, to = [], []
        cg = co = float("nan")
        for _ in range(reps):  # interleaved, same run
            t = time.perf_counter()
            cg = _plain_gtsam(path, is3d)
            tg.append(time.perf_counter() - t)
            t = time.perf_counter()
            co = _ours(path)
            to.append(time.perf_counter() - t)
        pg, po = [], []
        m = 0
        for _ in range(reps + 2):
            t = time.perf_counter()
            gtsam.readG2o(str(path), is3d)
            pg.append(time.perf_counter() - t)
            t = time.perf_counter()
            m = len(read_g2o(path).edges)
            po.append(time.perf_counter() - t)
        mg, mo = statistics.median(tg), statistics.median(to)
        rows.append(
            f"| {name} | {m} | {mg:.3f} | {mo:.3f} | {mo / mg:.2f} | {cg:.8g} | {co:.8g} | "
            f"{m / statistics.median(pg):,.0f} | {m / statistics.median(po):,.0f} |"
        )
        print(rows[-1], file=sys.stderr, flush=True)
    return "\n".join(rows)


def corrupt(g: PoseGraph, fraction: float, seed: int) -> tuple[PoseGraph, set[int]]:
    """Add ``fraction * edges`` random wrong loop closures.

    Each joins a random vertex pair with a uniformly random pose, weighted by a random existing edge's information.
    """
    rng = np.random.default_rng(seed)
    ids = g.vertex_ids()
    h = PoseGraph(g.dim, dict(g.poses), list(g.edges), set(g.fixed))
    existing = {(min(e.i, e.j), max(e.i, e.j)) for e in g.edges}
    planted: set[int] = set()
    while len(planted) < round(fraction * len(g.edges)):
        a, b = sorted(ids[k] for k in rng.choice(len(ids), 2, replace=False))
        if b - a < 2 or (a, b) in existing:
            continue
        existing.add((a, b))
        info = g.edges[int(rng.integers(len(g.edges)))].information
        planted.add(len(h.edges))
        h.add_edge(a, b, [*rng.uniform(-10, 10, 2), rng.uniform(-np.pi, np.pi)], info)
    return h, planted


def robustness(quick: bool) -> str:
    sd = shared_posegraph_dir()
    if sd is None:
        return "(shared datasets missing)"
    rows = [
        "| graph | edges | wrong closures added | plain LS deviation | GNC deviation | precision | recall | GNC s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    plots = []
    for name in ("intel", "manhattan"):
        g = read_g2o(sd / f"{name}.g2o")
        clean = solve_posegraph(g, init="chordal")
        h, planted = corrupt(g, 0.10, seed=0)
        ids = sorted(clean.poses)
        C = np.stack([clean.poses[v][:2] for v in ids])
        extent = float(np.linalg.norm(C.max(0) - C.min(0)))

        def dev(poses: dict[int, np.ndarray], C: np.ndarray = C, extent: float = extent, ids: list[int] = ids) -> float:
            P = np.stack([poses[v][:2] for v in ids])
            return float(np.linalg.norm(P - C, axis=1).mean() / extent)

        ls = solve_posegraph(h, init="odometry")
        t = time.perf_counter()
        sol = solve_posegraph(h, init="odometry", robust="gnc")
        dt = time.perf_counter() - t
        flagged = set(np.flatnonzero(~sol.inliers).tolist())
        tp = len(flagged & planted)
        prec = tp / max(len(flagged), 1)
        rec = tp / len(planted)
        rows.append(
            f"| {name} | {len(g.edges)} | {len(planted)} | {100 * dev(ls.poses):.2f}% | {100 * dev(sol.poses):.4f}% | "
            f"{prec:.3f} | {rec:.3f} | {dt:.1f} |"
        )
        print(rows[-1], file=sys.stderr, flush=True)
        plots.append((name, C, np.stack([ls.poses[v][:2] for v in ids]), np.stack([sol.poses[v][:2] for v in ids])))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, len(plots), figsize=(6 * len(plots), 5))
        for ax, (name, C, L, G) in zip(np.atleast_1d(axes), plots, strict=True):
            ax.plot(L[:, 0], L[:, 1], color="0.7", lw=0.6, label="least squares with 10% wrong closures")
            ax.plot(C[:, 0], C[:, 1], color="tab:blue", lw=1.5, label="clean least squares")
            ax.plot(G[:, 0], G[:, 1], color="tab:orange", lw=0.8, ls="--", label="GNC with 10% wrong closures")
            ax.set_title(name)
            ax.set_aspect("equal")
        np.atleast_1d(axes)[0].legend(loc="best", fontsize=8)
        # a quick run does not replace the published figure
        out = Path(__file__).resolve().parents[1] / ("benchmarks/out" if quick else "docs/img") / "posegraph_gnc.png"
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=110, bbox_inches="tight")
    except Exception as exc:  # noqa: BLE001  (the figure is optional)
        print(f"figure not written: {exc}", file=sys.stderr)
    return "\n".join(rows)


FILES_READ_GTSAM = [
    "Klaus3.g2o",
    "cityTrees_reduced_1k.g2o",
    "edge_se3_trackxyz_example.g2o",
    "edge_se3_trackxyz_missing_vertex.g2o",
    "edge_se3_trackxyz_nonidentity_offset.g2o",
    "edge_se3_trackxyz_zero_range.g2o",
    "example.graph",
    "example_with_vertices.g2o",
    "known_landmark_localization_20.g2o",
    "known_landmark_localization_3.g2o",
    "sphere_smallnoise.graph",
    "toyExample.g2o",
    "victoriaPark_reduced_1k.g2o",
    "w100.graph",
    "w10000.graph",
    "w100_30.g2o",
    "noisyToyGraph.txt",
    "pose2example.txt",
    "pose3example.txt",
    "pose3example-grid.txt",
    "pose3example-offdiagonal.txt",
    "pose3Localizationexample.txt",
    "simpleGraph10gradIter.txt",
    "sphere2500.txt",
    "sphere2500_groundtruth.txt",
    "victoria_park.txt",
    "w20000.txt",
    "T1_city10000_04.txt",
]


def files_read() -> str:
    """The per-tag table of every g2o/TORO file of gtsam's Data/ folder and ../shared/datasets/posegraph."""
    from collections import Counter

    from calgraph.estimation.errors import InputError

    rows = [
        "| file | read (lines per tag) | unknown (warned) | outcome |",
        "|---|---|---|---|",
    ]
    files: list[tuple[str, Path]] = []
    gd = gtsam_data_dir()
    if gd is not None:
        files += [(f"gtsam Data/{n}", gd / n) for n in FILES_READ_GTSAM]
    sd = shared_posegraph_dir()
    if sd is not None:
        files += [(f"shared posegraph/{f.name}", f) for f in sorted(sd.glob("*.g2o"))]
    for label, path in files:
        with open(path, encoding="utf-8", errors="replace") as fh:
            tags = Counter(line.split(None, 1)[0] for line in fh if line.strip() and not line.startswith("#"))
        try:
            g = read_posegraph(path)
        except InputError as exc:
            read = ", ".join(f"{t} {n}" for t, n in sorted(tags.items()))
            rows.append(f"| {label} | {read} | - | error: {exc.message} |")
            continue
        unknown = g.unknown_tags()
        read = ", ".join(f"{t} {n}" for t, n in sorted(tags.items()) if t not in unknown)
        unk = ", ".join(f"{t} {n}" for t, n in sorted(unknown.items())) or "-"
        notes = [f"{g.dim}-D, {len(g.vertex_ids())} poses, {len(g.edges)} edges"]
        if g.landmark_ids():
            notes.append(f"{len(g.landmark_ids())} landmarks, {len(g.observations)} observations")
        if g.priors:
            notes.append(f"{len(g.priors)} pose priors")
        if g.edge2_g2o_order:
            notes.append(f"{g.edge2_g2o_order} EDGE2 in g2o order")
        if g.hypotheses_dropped:
            notes.append(f"multi-hypothesis EDGE2: first read, {g.hypotheses_dropped} alternatives not")
        if not (g.edges or g.observations or g.priors):
            notes.append("no measurements (nothing to solve)")
        rows.append(f"| {label} | {read} | {unk} | loads: {'; '.join(notes)} |")
        print(rows[-1], file=sys.stderr, flush=True)
    return "\n".join(rows)


ONE_THREAD = {"SESYNC_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _sesync_binary() -> Path | None:
    """The C++ SE-Sync peer: ``$SESYNC_BIN``, else ``build/sesync/build/bin/SE-Sync`` in the repository (built by
    ``../shared/peers/se-sync/build.sh build/sesync``)."""
    env = os.environ.get("SESYNC_BIN")
    p = Path(env) if env else Path(__file__).resolve().parents[1] / "build/sesync/build/bin/SE-Sync"
    return p if p.is_file() else None


def speed(quick: bool) -> str:
    """Whole process, 1 thread, same run: ``calgraph posegraph --certify`` against C++ SE-Sync, every shared file."""
    sd = shared_posegraph_dir()
    peer = _sesync_binary()
    if sd is None or peer is None:
        return "(shared datasets or the SE-Sync peer missing; see ../shared/peers/se-sync/README.md)"
    reps = 3 if quick else 5
    env = {**os.environ, **ONE_THREAD}
    rows = [
        "| file | poses | edges | SE-Sync s | calgraph s | ratio | calgraph in-job s | start-up + exit s "
        "| f SE-Sync | f calgraph | rel. diff | both certified |",
        "| --- | --: | --: | --: | --: | --: | --: | --: | --: | --: | --: | --- |",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        for path in sorted(sd.glob("*.g2o")):
            tp, to, tj = [], [], []
            fp = fo = float("nan")
            ok_p = ok_o = True
            out: dict = {}
            for _ in range(reps):  # interleaved, so that the load of the machine hits both alike
                t = time.perf_counter()
                r = subprocess.run([str(peer), str(path)], capture_output=True, text=True, env=env, check=False)
                tp.append(time.perf_counter() - t)
                m = re.search(r"RESULT_FULLPREC Fxhat=(\S+)", r.stdout)
                fp = float(m.group(1)) if m else float("nan")
                ok_p &= "Found global optimum" in r.stdout or "status=0" in r.stdout
                cmd = [sys.executable, "-m", "calgraph", "posegraph", "--input", str(path), "--certify", "--json"]
                cmd += ["--quiet", "--out", str(Path(tmp) / "x.rrd")]
                t = time.perf_counter()
                r = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
                to.append(time.perf_counter() - t)
                out = json.loads(r.stdout) if r.stdout.strip().startswith("{") else {}
                fo = float(out.get("final_cost", float("nan")))
                ok_o &= out.get("certified") is True
                tj.append(float(out.get("time_s", float("nan"))))
            mp, mo, mj = statistics.median(tp), statistics.median(to), statistics.median(tj)
            rows.append(
                f"| {path.stem} | {out.get('poses', '')} | {out.get('edges', '')} | {mp:.2f} | {mo:.2f} | "
                f"{mo / mp:.1f} | {mj:.2f} | {mo - mj:.2f} | {fp:.10g} | {fo:.10g} | {abs(fo - fp) / abs(fp):.1e} | "
                f"{'yes' if ok_p and ok_o else '**no**'} |"
            )
            print(rows[-1], file=sys.stderr, flush=True)
    return "\n".join(rows)


def _wall(cmd: list[str], env: dict[str, str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    return time.perf_counter() - t


def startup(quick: bool) -> str:
    """Where a small ``calgraph posegraph --certify`` process spends its time: the interpreter, each import
    of the run by itself (a fresh process each), ``--help``, and the whole run against its in-job time."""
    sd = shared_posegraph_dir()
    reps = 3 if quick else 5
    env = {**os.environ, **ONE_THREAD}
    py = sys.executable
    probes = [
        ("python -c pass", [py, "-c", "pass"]),
        ("import numpy", [py, "-c", "import numpy"]),
        ("import scipy.sparse.linalg", [py, "-c", "import scipy.sparse.linalg"]),
        ("import gtsam (not imported by the Newton path)", [py, "-c", "import gtsam"]),
        ("import rerun", [py, "-c", "import rerun"]),
        ("import calgraph.datasets (the registry: every generator)", [py, "-c", "import calgraph.datasets"]),
        (
            "import the job (calgraph.estimation.jobs.posegraph)",
            [py, "-c", "import calgraph.estimation.jobs.posegraph"],
        ),
        ("calgraph posegraph --help", [py, "-m", "calgraph", "posegraph", "--help"]),
    ]
    rows = ["| process | median s |", "| --- | --: |"]
    times: dict[str, list[float]] = {label: [] for label, _ in probes}
    runs: list[tuple[float, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        run = [py, "-m", "calgraph", "posegraph", "--certify", "--json", "--quiet", "--out", str(Path(tmp) / "x.rrd")]
        if sd is not None:
            run += ["--input", str(sd / "tinyGrid3D.g2o")]
        for _ in range(reps):  # interleaved
            for label, cmd in probes:
                times[label].append(_wall(cmd, env))
            t = time.perf_counter()
            r = subprocess.run(run, capture_output=True, text=True, env=env, check=True)
            runs.append((time.perf_counter() - t, float(json.loads(r.stdout)["time_s"])))
    for label, _ in probes:
        rows.append(f"| {label} | {statistics.median(times[label]):.2f} |")
    name = "tinyGrid3D" if sd is not None else "pose3example-grid"
    rows.append(
        f"| calgraph posegraph --certify, {name}: whole process | {statistics.median(r[0] for r in runs):.2f} |"
    )
    rows.append(
        f"| ... of which in the job (read, solve, certify, record) | {statistics.median(r[1] for r in runs):.2f} |"
    )
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions; skip the largest graphs")
    ap.add_argument("--only", choices=["optima", "overhead", "robustness", "files", "speed", "startup"])
    args = ap.parse_args()
    print(f"gtsam {gtsam.__version__ if hasattr(gtsam, '__version__') else '4.3'}, numpy {np.__version__}\n")
    if args.only in (None, "optima"):
        print(
            "### Published optima and certificates (SE-Sync weights, chordal init, LM; Newton polish if not "
            "stationary, Shonan retry if uncertified)\n"
        )
        print(optima(args.quick) + "\n")
    if args.only in (None, "overhead"):
        print("### Overhead: whole pipeline vs plain gtsam (readG2o + LM, same tolerances), same run\n")
        print(overhead(args.quick) + "\n")
    if args.only in (None, "speed"):
        print("### Time to a certified optimum: calgraph vs C++ SE-Sync (whole process, 1 thread, same run)\n")
        print(speed(args.quick) + "\n")
    if args.only in (None, "startup"):
        print("### Start-up of `calgraph posegraph` (fresh processes, 1 thread, interleaved, same run)\n")
        print(startup(args.quick) + "\n")
    if args.only in (None, "files"):
        print("### Files read (per tag, per file)\n")
        print(files_read() + "\n")
    if args.only in (None, "robustness"):
        print("### Robustness: 10% random wrong loop closures (seed 0), GNC (TLS) + consensus refit\n")
        print(robustness(args.quick) + "\n")


if __name__ == "__main__":
    main()
