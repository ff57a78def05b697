"""Planning benchmark: V*GRAPH vs VGRAPH/Dijkstra vs A* on the full graph vs pyvisgraph and extremitypathfinder;
E*GRAPH vs a fine space-time grid.

Run: ``nice -n 10 /work/venv/bin/python benchmarks/planning.py [--quick]``. Prints markdown tables.

Static part: seeded random maps (half convex, half non-convex polygons) with 50 and 200
obstacles, a disc robot of radius 0.2 m (obstacles inflated with mitre joins; the peers get the
same inflated polygons). Every V*GRAPH length is checked against VGRAPH/Dijkstra (1e-9 relative)
and every path against GEOS. Moving part: seeded scenes of 5-50 translating polygons; every
E*GRAPH path is checked by dense time sampling (GEOS point-in-polygon every 1 ms), and its
arrival time compared with an earliest-arrival search on a fine space-time grid.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from calgraph.datasets.planning_synth import random_map, random_moving_scene, random_queries
from calgraph.planning.estar import plan_moving
from calgraph.planning.geometry import inflate
from calgraph.planning.problem import MovingObstacle, MovingProblem, obstacle_map, problem_from_dict
from calgraph.planning.verify import moving_path_collisions, static_path_collisions
from calgraph.planning.vgraph import VisibilityGraph
from calgraph.planning.vstar import VStarPlanner

ROOT = Path(__file__).resolve().parents[1]

RADIUS = 0.2


def _progress(it, total, desc):
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, file=sys.stderr, leave=False)


def _path_length(pts) -> float:
    p = np.asarray(pts, dtype=float)
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0


def static_benchmark(n_obstacles: int, seed: int, n_queries: int, peers: bool) -> dict:
    d = random_map(n_obstacles, seed)
    d["robot_radius"] = RADIUS
    prob = problem_from_dict(d)
    t = time.perf_counter()
    omap = obstacle_map(prob)
    t_map = time.perf_counter() - t
    grown = inflate(prob.obstacles, RADIUS)
    queries = random_queries(d, n_queries, seed + 100, margin_m=RADIUS + 0.05)
    rows: dict[str, dict] = {}

    t = time.perf_counter()
    vg = VisibilityGraph.build(omap)
    t_vg = time.perf_counter() - t
    ref_len = []
    stats: dict[str, list] = {k: [] for k in ("vgraph", "astar", "vstar_cold", "vstar_eager", "vstar_warm")}
    times: dict[str, list] = {k: [] for k in stats}
    cold = VStarPlanner(omap, cache=False)
    eager = VStarPlanner(omap, cache=False, lazy=False)
    warm = VStarPlanner(omap, cache=True)
    worst = 0.0
    bad_paths = 0
    for s, g in _progress(queries, len(queries), f"static {n_obstacles}"):
        for name, fn in (
            ("vgraph", lambda s, g: vg.plan(s, g)),
            ("astar", lambda s, g: vg.plan(s, g, astar=True)),
            ("vstar_cold", cold.plan),
            ("vstar_eager", eager.plan),
            ("vstar_warm", warm.plan),
        ):
            t = time.perf_counter()
            r = fn(s, g)
            times[name].append(time.perf_counter() - t)
            stats[name].append((r.expanded, r.visibility_tests, r.length))
            if name == "vgraph":
                ref_len.append(r.length)
                assert r.found
            else:
                worst = max(worst, abs(r.length - ref_len[-1]) / ref_len[-1])
            if name == "vstar_cold":
                bad_paths += bool(static_path_collisions(grown, r.path))
    ref = np.array(ref_len)
    builds = {"vgraph": t_vg, "astar": t_vg, "vstar_cold": t_map, "vstar_eager": t_map, "vstar_warm": t_map}
    for name in stats:
        a = np.array(stats[name])
        rows[name] = {
            "build_s": builds[name],
            "query_ms": 1e3 * float(np.median(times[name])),
            "expanded": float(np.median(a[:, 0])),
            "tests": float(np.median(a[:, 1])),
            "max_rel": float(np.max(np.abs(a[:, 2] - ref) / ref)),
        }
    if peers:
        polys = [np.asarray(p.exterior.coords)[:-1] for p in omap.polygons]
        assert all(len(p.interiors) == 0 for p in omap.polygons), "peers need hole-free obstacles"
        try:
            import pyvisgraph as pvg

            t = time.perf_counter()
            graph = pvg.VisGraph()
            graph.build([[pvg.Point(float(x), float(y)) for x, y in P] for P in polys], workers=1, status=False)
            t_build = time.perf_counter() - t
            qt, lens = [], []
            for s, g in _progress(queries, len(queries), "pyvisgraph"):
                t = time.perf_counter()
                path = graph.shortest_path(pvg.Point(*s), pvg.Point(*g))
                qt.append(time.perf_counter() - t)
                lens.append(_path_length([[p.x, p.y] for p in path]))
            rel = np.abs(np.array(lens) - ref) / ref
            rows["pyvisgraph"] = {
                "build_s": t_build,
                "query_ms": 1e3 * float(np.median(qt)),
                "expanded": float("nan"),
                "tests": float("nan"),
                "max_rel": float(rel.max()),
                "n_diff": int((rel > 1e-9).sum()),
            }
        except ImportError as exc:
            rows["pyvisgraph"] = {"error": str(exc)}
        try:
            import warnings

            from extremitypathfinder import PolygonEnvironment

            allv = np.vstack(polys)
            lo, hi = allv.min(0) - 5, allv.max(0) + 5
            boundary = [(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])]
            env = PolygonEnvironment()
            t = time.perf_counter()
            env.store(boundary, [[tuple(map(float, v)) for v in P[::-1]] for P in polys], validate=False)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                env.prepare()
            t_build = time.perf_counter() - t
            qt, lens = [], []
            for s, g in _progress(queries, len(queries), "extremitypathfinder"):
                t = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    path, length = env.find_shortest_path(tuple(s), tuple(g))
                qt.append(time.perf_counter() - t)
                lens.append(float(length))
            rel = np.abs(np.array(lens) - ref) / ref
            rows["extremitypathfinder"] = {
                "build_s": t_build,
                "query_ms": 1e3 * float(np.median(qt)),
                "expanded": float("nan"),
                "tests": float("nan"),
                "max_rel": float(rel.max()),
                "n_diff": int((rel > 1e-9).sum()),
            }
        except ImportError as exc:
            rows["extremitypathfinder"] = {"error": str(exc)}
    return {
        "n_obstacles": n_obstacles,
        "n_vertices": omap.n_vertices,
        "n_edges": vg.n_edges,
        "build_tests": vg.build_tests,
        "queries": len(queries),
        "worst_rel": worst,
        "bad_paths": bad_paths,
        "rows": rows,
        "map": d,
        "omap": omap,
        "example": (queries[0], cold.plan(*queries[0])),
    }


def grid_reference(prob: MovingProblem, grown: list[MovingObstacle], h: float, R: int, t_max: float) -> float:
    """Earliest arrival on a space-time grid: cells of h metres, steps of dt = R h / v seconds, moves to any
    cell within R cells (or staying). A cell is blocked during a step when its centre lies in the convex hull
    swept by an obstacle over the step. Returns the arrival time (inf if not reached by t_max)."""
    from matplotlib.path import Path as MplPath
    from scipy.ndimage import binary_dilation
    from shapely import MultiPoint

    v = prob.speed
    dt = R * h / v
    allv = np.vstack([np.asarray(o.polygon.exterior.coords) for o in grown] + [prob.start[None], prob.goal[None]])
    lo = np.minimum(allv.min(0), 0.0) - 2.0
    hi = allv.max(0) + 2.0
    nx, ny = (np.ceil((hi - lo) / h)).astype(int) + 1
    xs = lo[0] + h * np.arange(nx)
    ys = lo[1] + h * np.arange(ny)
    ker_r = np.arange(-R, R + 1)
    kernel = (ker_r[:, None] ** 2 + ker_r[None, :] ** 2) <= R * R

    def cell(p):
        return int(round((p[0] - lo[0]) / h)), int(round((p[1] - lo[1]) / h))

    si, sj = cell(prob.start)
    gi, gj = cell(prob.goal)
    reach = np.zeros((nx, ny), dtype=bool)
    reach[si, sj] = True
    k = 0
    while k * dt < t_max:
        t0, t1 = k * dt, (k + 1) * dt
        blocked = np.zeros((nx, ny), dtype=bool)
        for o in grown:
            ts = [t0, t1, *[b for b in o.times if t0 < b < t1]]
            pts = np.vstack([o.polygon_at(float(t)) for t in ts])
            hull = np.asarray(MultiPoint(pts).convex_hull.exterior.coords)
            a = np.clip(np.floor((hull.min(0) - lo) / h).astype(int), 0, [nx - 1, ny - 1])
            b = np.clip(np.ceil((hull.max(0) - lo) / h).astype(int), 0, [nx - 1, ny - 1])
            X, Y = np.meshgrid(xs[a[0] : b[0] + 1], ys[a[1] : b[1] + 1], indexing="ij")
            inside = MplPath(hull).contains_points(np.stack([X.ravel(), Y.ravel()], 1)).reshape(X.shape)
            blocked[a[0] : b[0] + 1, a[1] : b[1] + 1] |= inside
        reach = binary_dilation(reach, structure=kernel) & ~blocked
        k += 1
        if reach[gi, gj]:
            return k * dt
        if not reach.any():
            return np.inf
    return np.inf


def moving_benchmark(sizes, seeds, h: float, R: int) -> list[dict]:
    out = []
    for n in sizes:
        for seed in seeds:
            d = random_moving_scene(n, seed, extent_m=40.0, fill=0.3, max_obstacle_speed=0.9)
            d["robot_radius"] = RADIUS
            prob = problem_from_dict(d)
            t = time.perf_counter()
            r = plan_moving(prob, max_expansions=5000)
            t_plan = time.perf_counter() - t
            grown = [
                MovingObstacle(inflate([o.polygon], RADIUS)[0], o.times, o.offsets, o.final_velocity)
                for o in prob.obstacles
            ]
            hits = moving_path_collisions(grown, r.path, dt_s=1e-3) if r.found else []
            t = time.perf_counter()
            t_grid = grid_reference(prob, grown, h, R, t_max=3 * (r.arrival_time or 200.0))
            t_ref = time.perf_counter() - t
            out.append(
                {
                    "n": n,
                    "seed": seed,
                    "found": r.found,
                    "arrival": r.arrival_time,
                    "grid": t_grid,
                    "ratio": (r.arrival_time / t_grid) if r.found and np.isfinite(t_grid) else float("nan"),
                    "lb_ratio": (r.arrival_time / (np.hypot(*(prob.goal - prob.start)) / prob.speed))
                    if r.found
                    else float("nan"),
                    "expanded": r.expanded,
                    "tests": r.visibility_tests,
                    "collisions": len(hits),
                    "plan_s": t_plan,
                    "grid_s": t_ref,
                    "waits": int(np.sum(np.all(np.diff(r.path[:, :2], axis=0) == 0, axis=1))) if r.found else 0,
                }
            )
            print(f"  moving n={n} seed={seed}: {out[-1]}", file=sys.stderr, flush=True)
    return out


def plot_static(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7))
    for p in res["omap"].polygons:
        x, y = p.exterior.xy
        ax.fill(x, y, color="0.8", ec="0.4", lw=0.5)
    (s, g), r = res["example"]
    for seg in r.explored:
        ax.plot(seg[:, 0], seg[:, 1], color="tab:blue", lw=0.4, alpha=0.5)
    ax.plot(r.path[:, 0], r.path[:, 1], color="tab:orange", lw=2)
    ax.plot(*s, "go")
    ax.plot(*g, "rs")
    ax.set_aspect("equal")
    ax.set_title(
        f"V*GRAPH, {res['n_obstacles']} obstacles: {r.expanded} expanded, {r.visibility_tests} visibility tests"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one map per size, 100 queries; 3 scenes per size")
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--part", choices=["all", "static", "moving"], default="all")
    args = ap.parse_args()
    if args.part in ("all", "static"):
        run_static(args)
    if args.part in ("all", "moving"):
        run_moving(args)


def run_static(args: argparse.Namespace) -> None:
    n_maps = 1 if args.quick else 2
    n_queries = 100 if args.quick else 150
    static = [static_benchmark(n, seed, n_queries, not args.no_peers) for n in (50, 200) for seed in range(n_maps)]
    # a quick run does not replace the published figure
    plot_static(static[-1], ROOT / ("benchmarks/out" if args.quick else "docs/img") / "planning_vstar.png")

    print(f"### Static maps (robot radius {RADIUS} m, mitre inflation; {n_queries} queries per map)\n")
    print(
        "| obstacles | vertices | VG edges | queries | max rel. diff V*GRAPH vs Dijkstra | paths entering obstacles |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for s in static:
        print(
            f"| {s['n_obstacles']} | {s['n_vertices']} | {s['n_edges']} | {s['queries']} | "
            f"{s['worst_rel']:.1e} | {s['bad_paths']} |"
        )
    print()
    names = {
        "vgraph": "VGRAPH (full graph + Dijkstra)",
        "astar": "A* on the full graph",
        "vstar_eager": "V*GRAPH, eager tests (paper)",
        "vstar_cold": "V*GRAPH, lazy tests, no cache",
        "vstar_warm": "V*GRAPH, lazy tests, memo across queries",
        "pyvisgraph": "pyvisgraph 0.2.1",
        "extremitypathfinder": "extremitypathfinder 2.7.2",
    }
    for s in static:
        print(
            f"**{s['n_obstacles']} obstacles** ({s['n_vertices']} vertices; VGRAPH build ran "
            f"{s['build_tests']} segment tests)\n"
        )
        print(
            "| planner | build s | median query ms | median expanded | median visibility tests | max rel. length diff |"
        )
        print("| --- | --- | --- | --- | --- | --- |")
        for k, label in names.items():
            row = s["rows"].get(k)
            if row is None:
                continue
            if "error" in row:
                print(f"| {label} | not installed: {row['error']} | | | | |")
                continue
            e = "-" if np.isnan(row["expanded"]) else f"{row['expanded']:.0f}"
            te = "-" if np.isnan(row["tests"]) else f"{row['tests']:.0f}"
            diff = f"{row['max_rel']:.1e}" + (f" ({row['n_diff']} > 1e-9)" if "n_diff" in row else "")
            print(f"| {label} | {row['build_s']:.2f} | {row['query_ms']:.1f} | {e} | {te} | {diff} |")
        r = s["rows"]
        for peer in ("pyvisgraph", "extremitypathfinder"):
            if peer in r and "error" not in r[peer]:
                print(
                    f"\nquery speed-up over {peer}: cold {r[peer]['query_ms'] / r['vstar_cold']['query_ms']:.1f}x, "
                    f"warm {r[peer]['query_ms'] / r['vstar_warm']['query_ms']:.1f}x; build (index only) "
                    f"{r[peer]['build_s'] / r['vstar_cold']['build_s']:.0f}x faster"
                )
        print()


def run_moving(args: argparse.Namespace) -> None:
    seeds = range(3) if args.quick else range(6)
    moving = moving_benchmark((5, 10, 20, 50), seeds, h=0.1, R=3)
    print(
        "### Moving obstacles (E*GRAPH; 40 m x 40 m scenes, obstacles up to 0.9 m/s, robot 1 m/s, "
        "radius 0.2 m, waiting allowed)\n"
    )
    print(
        "Grid reference: 0.1 m cells, moves within 3 cells per 0.3 s step (or stay), a cell blocked during a "
        "step if its centre is inside the obstacle's swept hull.\n"
    )
    print(
        "| moving obstacles | scenes | E* found | grid reached | collisions (1 ms sampling) | median arrival s | "
        "median E*/grid | max E*/grid | max E*/straight-line time | median expanded | median leg tests | "
        "median plan s | median grid s |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for n in sorted({m["n"] for m in moving}):
        ms = [m for m in moving if m["n"] == n]
        fnd = [m for m in ms if m["found"]]
        ratios = np.array([m["ratio"] for m in fnd])
        print(
            f"| {n} | {len(ms)} | {len(fnd)} | {sum(np.isfinite(m['grid']) for m in ms)} | "
            f"{sum(m['collisions'] for m in ms)} | "
            f"{np.median([m['arrival'] for m in fnd]):.2f} | {np.nanmedian(ratios):.4f} | {np.nanmax(ratios):.4f} | "
            f"{np.nanmax([m['lb_ratio'] for m in fnd]):.4f} | "
            f"{np.median([m['expanded'] for m in ms]):.0f} | {np.median([m['tests'] for m in ms]):.0f} | "
            f"{np.median([m['plan_s'] for m in ms]):.2f} | {np.median([m['grid_s'] for m in ms]):.1f} |"
        )


if __name__ == "__main__":
    main()
