"""Map-integration benchmark: freedom of threshold, accuracy against the oracle, speed against RANSAC.

Usage: ``python -m benchmarks.mapmerge [--quick]``; prints markdown tables.

1. Freedom of threshold (the paper's comparison) on seeded two-room scenes with
   clutter and repeated pillars: for each of {whole area, overlapping view field}
   x {fixed, gradual evaluation} x {fixed, variable threshold}, the ratio of the
   largest to the smallest eps0 (log grid) that still yields exactly the true
   matching; median and worst over the scenes. Two final-matching rules: the
   paper's (pairs within the threshold) and ours (chi-square gate on the
   covariances after GLS refinement; the threshold only steers the search).
2. Accuracy: error of T_a_b of the paper's pipeline (association="paper") against the oracle (the same
   factor graph, no robust kernel, on the true correspondences with the true
   covariances); also unweighted and scalar-weighted Umeyama on the truth.
3. Speed: two maps of about 500 points matched and solved (no prior), median
   time, against a brute-force all-pairs RANSAC (random triplets of A and B,
   no invariants) in the same run.
4. Varied scenes (``--part scenes``, :func:`calgraph.datasets.mapmerge_scenes.make_merge_scene`:
   four layouts, 2-4 view points, 6-40 common points, clutter, repeated rows, levelled or not,
   priors of 0.5-5 deg / 0.05-0.5 m stated sigma): success, wrong merges and the error against
   the oracle (factor graph on the true matches, no robust kernel) of the joint association
   (the default) and of the paper's association (``association="paper"``, today's main), with
   the prior (within its 3 sigma), without it, and with a prior 4-8 sigma off on one axis
   (``--scenes N`` seeds 0..N-1, default 100), and why each refused target scene was refused.
5. Speed on 500-point maps (``--part speed500``): the joint association with and without the
   prior against the paper's association in the same run.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from calgraph.datasets.mapmerge_scenes import make_merge_scene
from calgraph.datasets.mapmerge_synth import make_scene
from calgraph.estimation import errors as mm_errors
from calgraph.estimation import mapmerge as mm
from calgraph.estimation.geometry import pose_error, umeyama

COMBOS = list(itertools.product(["all", "overlap"], ["fixed", "gradual"], ["fixed", "variable"]))


def freedom_table(n_scenes: int, grid: np.ndarray) -> tuple[str, dict]:
    res: dict = {(f, c): [] for f in ("threshold", "gate") for c in COMBOS}
    for seed in tqdm(range(n_scenes), desc="freedom", file=sys.stderr):
        p = make_scene(seed, clutter=10, repeated=True)
        base = mm.MatchConfig()
        cap = mm.threshold_cap(replace(base, eps0_m=float(grid[-1])), p.map_a, p.map_b)
        H = mm.generate_hypotheses(p.map_a, p.map_b, base, cap_m=cap)
        for final in ("threshold", "gate"):
            for s, e, th in COMBOS:
                cfg = replace(base, search=s, evaluation=e, threshold=th, final=final)
                r = mm.threshold_sweep(p.map_a, p.map_b, p.true_matches, cfg, eps_grid_m=grid, hypotheses=H)
                res[(final, (s, e, th))].append(r.freedom)
    lines = [
        "| search | evaluation | threshold | paper rule: median | 10th pct | worst | scenes with 0 "
        "| covariance gate: median | 10th pct | worst | scenes with 0 | scenes >= 10 |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for c in COMBOS:
        a = np.array(res[("threshold", c)])
        g = np.array(res[("gate", c)])
        name = {"all": "whole area", "overlap": "overlapping view field"}[c[0]]
        lines.append(
            f"| {name} | {c[1]} | {c[2]} | {np.median(a):.1f} | {np.percentile(a, 10):.1f} | {a.min():.1f} "
            f"| {int(np.sum(a == 0))} | {np.median(g):.1f} | {np.percentile(g, 10):.1f} | {g.min():.1f} "
            f"| {int(np.sum(g == 0))} | {int(np.sum(g >= 10))} |"
        )
    return "\n".join(lines), res


def accuracy_table(n_scenes: int) -> str:
    rows = []
    for seed in tqdm(range(n_scenes), desc="accuracy", file=sys.stderr):
        p = make_scene(seed, clutter=10, repeated=True)
        try:
            r = mm.merge_maps(p.map_a, p.map_b, mm.MatchConfig(association="paper"))
        except Exception:  # noqa: BLE001 - a failure counts as such
            rows.append((np.nan,) * 8)
            continue
        oracle = mm.estimate_transform(p.map_a, p.map_b, p.true_matches, p.true_T_a_b, robust="none")
        a = p.map_a.points[p.true_matches[:, 0]]
        b = p.map_b.points[p.true_matches[:, 1]]
        un = umeyama(a, b).T_a_b
        Ca = p.map_a.covariances()[p.true_matches[:, 0]]
        Cb = p.map_b.covariances()[p.true_matches[:, 1]]
        w = 1.0 / (np.trace(Ca, axis1=1, axis2=2) + np.trace(Cb, axis1=1, axis2=2))
        wt = umeyama(a, b, weights=w).T_a_b
        e = [pose_error(T, p.true_T_a_b) for T in (r.T_a_b, oracle.T_a_b, un, wt)]
        rows.append((*(np.rad2deg(x[0]) for x in e), *(x[1] for x in e)))
    R = np.array(rows, dtype=float)
    merged = np.all(np.isfinite(R), axis=1)
    wrong = merged & (R[:, 0] > 1.0)  # a wrong matching: degrees, not hundredths
    ok = merged & ~wrong
    R = R[ok]
    ratio_rot = R[:, 0] / R[:, 1]
    ratio_tr = R[:, 4] / R[:, 5]
    lines = [
        f"{int(merged.sum())} of {len(ok)} scenes merged at the default settings (eps0 = 0.3 m, no prior): "
        f"{int(ok.sum())} correct, {int(wrong.sum())} wrong (rotation error > 1 deg); the other "
        f"{int((~merged).sum())} stopped with a DegenerateError "
        "(too few common points found, or an ambiguous matching). "
        "Errors below are over the correct ones.",
        "",
        "| estimate | rotation error, median [deg] | max [deg] | translation error, median [m] | max [m] |",
        "| --- | --- | --- | --- | --- |",
    ]
    for k, name in enumerate(
        [
            "ours (found matches, factor graph, Huber)",
            "oracle (true matches, factor graph)",
            "Umeyama unweighted (true matches)",
            "Umeyama scalar-weighted (true matches)",
        ]
    ):
        lines.append(
            f"| {name} | {np.median(R[:, k]):.4f} | {R[:, k].max():.4f} | {np.median(R[:, 4 + k]):.4f} | "
            f"{R[:, 4 + k].max():.4f} |"
        )
    lines += [
        "",
        f"Ratio ours / oracle: rotation median {np.median(ratio_rot):.3f} (max {ratio_rot.max():.3f}), "
        f"translation median {np.median(ratio_tr):.3f} (max {ratio_tr.max():.3f}).",
    ]
    return "\n".join(lines)


def ransac_all_pairs(p, iterations: int, eps: float, rng: np.random.Generator):
    """Brute force: random triplets of A and of B (all pairs are putative), count B points within eps."""
    from scipy.spatial import cKDTree

    a, b = p.map_a.points, p.map_b.points
    tree = cKDTree(a)
    best, best_T = -1, np.eye(4)
    batch = 500
    for s in range(0, iterations, batch):
        n = min(batch, iterations - s)
        ia = np.array([rng.choice(len(a), 3, replace=False) for _ in range(n)])
        ib = np.array([rng.choice(len(b), 3, replace=False) for _ in range(n)])
        T = mm.kabsch_batch(a[ia], b[ib])
        q = np.einsum("hij,nj->hni", T[:, :3, :3], b) + T[:, None, :3, 3]
        d, _ = tree.query(q.reshape(-1, 3), distance_upper_bound=eps)
        score = np.sum(np.isfinite(d.reshape(n, -1)), axis=1)
        k = int(np.argmax(score))
        if score[k] > best:
            best, best_T = int(score[k]), T[k]
    return best_T


def _recall(matches: np.ndarray, truth: np.ndarray) -> float:
    got = {tuple(r) for r in np.asarray(matches).reshape(-1, 2).tolist()}
    tru = {tuple(r) for r in np.asarray(truth).reshape(-1, 2).tolist()}
    return len(got & tru) / max(len(tru), 1)


def speed_table(n_scenes: int, ransac_iterations: int) -> str:
    t_ours, ok_ours, t_r, ok_r, sizes = [], [], [], [], []
    rec_ours, rec_r, err_ours, err_r = [], [], [], []
    for seed in tqdm(range(n_scenes), desc="speed", file=sys.stderr):
        p = make_scene(seed, n_points=1700, min_spacing_m=0.25, min_common=30, max_common=2000)
        sizes.append((p.map_a.n_points, p.map_b.n_points, len(p.true_matches)))
        t0 = time.perf_counter()
        try:
            r = mm.merge_maps(p.map_a, p.map_b, mm.MatchConfig(association="paper"))
            ok_ours.append(mm.is_true_matching(r.matches, p.true_matches))
            rec_ours.append(_recall(r.matches, p.true_matches))
            err_ours.append(np.rad2deg(pose_error(r.T_a_b, p.true_T_a_b)[0]))
        except Exception:  # noqa: BLE001
            ok_ours.append(False)
            rec_ours.append(0.0)
            err_ours.append(np.inf)
        t_ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        T = ransac_all_pairs(p, ransac_iterations, 0.3, np.random.default_rng(seed))
        try:
            T2, m2 = mm.matching_from_transform(p.map_a, p.map_b, T, mm.MatchConfig(), cap_m=3.0, planar=False)
            est = mm.estimate_transform(p.map_a, p.map_b, m2, T2)
            ok_r.append(mm.is_true_matching(m2, p.true_matches))
            rec_r.append(_recall(m2, p.true_matches))
            err_r.append(np.rad2deg(pose_error(est.T_a_b, p.true_T_a_b)[0]))
        except Exception:  # noqa: BLE001
            ok_r.append(False)
            rec_r.append(0.0)
            err_r.append(np.inf)
        t_r.append(time.perf_counter() - t0)
    S = np.array(sizes)
    lines = [
        f"Maps of {int(np.median(S[:, 0]))} and {int(np.median(S[:, 1]))} points (median), "
        f"{int(np.median(S[:, 2]))} common; {n_scenes} scenes, no prior.",
        "",
        "| method | median time [s] | exactly the true matching | true pairs found (median) "
        "| rotation error, median [deg] |",
        "| --- | --- | --- | --- | --- |",
        f"| ours (view-field search, invariant-pruned triplets, factor graph) | {np.median(t_ours):.2f} | "
        f"{sum(ok_ours)}/{n_scenes} | {np.median(rec_ours):.3f} | {np.median(err_ours):.4f} |",
        f"| brute-force all-pairs RANSAC, {ransac_iterations} iterations, + same gate and factor graph | "
        f"{np.median(t_r):.2f} | {sum(ok_r)}/{n_scenes} | {np.median(rec_r):.3f} | {np.median(err_r):.4f} |",
        "",
        f"Time ratio RANSAC / ours: {np.median(t_r) / np.median(t_ours):.2f}.",
    ]
    return "\n".join(lines)


_FAIL_REASONS: dict = {}


def _reason(msg: str) -> str:
    """A short class of a refusal's message."""
    if "another transform" in msg:
        return "rival"
    if "only" in msg and "overlapping view field are matched" in msg:
        return "share"
    if "too few common points" in msg:
        return "too few"
    if "sigma from the prior" in msg:
        return "prior"
    if "chi-square" in msg:
        return "fit"
    return "other"


def _run(p, assoc: str, prior: bool):
    """(outcome, time s, rot ratio, trans ratio): outcome "ok", "wrong" or "fail" against the oracle."""
    cfg = mm.MatchConfig(association=assoc, gravity_aligned=p.gravity_aligned)
    t0 = time.perf_counter()
    try:
        r = mm.merge_maps(
            p.map_a,
            p.map_b,
            cfg,
            prior_T_a_b=p.prior_T_a_b if prior else None,
            prior_cov=p.prior_cov if prior else None,
        )
    except mm_errors.DegenerateError as ex:
        _FAIL_REASONS[id(p)] = str(ex)
        return "fail", time.perf_counter() - t0, np.nan, np.nan
    dt = time.perf_counter() - t0
    orc = mm.estimate_transform(p.map_a, p.map_b, p.true_matches, p.true_T_a_b, robust="none")
    e, eo = pose_error(r.T_a_b, p.true_T_a_b), pose_error(orc.T_a_b, p.true_T_a_b)
    # wrong: further from the truth than 6 sigma of the oracle (plus 1 deg / 5 cm)
    wrong = e[0] > np.deg2rad(1.0 + 6 * orc.sigma_rot_deg) or e[1] > 0.05 + 6 * np.sqrt(3) * orc.sigma_trans_m
    return ("wrong" if wrong else "ok"), dt, e[0] / max(eo[0], 1e-12), e[1] / max(eo[1], 1e-12)


def scenes_table(n_scenes: int, with_paper: bool) -> str:
    conds = [("joint", "prior"), ("joint", "none"), ("joint", "outlier")]
    if with_paper:
        conds += [("paper", "prior"), ("paper", "none")]
    rows: dict = {c: [] for c in conds}
    fails: dict = {c: [] for c in conds}
    for seed in tqdm(range(n_scenes), desc="scenes", file=sys.stderr):
        sc = make_merge_scene(seed)
        bad = make_merge_scene(seed, prior_outlier=True)
        for assoc, kind in conds:
            p = bad.pair if kind == "outlier" else sc.pair
            _FAIL_REASONS.pop(id(p), None)
            res = _run(p, assoc, kind != "none")
            rows[(assoc, kind)].append((sc.n_common, *res))
            if res[0] == "fail":
                fails[(assoc, kind)].append(
                    (
                        seed,
                        sc.params["layout"],
                        "4dof" if p.gravity_aligned else "6dof",
                        sc.n_common,
                        _reason(_FAIL_REASONS.get(id(p), "")),
                    )
                )
    lines = [
        "| association | prior | scenes | target scenes (common points) | merged correctly in target | "
        "wrong merges (all scenes) | within 1.05x oracle (rot and trans) | ratio to oracle, max | median time [s] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for assoc, kind in conds:
        R = rows[(assoc, kind)]
        need = 6 if kind == "prior" else 10
        tgt = [r for r in R if r[0] >= need]
        ok_t = sum(r[1] == "ok" for r in tgt)
        wrong = sum(r[1] == "wrong" for r in R)
        ok = [r for r in R if r[1] == "ok"]
        within = sum(max(r[3], r[4]) <= 1.05 for r in ok)
        worst = max((max(r[3], r[4]) for r in ok), default=np.nan)
        prior_name = {"prior": "within 3 sigma", "none": "none", "outlier": "4-8 sigma off"}[kind]
        lines.append(
            f"| {assoc} | {prior_name} | {len(R)} | {len(tgt)} (>= {need}) | {ok_t}/{len(tgt)} "
            f"({100 * ok_t / max(len(tgt), 1):.1f} %) | {wrong} | {within}/{len(ok)} | {worst:.3f} | "
            f"{np.median([r[2] for r in R]):.2f} |"
        )
    lines += [
        "",
        "Refusals in the target scenes (seed, layout, mode, common points, why: share = the best "
        "hypothesis explains under half its overlap, rival = an incompatible one matches nearly as many, "
        "too few = under the minimum of common points, prior = too far from the prior):",
        "",
    ]
    for assoc, kind in conds:
        need = 6 if kind == "prior" else 10
        f = [x for x in fails[(assoc, kind)] if x[3] >= need]
        if kind == "outlier":  # refusing is what this row should do: how often for which reason
            why = sorted({e for *_x, e in f})
            lines.append(
                f"- {assoc} / {kind}: " + (", ".join(f"{sum(x[4] == w for x in f)} {w}" for w in why) or "none")
            )
            continue
        lines.append(f"- {assoc} / {kind}: " + (", ".join(f"{a} {b} {c} {d} {e}" for a, b, c, d, e in f) or "none"))
    return "\n".join(lines)


def speed500_table(n_scenes: int) -> str:
    scenes = []
    seed = 0
    while len(scenes) < n_scenes and seed < 400:
        sc = make_merge_scene(seed, layout="hall", density=30.0, n_views=4, n_common=40)
        if all(450 <= m.n_points <= 550 for m in (sc.pair.map_a, sc.pair.map_b)):
            scenes.append(sc)
        seed += 1
    res: dict = {}
    _run(make_merge_scene(1).pair, "joint", True)  # warm up: imports (scipy.stats, gtsam) out of the timing
    for assoc, kind in (("joint", "prior"), ("joint", "none"), ("paper", "prior"), ("paper", "none")):
        out = [_run(sc.pair, assoc, kind == "prior") for sc in tqdm(scenes, desc=f"{assoc}/{kind}", file=sys.stderr)]
        res[(assoc, kind)] = out
    sizes = [(sc.pair.map_a.n_points, sc.pair.map_b.n_points) for sc in scenes]
    lines = [
        f"{len(scenes)} hall scenes, maps of {sizes} points, 40 common points.",
        "",
        "| association | prior | median time [s] | correct merges | time ratio paper / joint |",
        "| --- | --- | --- | --- | --- |",
    ]
    for assoc, kind in res:
        t = np.median([r[1] for r in res[(assoc, kind)]])
        tj = np.median([r[1] for r in res[("joint", kind)]])
        ok = sum(r[0] == "ok" for r in res[(assoc, kind)])
        lines.append(f"| {assoc} | {kind} | {t:.3f} | {ok}/{len(scenes)} | {t / tj:.1f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer scenes")
    ap.add_argument(
        "--part",
        choices=["all", "freedom", "accuracy", "speed", "scenes", "speed500"],
        default="all",
        help="which table",
    )
    ap.add_argument("--scenes", type=int, default=None, help="varied scenes: how many (default 100, 12 quick)")
    ap.add_argument("--with-paper", action="store_true", help="varied scenes: also the paper's association (slow)")
    args = ap.parse_args()
    n = 8 if args.quick else 50
    grid = np.geomspace(0.01, 5.0, 28)
    if args.part in ("all", "freedom"):
        print(f"### Freedom of threshold ({n} scenes, eps0 grid: 28 log-spaced values 0.01..5 m)\n")
        table, _ = freedom_table(n, grid)
        print(table, flush=True)
    if args.part in ("all", "accuracy"):
        print(f"\n### Accuracy against the oracle ({n} scenes)\n")
        print(accuracy_table(n), flush=True)
    if args.part in ("all", "speed"):
        ns = 2 if args.quick else 5
        print("\n### Speed (two maps of about 500 points)\n")
        print(speed_table(ns, 4000 if args.quick else 20000), flush=True)
    if args.part in ("all", "scenes"):
        n_sc = args.scenes or (12 if args.quick else 100)
        print(f"\n### Varied scenes ({n_sc} scenes of datasets.mapmerge_scenes)\n")
        print(scenes_table(n_sc, with_paper=args.with_paper), flush=True)
    if args.part in ("all", "speed500"):
        print("\n### Speed on 500-point maps\n")
        print(speed500_table(2 if args.quick else 3), flush=True)


if __name__ == "__main__":
    main()
