"""Hand/eye calibration benchmark: Monte Carlo accuracy, efficiency against the Cramer-Rao bound, speed.

Prints markdown tables (pasted into docs/benchmarks.md under "## Hand/eye calibration"):

1. Full-pose measurements: median and 90th-percentile rotation (deg) and translation (mm) error
   of X for the one-stage graph (errors in variables, and with fixed hand poses), our closed
   forms, OpenCV's ``calibrateHandEye`` (5 methods) and ``calibrateRobotWorldHandEye`` (2), on the
   same seeded sessions (``datasets.handeye_synth.make_random_session``), for 10/20/50 stations
   and 4 noise levels on hand and camera poses.
2. RMSE of the one-stage estimate against the Cramer-Rao bound ``sqrt(trace(inv(F)))`` with the
   Fisher information ``F = J^T J`` of the whitened model at the true values.
3. Position-only and reprojection measurements: the graph on points / pixels against the
   same methods fed with per-station camera poses (Kabsch / PnP).
4. Real data: spread of the predicted target pose in the base frame (needs a real hand/eye
   dataset registered in ``datasets``).
5. Speed: median wall time of a 20-station one-stage solve and the ratio to OpenCV's fastest
   method in the same run (``--speed`` runs only this part: the full run's 20-station pose cells).

Usage::

    nice -n 10 python -m benchmarks.handeye            # full run
    python -m benchmarks.handeye --quick               # smoke run (a minute)
    python -m benchmarks.handeye --speed               # only the speed table (about a minute)
    python -m benchmarks.handeye --executor dask --scheduler tcp://HOST:PORT   # trials on a cluster
"""

from __future__ import annotations

import io
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # tiny matrices: threads only contend on a shared machine

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import gtsam  # noqa: E402
import numpy as np  # noqa: E402

from calgraph.datasets.handeye_synth import make_random_session  # noqa: E402
from calgraph.estimation import batch  # noqa: E402
from calgraph.estimation.errors import CalgraphError  # noqa: E402
from calgraph.estimation.files import write_atomic  # noqa: E402
from calgraph.estimation.geometry import invert_transform, pose_error  # noqa: E402
from calgraph.estimation.handeye import (  # noqa: E402
    LINEAR_METHODS,
    HandEyeData,
    HandEyeSigmas,
    calibrate,
    camera_poses_from_points,
    equation_terms,
    opencv_hand_eye,
    opencv_robot_world,
    solve_linear,
    stacked_jacobian,
)

CV_HE = ("tsai", "park", "horaud", "andreff", "daniilidis")
CV_RW = ("shah", "li")
#: (rot deg, trans mm) on hand AND camera poses; points get the same mm, pixels the px level
LEVELS = [(0.05, 0.5, 0.25), (0.1, 1.0, 0.5), (0.2, 2.0, 1.0), (0.5, 5.0, 2.0)]


def _err_deg_m(X: np.ndarray, X_true: np.ndarray) -> list[float]:
    """[rotation error in degrees, translation error in metres] of X."""
    rot_rad, trans_m = pose_error(X, X_true)
    return [float(np.degrees(rot_rad)), trans_m]


def sigmas_of(level: tuple[float, float, float]) -> HandEyeSigmas:
    rot, mm, px = level
    r = np.deg2rad(rot)
    return HandEyeSigmas(r, mm * 1e-3, r, mm * 1e-3, mm * 1e-3, px)


def estimators(kind: str) -> dict[str, Callable[[HandEyeData], np.ndarray]]:
    """Name -> function(data) -> X. ``kind`` is the graph residual; baselines always see poses."""
    out: dict[str, Callable[[HandEyeData], np.ndarray]] = {
        f"ours graph ({kind}, EIV)": lambda d: (
            calibrate(d, residual=kind, covariance=False, check_observability=False).X
        ),
    }
    if kind == "pose":
        out["ours graph (pose, fixed hands)"] = lambda d: (
            calibrate(d, errors_in_variables=False, covariance=False, check_observability=False).X
        )
    for m in LINEAR_METHODS:
        out[f"ours {m}"] = lambda d, m=m: solve_linear(d, m)[0]
    for m in CV_HE:
        out[f"OpenCV HE {m}"] = lambda d, m=m: opencv_hand_eye(d, m)
    for m in CV_RW:
        out[f"OpenCV RW {m}"] = lambda d, m=m: opencv_robot_world(d, m)[0]
    return out


def crb_traces(data: HandEyeData) -> tuple[float, float]:
    """trace of the CRB covariance of X's rotation (rad^2) and translation (m^2) at the truth."""
    assert data.truth is not None
    A_true = data.truth.T_base_hand
    X, Y = data.truth.X, data.truth.Y
    exact = replace(data, T_base_hand=A_true)
    A, _ = equation_terms(exact)
    B = np.stack([invert_transform(X) @ invert_transform(a) @ Y for a in A])
    exact = replace(exact, T_cam_target=B)
    _, J = stacked_jacobian(exact, X, Y, "pose", with_hands=True)
    cov = np.linalg.inv(J.T @ J)[:6, :6]
    return float(np.trace(cov[:3, :3])), float(np.trace(cov[3:, 3:]))


def tangent_error(X_est: np.ndarray, X_true: np.ndarray) -> np.ndarray:
    return np.asarray(gtsam.Pose3.Logmap(gtsam.Pose3(invert_transform(X_true) @ X_est)))


#: where run_cell's trials run (estimation.batch executors; set from the command line)
BATCH: dict[str, Any] = {"executor": "inprocess", "workers": 1, "scheduler": None}


def mc_trial(*, seed: int, n: int, level: list[float], kind: str, crb: bool) -> dict[str, Any]:
    """One Monte Carlo trial, a pure function of its parameters and seed (run through estimation.batch)."""
    meas = {"pose": "pose", "position": "points", "reprojection": "pixels"}[kind]
    data = make_random_session(n, sigmas=sigmas_of((level[0], level[1], level[2])), seed=seed, measurement=meas)
    assert data.truth is not None
    if kind == "position":
        data = replace(data, T_cam_target=camera_poses_from_points(data, "position"))
    out: dict[str, Any] = {}
    for name, f in estimators(kind).items():
        t0 = time.perf_counter()
        try:
            X = f(data)
        except (CalgraphError, Exception):  # noqa: BLE001 - a failed baseline is counted, not fatal
            out[name] = {"failed": True}
            continue
        out[name] = {"failed": False, "time_s": time.perf_counter() - t0, "err": _err_deg_m(X, data.truth.X)}
        if crb and name.startswith("ours graph") and "EIV" in name:
            out["tvec"] = tangent_error(X, data.truth.X)
    if crb:
        out["crb_traces"] = list(crb_traces(data))
    return out


def run_cell(
    n: int, level: tuple[float, float, float], trials: int, seed: int, kind: str, crb: bool, progress: Any
) -> dict[str, Any]:
    ests = estimators(kind)
    errs: dict[str, list[tuple[float, float]]] = {k: [] for k in ests}
    fails = dict.fromkeys(ests, 0)
    times: dict[str, list[float]] = {k: [] for k in ests}
    tvecs: list[np.ndarray] = []
    traces: list[tuple[float, float]] = []
    params = {"n": n, "level": list(level), "kind": kind, "crb": crb}
    runs = [(params, seed + t) for t in range(trials)]
    recs = batch.map_tasks(mc_trial, runs, on_record=lambda _: progress.update(1), **BATCH)
    for rec in recs:
        if rec["status"] != "ok":
            raise SystemExit(f"trial seed {rec['seed']} failed: {rec['error']}")
        res, tim = rec["result"], rec.get("timings", {})
        nan = float("nan")
        for name in ests:
            if res[f"{name}.failed"]:
                fails[name] += 1
                continue
            times[name].append(tim[f"{name}.time_s"])
            rot, trans = (nan if v is None else v for v in res[f"{name}.err"])  # JSON has no NaN
            errs[name].append((rot, trans))
        if crb:
            if "tvec" in res:
                tvecs.append(np.array([nan if v is None else v for v in res["tvec"]]))
            traces.append((res["crb_traces"][0], res["crb_traces"][1]))
    out: dict[str, Any] = {"errs": errs, "fails": fails, "times": times}
    if crb:
        e = np.array(tvecs)
        tr = np.array(traces)
        out["rmse_rot"] = float(np.sqrt(np.mean(np.sum(e[:, :3] ** 2, axis=1))))
        out["rmse_trans"] = float(np.sqrt(np.mean(np.sum(e[:, 3:] ** 2, axis=1))))
        out["crb_rot"] = float(np.sqrt(np.mean(tr[:, 0])))
        out["crb_trans"] = float(np.sqrt(np.mean(tr[:, 1])))
    return out


def fmt_cell(e: list[tuple[float, float]]) -> tuple[str, str, float, float]:
    if not e:
        return "failed", "failed", np.inf, np.inf
    a = np.array(e)
    r_med, r_90 = np.median(a[:, 0]), np.percentile(a[:, 0], 90)
    t_med, t_90 = 1e3 * np.median(a[:, 1]), 1e3 * np.percentile(a[:, 1], 90)
    return f"{r_med:.4f} / {r_90:.4f}", f"{t_med:.3f} / {t_90:.3f}", float(r_med), float(t_med)


def paired_median_ci(
    a: list[tuple[float, float]], b: list[tuple[float, float]], which: int, reps: int = 2000
) -> tuple[float, float] | None:
    """Bootstrap 95% interval of median(a) - median(b) over the same (paired) trials; None if unpaired."""
    if len(a) != len(b) or not a:
        return None
    scale = 1.0 if which == 0 else 1e3
    x = np.array(a)[:, which] * scale
    y = np.array(b)[:, which] * scale
    idx = np.random.default_rng(0).integers(0, len(x), (reps, len(x)))
    d = np.median(x[idx], axis=1) - np.median(y[idx], axis=1)
    return float(np.percentile(d, 2.5)), float(np.percentile(d, 97.5))


def table(n: int, cells: dict[tuple[float, float, float], dict[str, Any]], kind: str) -> tuple[str, list[str]]:
    levels = list(cells)
    names = list(next(iter(cells.values()))["errs"])
    head = (
        "| method | "
        + " | ".join(f"{lv[0]}° {lv[1]} mm" + (f" {lv[2]} px" if kind == "reprojection" else "") for lv in levels)
        + " |"
    )
    lines = [
        f"**{n} stations, {kind} measurements** — X error, median / p90: rotation deg; translation mm",
        "",
        head,
        "|---|" + "---|" * len(levels),
    ]
    best: dict[tuple[float, float, float], tuple[str, str]] = {}
    meds: dict[str, dict[tuple[float, float, float], tuple[float, float]]] = {k: {} for k in names}
    for lv in levels:
        rbest = min(names, key=lambda k: fmt_cell(cells[lv]["errs"][k])[2])
        tbest = min(names, key=lambda k: fmt_cell(cells[lv]["errs"][k])[3])
        best[lv] = (rbest, tbest)
        for k in names:
            _, _, rm, tm = fmt_cell(cells[lv]["errs"][k])
            meds[k][lv] = (rm, tm)
    for k in names:
        row = [k]
        for lv in levels:
            rs, ts, _, _ = fmt_cell(cells[lv]["errs"][k])
            if best[lv][0] == k:
                rs = f"**{rs}**"
            if best[lv][1] == k:
                ts = f"**{ts}**"
            f = cells[lv]["fails"][k]
            row.append(f"{rs} deg; {ts} mm" + (f" ({f} failed)" if f else ""))
        lines.append("| " + " | ".join(row) + " |")
    ours = names[0]
    misses = []
    for lv in levels:
        for which, label in ((0, "rotation"), (1, "translation")):
            if best[lv][which] != ours:
                ci = paired_median_ci(cells[lv]["errs"][ours], cells[lv]["errs"][best[lv][which]], which)
                unit = "deg" if which == 0 else "mm"
                misses.append(
                    f"{n} st, {lv[0]}°/{lv[1]} mm {label}: best {best[lv][which]} "
                    f"{meds[best[lv][which]][lv][which]:.4g} vs ours {meds[ours][lv][which]:.4g} {unit}"
                    + (
                        f"; bootstrap 95% CI of the median difference (ours - best) [{ci[0]:.3g}, {ci[1]:.3g}] {unit}"
                        if ci
                        else ""
                    )
                )
    return "\n".join(lines), misses


def real_data_table() -> str:
    from calgraph import datasets

    real = [d for d in datasets.list_datasets("handeye") if not d.name.startswith("handeye_synth") and d.available]
    if not real:
        return "_No real hand/eye dataset is registered on this branch: real-data spread not measured._"
    from calgraph.estimation.handeye import target_spread

    lines = [
        "| dataset | method | spread rot rms / max (deg) | spread trans rms / max (mm) |",
        "|---|---|---|---|",
    ]
    for info in real:
        try:
            data = datasets.load(info.name)
        except CalgraphError as exc:
            lines.append(f"| {info.name} | (load failed: {exc}) | | |")
            continue
        if data.T_cam_target is None:
            continue
        ests = estimators("pose")
        if data.pixels is not None and data.K is not None:
            ests = {
                "ours graph (reprojection, EIV)": lambda d: (
                    calibrate(d, residual="reprojection", covariance=False, check_observability=False).X
                ),
                **ests,
            }
        for name, f in ests.items():
            try:
                X = f(data)
                sp = target_spread(data, X)
                lines.append(
                    f"| {info.name} | {name} | {sp.rot_rms_deg:.4f} / {sp.rot_max_deg:.4f} | "
                    f"{1e3 * sp.trans_rms_m:.3f} / {1e3 * sp.trans_max_m:.3f} |"
                )
            except Exception as exc:  # noqa: BLE001
                lines.append(f"| {info.name} | {name} | failed: {type(exc).__name__} | |")
    return "\n".join(lines)


def speed_table(cells: dict[tuple[float, float, float], dict[str, Any]], levels: list[Any]) -> str:
    """Median wall time per method over the 20-station cells (all levels pooled), as ratios to OpenCV's fastest."""
    n_speed = 20
    times: dict[str, list[float]] = {}
    for lv in levels:
        for k, v in cells[lv]["times"].items():
            times.setdefault(k, []).extend(v)
    med = {k: float(np.median(v)) for k, v in times.items() if v}
    cv_fast = min((k for k in med if k.startswith("OpenCV")), key=lambda k: med[k])
    ours = "ours graph (pose, EIV)"
    lines = [
        f"**Speed** ({n_speed} stations, median over {len(times[ours])} solves in this run; "
        f"load average {os.getloadavg()[0]:.2f} at the end)",
        "",
        "| method | median time (ms) | ratio to fastest OpenCV |",
        "|---|---|---|",
    ]
    for k in sorted(med, key=lambda k: med[k]):
        lines.append(f"| {k} | {1e3 * med[k]:.2f} | {med[k] / med[cv_fast]:.1f} |")
    lines += [
        "",
        f"One-stage solve (closed-form start + LM + validation, no covariance): {1e3 * med[ours]:.1f} ms;",
        f"fastest OpenCV method ({cv_fast}): {1e3 * med[cv_fast]:.2f} ms; ratio {med[ours] / med[cv_fast]:.1f}x.",
        "",
    ]
    return "\n".join(lines)


#: cross-validation filters (set from the command line): sessions, and substrings of method names
CV_FILTER: dict[str, list[str] | None] = {"sessions": None, "methods": None}


def _cv_sessions() -> list[str]:
    from calgraph import datasets

    want = CV_FILTER["sessions"] or ["st_handeye_calib_a", "ethz_real"]
    return [n for n in ("st_handeye_calib_a", "ethz_real") if n in want and datasets.info(n).available]


def cv_estimators(pixels: bool) -> dict[str, Callable[[HandEyeData], tuple[np.ndarray, Any, Any]]]:
    """The methods of the cross-validation: name -> function(training session) -> (X, K, dist).

    ``K`` / ``dist`` are the method's own intrinsics (refined ones) or None (the session's). With
    ``CV_FILTER["methods"]`` only the methods whose name contains one of its strings.
    """
    ests = _cv_estimators(pixels)
    keep = CV_FILTER["methods"]
    return ests if not keep else {k: f for k, f in ests.items() if any(w in k for w in keep)}


def _cv_estimators(pixels: bool) -> dict[str, Callable[[HandEyeData], tuple[np.ndarray, Any, Any]]]:
    quiet = {"covariance": False, "check_observability": False}
    ests: dict[str, Callable[[HandEyeData], tuple[np.ndarray, Any, Any]]] = {}
    if pixels:
        ests["ours graph (reprojection, EIV)"] = lambda d: (
            calibrate(d, residual="reprojection", **quiet).X,
            None,
            None,
        )
        ests["ours graph (reprojection, EIV, estimated noise)"] = lambda d: (
            calibrate(d, residual="reprojection", estimate_noise="sources", **quiet).X,
            None,
            None,
        )
        ests["ours graph (reprojection, EIV, estimated per-axis hand noise)"] = lambda d: (
            calibrate(d, residual="reprojection", estimate_noise="hand_axes", **quiet).X,
            None,
            None,
        )
        ests["ours graph (reprojection, EIV, refine intrinsics)"] = lambda d: (lambda r: (r.X, r.K, r.dist))(
            calibrate(d, residual="reprojection", refine_intrinsics=True, **quiet)
        )
        ests["ours graph (reprojection, EIV, Huber)"] = lambda d: (
            calibrate(d, residual="reprojection", robust="huber", **quiet).X,
            None,
            None,
        )
    base = estimators("pose")
    pose_eiv = base.pop("ours graph (pose, EIV)")
    ests["ours graph (pose, EIV)"] = lambda d: (pose_eiv(d), None, None)
    ests["ours graph (pose, EIV, estimated noise)"] = lambda d: (
        calibrate(d, estimate_noise="rot_trans", **quiet).X,
        None,
        None,
    )
    for k, f in base.items():
        ests[k] = lambda d, f=f: (f(d), None, None)
    return ests


def cross_validation_table() -> str:
    """Two-fold cross-validation on each real session: X (and intrinsics) from one half, scores on the other.

    Each real session is split into its even and odd stations (both halves keep the session's
    range of motions); every method estimates X on one half and is scored on the other: the spread
    of the predicted target pose (:func:`target_spread`, PnP camera poses) and, where the session has
    corner pixels, the RMS reprojection error of all held-out corners with X fixed and one best
    target pose fitted (:func:`reprojection_rms`; the method's own intrinsics: the camera info's, or
    the refined ones with ``refine_intrinsics``). Both folds are reported and their mean.
    """
    from calgraph import datasets
    from calgraph.estimation.handeye import reprojection_rms, target_spread

    names = _cv_sessions()
    if not names:
        return "_No real hand/eye session is available here: cross-validation not measured._"
    lines = [
        "| session | method | spread rot (deg) even->odd / odd->even / mean | "
        "spread trans (mm) even->odd / odd->even / mean | "
        "held-out reprojection RMS (px) even->odd / odd->even / mean |",
        "|---|---|---|---|---|",
    ]
    best_lines = []
    for name in names:
        data = datasets.load(name)
        n = data.n_stations
        folds = [(np.arange(0, n, 2), np.arange(1, n, 2)), (np.arange(1, n, 2), np.arange(0, n, 2))]
        pixels = data.pixels is not None and data.K is not None
        ests = cv_estimators(pixels)
        scores: dict[str, list[tuple[float, float, float]]] = {k: [] for k in ests}
        for train, test in folds:
            dtr, dte = data.stations(train), data.stations(test)
            for k, f in ests.items():
                try:
                    X, K, dist = f(dtr)
                    sp = target_spread(dte, X)
                    rms = reprojection_rms(dte, X, K=K, dist=dist)[0] if pixels else float("nan")
                    scores[k].append((sp.rot_rms_deg, 1e3 * sp.trans_rms_m, rms))
                except Exception:  # noqa: BLE001 - a failed method is shown, not fatal
                    scores[k].append((float("nan"),) * 3)
        mean = {k: np.mean(np.array(v), axis=0) for k, v in scores.items()}
        for j, label in enumerate(("rotation spread", "translation spread", "reprojection RMS")):
            vals = {k: m[j] for k, m in mean.items() if np.isfinite(m[j])}
            if vals:
                b = min(vals, key=lambda k: vals[k])
                g = [k for k in vals if k.startswith("ours graph")]
                bg = min(g, key=lambda k: vals[k])
                best_lines.append(
                    f"- {name}, {label}: lowest {b} {vals[b]:.4g}; best calgraph graph {bg} {vals[bg]:.4g}"
                    + ("" if b == bg else f" ({100 * (vals[bg] / vals[b] - 1):+.1f} %)")
                )
        for k, v in scores.items():
            a = np.array(v)
            m = mean[k]
            cells = []
            for j, fmt in ((0, "{:.4f}"), (1, "{:.3f}"), (2, "{:.3f}")):
                if not np.all(np.isfinite(a[:, j])):
                    cells.append("" if j == 2 and not pixels else "failed")
                    continue
                cells.append(" / ".join(fmt.format(x) for x in (*a[:, j], m[j])))
            lines.append(f"| {name} | {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\nLowest mean per session and score:\n\n" + "\n".join(best_lines) + "\n"


def _t95(n: int) -> float:
    """Two-sided 95 % Student-t quantile for n - 1 degrees of freedom."""
    from scipy.special import stdtrit

    return float(stdtrit(max(n - 1, 1), 0.975))


def _loo_scores(
    data: HandEyeData, f: Callable[[HandEyeData], tuple[np.ndarray, Any, Any]], k: int, pixels: bool
) -> tuple[float, float, float]:
    """Station ``k`` held out: X from the others, then its target-pose prediction error and its reprojection RMS.

    The target pose the held-out station is compared with comes from the training stations alone, the
    same way for every method: the mean of their predicted target poses (:func:`mean_pose` of
    :func:`predicted_Y`) for the pose score; the one target pose that best reprojects their corners with
    X fixed (:func:`reprojection_rms`) for the pixel score. The held-out station's measured hand pose
    and X then predict its target pose (rotation deg, translation mm from the training one) and its
    corners (RMS px, the method's own intrinsics).
    """
    from calgraph.estimation.handeye import mean_pose, predicted_Y, reprojection_residual, reprojection_rms

    train = data.stations(np.array([i for i in range(data.n_stations) if i != k]))
    test = data.stations(np.array([k]))
    X, K, dist = f(train)
    rot, trans = pose_error(predicted_Y(test, X)[0], mean_pose(predicted_Y(train, X)))
    rms = float("nan")
    if pixels:
        _, Y = reprojection_rms(train, X, K=K, dist=dist)
        assert test.pixels is not None and test.target_points is not None
        seen = np.all(np.isfinite(test.pixels[0]), axis=1)
        Km = np.asarray(data.K if K is None else K, dtype=float)
        dm = data.dist if dist is None else dist
        r = reprojection_residual(
            data.setup,
            X,
            Y,
            np.asarray(test.T_base_hand[0], dtype=float),
            np.asarray(test.target_points, dtype=float)[seen],
            test.pixels[0][seen],
            Km,
            None if dm is None else np.asarray(dm, dtype=float),
        )[0]
        rms = float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2) * 2))
    return float(np.degrees(rot)), 1e3 * trans, rms


def loo_table(per_fold_csv: str | None = "benchmarks/out/handeye_loo.csv") -> str:
    """Leave-one-station-out cross-validation on each real session, every method, with paired comparisons.

    Every station is held out once (:func:`_loo_scores`): N folds per session instead of the two of
    the even/odd split. Per session and score: each method's mean over the folds, and the paired
    comparison with the lowest-mean method: the mean of the per-fold differences with its 95 %
    Student-t interval and the number of folds where the method is lower. Per-fold values go to
    ``per_fold_csv`` (one row per session, fold and method).
    """
    from tqdm import tqdm

    from calgraph import datasets

    names = _cv_sessions()
    if not names:
        return "_No real hand/eye session is available here: cross-validation not measured._"
    out: list[str] = []
    csv = ["session,held_out_station,method,target_rot_deg,target_trans_mm,reprojection_rms_px"]
    labels = ("held-out target rotation error (deg)", "held-out target translation error (mm)", "held-out RMS (px)")
    for name in names:
        data = datasets.load(name)
        n = data.n_stations
        pixels = data.pixels is not None and data.K is not None
        ests = cv_estimators(pixels)
        sc: dict[str, np.ndarray] = {m: np.full((n, 3), np.nan) for m in ests}
        with tqdm(total=n * len(ests), file=sys.stderr, desc=f"LOO {name}") as bar:
            for k in range(n):
                for m, f in ests.items():
                    try:
                        sc[m][k] = _loo_scores(data, f, k, pixels)
                    except Exception:  # noqa: BLE001 - a failed method is shown, not fatal
                        pass
                    csv.append(f"{name},{k},{m}," + ",".join(f"{v:.6g}" for v in sc[m][k]))
                    bar.update(1)
        scores = range(3) if pixels else range(2)
        mean = {m: np.mean(a, axis=0) for m, a in sc.items()}
        winner = {j: min((m for m in sc if np.isfinite(mean[m][j])), key=lambda m: mean[m][j]) for j in scores}
        out += [
            f"**{name}**, {n} folds (each station held out once): mean over the folds; paired with the lowest "
            "mean: mean per-fold difference [95 % t interval], folds where the method is lower",
            "",
            "| method | " + " | ".join(labels[j] for j in scores) + " |",
            "|---|" + "---|" * len(scores),
        ]
        for m, a in sc.items():
            cells = []
            for j in scores:
                if not np.all(np.isfinite(a[:, j])):
                    cells.append("failed")
                    continue
                w = winner[j]
                if m == w:
                    cells.append(f"**{mean[m][j]:.4g}** (lowest; fold SD {np.std(a[:, j], ddof=1):.3g})")
                    continue
                d = a[:, j] - sc[w][:, j]
                h = _t95(n) * np.std(d, ddof=1) / np.sqrt(n)
                cells.append(
                    f"{mean[m][j]:.4g}; {d.mean():+.3g} [{d.mean() - h:+.3g}, {d.mean() + h:+.3g}]; "
                    f"{int(np.sum(d < 0))}/{n}"
                )
            out.append(f"| {m} | " + " | ".join(cells) + " |")
        out.append("")
        for j in scores:
            ours = [m for m in sc if m.startswith("ours graph") and np.all(np.isfinite(sc[m][:, j]))]
            other = [m for m in sc if not m.startswith("ours") and np.all(np.isfinite(sc[m][:, j]))]
            bo = min(ours, key=lambda m: mean[m][j])
            bx = min(other, key=lambda m: mean[m][j])
            d = sc[bo][:, j] - sc[bx][:, j]
            h = _t95(n) * np.std(d, ddof=1) / np.sqrt(n)
            out.append(
                f"- {name}, {labels[j]}: best calgraph graph {bo} {mean[bo][j]:.4g} vs best other {bx} "
                f"{mean[bx][j]:.4g}: per-fold difference {d.mean():+.3g} [{d.mean() - h:+.3g}, {d.mean() + h:+.3g}] "
                f"(SD {np.std(d, ddof=1):.3g}; the score's own fold SD {np.std(sc[bx][:, j], ddof=1):.3g}); "
                f"calgraph lower in {int(np.sum(d < 0))}/{n} folds"
            )
        out.append("")
        if pixels:  # the per-fold values of the leaders of the pixel score
            j = 2
            ours = [m for m in sc if m.startswith("ours graph")]
            bo = min(ours, key=lambda m: mean[m][j])
            bx = min((m for m in sc if not m.startswith("ours")), key=lambda m: mean[m][j])
            out += [
                f"Per fold ({name}): {bo} / {bx}",
                "",
                "| held-out station | target rot (deg) | target trans (mm) | RMS (px) |",
                "|---|---|---|---|",
            ]
            for k in range(n):
                out.append(
                    f"| {k} | " + " | ".join(f"{sc[bo][k, q]:.4g} / {sc[bx][k, q]:.4g}" for q in range(3)) + " |"
                )
            out.append("")
    if per_fold_csv:
        Path(per_fold_csv).parent.mkdir(parents=True, exist_ok=True)
        write_atomic(per_fold_csv, ("\n".join(csv) + "\n").encode())
        out.append(f"_per-fold values of every method: {per_fold_csv}_")
    return "\n".join(out) + "\n"


def speed_comparison(n: int = 20, sessions: int = 40, passes: int = 5, seed: int = 7) -> str:
    """Interleaved timing of every method on the same sessions: median wall and CPU time, ratios to OpenCV's fastest.

    Each pass runs every method once on every session, methods alternating, so a load change hits
    all of them alike. CPU time (``time.thread_time``) is what the process itself spent: on a shared,
    loaded machine the wall time of a ms-long call also counts the slices other processes get.
    """
    ds = [make_random_session(n, seed=seed + k) for k in range(sessions)]
    quiet = {"covariance": False, "check_observability": False}
    methods: dict[str, Callable[[HandEyeData], Any]] = {
        "ours graph (pose, EIV)": lambda d: calibrate(d, **quiet),
        "ours graph (pose, fixed hands)": lambda d: calibrate(d, errors_in_variables=False, **quiet),
        "ours graph (pose, EIV), gtsam solver": lambda d: calibrate(d, solver="gtsam", **quiet),
        "ours graph (pose, fixed hands), gtsam solver": lambda d: calibrate(
            d, errors_in_variables=False, solver="gtsam", **quiet
        ),
    }
    for m in LINEAR_METHODS:
        methods[f"ours {m}"] = lambda d, m=m: solve_linear(d, m)
    for m in CV_HE:
        methods[f"OpenCV HE {m}"] = lambda d, m=m: opencv_hand_eye(d, m)
    for m in CV_RW:
        methods[f"OpenCV RW {m}"] = lambda d, m=m: opencv_robot_world(d, m)
    for f in methods.values():  # warm-up: imports, the compiled kernel
        f(ds[0])
    wall: dict[str, list[float]] = {k: [] for k in methods}
    cpu: dict[str, list[float]] = {k: [] for k in methods}
    for _ in range(passes):
        for d in ds:
            for k, f in methods.items():
                t0, c0 = time.perf_counter(), time.thread_time()
                f(d)
                cpu[k].append(time.thread_time() - c0)
                wall[k].append(time.perf_counter() - t0)
    mw = {k: float(np.median(v)) for k, v in wall.items()}
    mc = {k: float(np.median(v)) for k, v in cpu.items()}
    cv_w = min((k for k in mw if k.startswith("OpenCV")), key=lambda k: mw[k])
    cv_c = min((k for k in mc if k.startswith("OpenCV")), key=lambda k: mc[k])
    ours = "ours graph (pose, EIV)"
    lines = [
        f"**Speed** ({n} stations, {sessions} sessions x {passes} passes, methods interleaved; medians; "
        f"load average {os.getloadavg()[0]:.2f} at the end)",
        "",
        "| method | wall (ms) | wall ratio to fastest OpenCV | CPU (ms) | CPU ratio to fastest OpenCV |",
        "|---|---|---|---|---|",
    ]
    for k in sorted(mc, key=lambda k: mc[k]):
        lines.append(
            f"| {k} | {1e3 * mw[k]:.2f} | {mw[k] / mw[cv_w]:.1f} | {1e3 * mc[k]:.2f} | {mc[k] / mc[cv_c]:.1f} |"
        )
    lines += [
        "",
        f"One-stage solve (validation, closed-form start, LM, station residuals; no covariance): "
        f"{1e3 * mw[ours]:.2f} ms wall, {1e3 * mc[ours]:.2f} ms CPU; fastest OpenCV method "
        f"({cv_w}): {1e3 * mw[cv_w]:.2f} ms wall, ({cv_c}) {1e3 * mc[cv_c]:.2f} ms CPU; "
        f"ratio {mw[ours] / mw[cv_w]:.1f}x wall, {mc[ours] / mc[cv_c]:.1f}x CPU.",
        "",
    ]
    return "\n".join(lines)


def start_iterations(n: int = 20, sessions: int = 40, seed: int = 7) -> str:
    """LM iterations of the one-stage solve from each closed-form start, and from its own optimum."""
    ds = [make_random_session(n, seed=seed + k) for k in range(sessions)]
    quiet = {"covariance": False, "check_observability": False}
    its: dict[str, list[int]] = {}
    for d in ds:
        for m in LINEAR_METHODS:
            its.setdefault(m, []).append(calibrate(d, init=m, **quiet).iterations)
        ref = calibrate(d, **quiet)
        from calgraph.estimation.handeye.pose_lm import solve_pose_graph

        assert d.T_cam_target is not None
        sig = np.array([d.sigmas.cam_rot_rad] * 3 + [d.sigmas.cam_trans_m] * 3)
        hs = np.array([d.sigmas.hand_rot_rad] * 3 + [d.sigmas.hand_trans_m] * 3)
        again = solve_pose_graph(d.setup, ref.X, ref.Y, d.T_base_hand, d.T_cam_target, sig, 1.0 / hs)
        its.setdefault("the optimum's X, Y (hands at their measurements)", []).append(again.iterations)
    lines = [
        f"**Iterations by start** ({n} stations, {sessions} sessions; gtsam's LM stopping rule)",
        "",
        "| start | mean iterations | min | max |",
        "|---|---|---|---|",
    ]
    for k, v in its.items():
        lines.append(f"| {k} | {np.mean(v):.2f} | {min(v)} | {max(v)} |")
    return "\n".join(lines) + "\n"


def factor_overhead(n: int = 20, reps: int = 50) -> str:
    """Linearisation time of the station CustomFactors vs as many native BetweenFactorPose3 (same graph size)."""
    from calgraph.estimation.handeye import X_KEY, Y_KEY, build_graph, hand_key

    data = make_random_session(n, seed=7)
    X0, Y0 = solve_linear(data, "axyb")
    graph, values = build_graph(data, X0, Y0)
    native = gtsam.NonlinearFactorGraph()
    noise = gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)
    for i in range(n):
        native.add(gtsam.PriorFactorPose3(hand_key(i), gtsam.Pose3(data.T_base_hand[i]), noise))
        native.add(gtsam.BetweenFactorPose3(X_KEY, hand_key(i), gtsam.Pose3(), noise))
    native.add(gtsam.BetweenFactorPose3(X_KEY, Y_KEY, gtsam.Pose3(), noise))

    def med(g: Any) -> float:
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            g.linearize(values)
            ts.append(time.perf_counter() - t0)
        return float(np.median(ts))

    t_custom, t_native = med(graph), med(native)
    return (
        f"Linearising the {n}-station graph ({n} station CustomFactors + {n} native priors): "
        f"{1e3 * t_custom:.2f} ms; a graph of {2 * n + 1} native Pose3 factors: {1e3 * t_native:.3f} ms "
        f"(the Python station factors cost {t_custom / t_native:.0f}x native; the residual "
        "X^-1 A_i^-1 Y with the unknown hand pose in the middle has no native gtsam factor in Python)."
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few trials, 10/20 stations, 2 levels")
    ap.add_argument("--trials", type=int, default=None, help="trials per cell (default 200; 20 with --quick)")
    ap.add_argument("--variant-trials", type=int, default=None, help="trials per cell for position/reprojection")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--png", default="docs/img/handeye_mc.png", help="plot of median error vs noise ('' for none)")
    ap.add_argument("--real-only", action="store_true", help="only the real-data spread table")
    ap.add_argument(
        "--speed-only", action="store_true", help="only the interleaved speed comparison and the iterations by start"
    )
    ap.add_argument(
        "--cross-validate",
        action="store_true",
        help="only the cross-validation on real data (even/odd split and leave-one-station-out)",
    )
    ap.add_argument(
        "--speed",
        action="store_true",
        help="only the speed table: the full run's 20-station pose cells (same seeds)",
    )
    ap.add_argument(
        "--cell",
        default=None,
        help="only one pose cell, 'STATIONS,LEVEL_INDEX' (e.g. 20,2), with the same seeds as the full run",
    )
    ap.add_argument(
        "--cv-sessions", default=None, help="with --cross-validate: comma-separated sessions (default both)"
    )
    ap.add_argument(
        "--cv-methods",
        default=None,
        help="with --cross-validate: comma-separated substrings of the method names to run (default all)",
    )
    ap.add_argument("--executor", choices=batch.EXECUTORS, default="inprocess", help="where the trials run")
    ap.add_argument("--workers", type=int, default=1, help="local workers (processes or Dask)")
    ap.add_argument("--scheduler", default=None, help="existing Dask cluster tcp://HOST:PORT (with --executor dask)")
    args = ap.parse_args()
    BATCH.update(executor=args.executor, workers=args.workers, scheduler=args.scheduler)
    CV_FILTER.update(
        sessions=args.cv_sessions.split(",") if args.cv_sessions else None,
        methods=args.cv_methods.split(",") if args.cv_methods else None,
    )
    if args.cell:
        from tqdm import tqdm

        n_s, li = (int(v) for v in args.cell.split(","))
        si = [10, 20, 50].index(n_s)
        trials = args.trials or 200
        with tqdm(total=trials, file=sys.stderr) as bar:
            c = run_cell(n_s, LEVELS[li], trials, args.seed + 100000 * si + 1000 * li, "pose", False, bar)
        txt, miss = table(n_s, {LEVELS[li]: c}, "pose")
        print(txt + "\n")
        for m in miss:
            print(f"- {m}")
        return
    if args.cross_validate:
        print("**Cross-validation on real data** (X from one half of a session, scores on the other)\n")
        print(cross_validation_table())
        print("**Leave-one-station-out cross-validation on real data**\n")
        print(loo_table())
        return
    if args.speed_only:
        print(speed_comparison())
        print(start_iterations())
        return
    if args.speed:
        from tqdm import tqdm

        trials = args.trials or 200
        cells = {}
        with tqdm(total=trials * len(LEVELS), file=sys.stderr, desc="handeye speed") as bar:
            for li, lv in enumerate(LEVELS):  # the 20-station pose cells of the full run, same seeds
                cells[lv] = run_cell(20, lv, trials, args.seed + 100000 * 1 + 1000 * li, "pose", False, bar)
        print(speed_table(cells, LEVELS))
        print(speed_comparison())
        print(start_iterations())
        print(factor_overhead())
        return
    if args.real_only:
        print("**Real data** (spread of the predicted target pose T_base_target across stations)\n")
        print(real_data_table())
        return
    from tqdm import tqdm

    trials = args.trials or (20 if args.quick else 200)
    vtrials = args.variant_trials or (10 if args.quick else 100)
    stations = [10, 20] if args.quick else [10, 20, 50]
    levels = LEVELS[1:3] if args.quick else LEVELS
    total = trials * len(stations) * len(levels) + 2 * vtrials * len(levels)
    t_start = time.perf_counter()
    print(f"# Hand/eye benchmark: {trials} trials per cell (variants {vtrials}), seed {args.seed}\n")
    results: dict[int, dict[tuple[float, float, float], dict[str, Any]]] = {}
    misses: list[str] = []
    with tqdm(total=total, file=sys.stderr, desc="handeye MC") as bar:
        for si, n in enumerate(stations):
            results[n] = {}
            for li, lv in enumerate(levels):
                results[n][lv] = run_cell(n, lv, trials, args.seed + 100000 * si + 1000 * li, "pose", True, bar)
            txt, miss = table(n, results[n], "pose")
            misses += miss
            print(txt + "\n")
        variants: dict[str, dict[tuple[float, float, float], dict[str, Any]]] = {}
        for kind in ("position", "reprojection"):
            variants[kind] = {}
            for li, lv in enumerate(levels):
                variants[kind][lv] = run_cell(20, lv, vtrials, args.seed + 500000 + 1000 * li, kind, False, bar)
            txt, miss = table(20, variants[kind], kind)
            misses += miss
            print(txt + "\n")

    print("**Statistical efficiency** (one-stage graph, pose measurements, errors in variables): RMSE of X")
    print("over the trials vs the Cramér-Rao bound sqrt(mean trace(inv(F))) at the truth\n")
    print("| stations | noise | RMSE rot (deg) | CRB rot (deg) | ratio | RMSE trans (mm) | CRB trans (mm) | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for n in stations:
        for lv in levels:
            c = results[n][lv]
            print(
                f"| {n} | {lv[0]}° {lv[1]} mm | {np.degrees(c['rmse_rot']):.4f} | {np.degrees(c['crb_rot']):.4f} | "
                f"{c['rmse_rot'] / c['crb_rot']:.3f} | {1e3 * c['rmse_trans']:.3f} | {1e3 * c['crb_trans']:.3f} | "
                f"{c['rmse_trans'] / c['crb_trans']:.3f} |"
            )
    print()

    print(speed_table(results[20], levels))
    print(speed_comparison())
    print(factor_overhead() + "\n")
    print("**Real data** (spread of the predicted target pose T_base_target across stations)\n")
    print(real_data_table())
    print()
    print("**Cross-validation on real data** (X from one half of a session, scores on the other)\n")
    print(cross_validation_table())
    print("**Leave-one-station-out cross-validation on real data**\n")
    print(loo_table())
    if misses:
        print("**Cells where the one-stage estimator is not the lowest median:**\n")
        for m in misses:
            print(f"- {m}")
    else:
        print("The one-stage estimator has the lowest median rotation and translation error in every cell.")
    print(f"\n_total wall time {time.perf_counter() - t_start:.0f} s_")

    if args.quick and args.png == "docs/img/handeye_mc.png":
        args.png = "benchmarks/out/handeye_mc.png"  # a quick run does not replace the published figure
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(2, len(stations), figsize=(4.5 * len(stations), 7), squeeze=False)
        for j, n in enumerate(stations):
            names = list(results[n][levels[0]]["errs"])
            for k in names:
                rm = [fmt_cell(results[n][lv]["errs"][k])[2] for lv in levels]
                tm = [fmt_cell(results[n][lv]["errs"][k])[3] for lv in levels]
                style = "-o" if k.startswith("ours graph") else "--"
                axes[0][j].plot([lv[0] for lv in levels], rm, style, label=k, lw=2 if "EIV" in k else 1)
                axes[1][j].plot([lv[1] for lv in levels], tm, style, label=k, lw=2 if "EIV" in k else 1)
            axes[0][j].set(
                title=f"{n} stations", xlabel="noise (deg)", ylabel="median rot error (deg)", xscale="log", yscale="log"
            )
            axes[1][j].set(xlabel="noise (mm)", ylabel="median trans error (mm)", xscale="log", yscale="log")
        axes[0][-1].legend(fontsize=6)
        fig.tight_layout()
        Path(args.png).parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        write_atomic(args.png, buf.getvalue())
        rel = Path(args.png).relative_to("docs") if args.png.startswith("docs/") else Path("..") / args.png
        print(f"\n![hand/eye Monte Carlo]({rel})")


if __name__ == "__main__":
    main()
