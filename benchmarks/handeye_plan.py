"""Next-best hand/eye stations: how many stations each way of choosing them needs for a given 1-sigma of X.

A simulated UR5 (example-robot-data's ``ur5_limited`` URDF, through pinocchio) carries a camera
(eye-in-hand, 1280 x 720 px, f = 700 px, 0.5 px corner noise, hand poses 0.1 deg / 1 mm) over a
9 x 11 chessboard lying on the table; per seed a new mount X and board pose Y
(:func:`~calgraph.estimation.handeye.planning.example_truth`). Every station of every strategy
is feasible by the same check (inside the joint limits, the whole board in the image, optical
axis within 50 deg of the board normal, arm and camera above the table):

- **planned (D / E)**: 3 random stations, calibrate, then ``plan_stations`` picks the rest from a
  pool of 300 feasible candidates, linearised at the 3-station estimate (not the truth);
- **random**: stations drawn from the same pool in random order (reachable, board in view);
- **sphere**: the usual hand-picked pattern, N camera positions spread on a spherical cap over
  the board (golden-angle spiral up to 45 deg from the normal, 0.45 m away, looking at the
  board's centre, roll cycling 0 / +45 / -45 deg), the pattern rebuilt for each N;
- **easy_handeye**: easy_handeye's automatic movements around a start pose 0.45 m above the board
  (rotations of +-25 and +-12.5 deg about the hand's x, y, z, then translations of +-5 cm in x,
  +-10 cm in y and +3.3 cm in z), the start pose first; poses that are not feasible are skipped.

"Stations needed" is the smallest N whose predicted 1-sigma of X (the estimator's information at
the truth, every axis) is at most the target; "MC error" is the median over seeds and noise draws
of the actual error of X after calibrating (reprojection residual) with that many stations.

Usage::

    python -m benchmarks.handeye_plan              # 6 seeds x 8 noise draws (several minutes)
    python -m benchmarks.handeye_plan --quick      # 2 seeds x 3 draws
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
from collections.abc import Callable  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from calgraph.estimation.errors import CalgraphError  # noqa: E402
from calgraph.estimation.geometry import (  # noqa: E402
    PinholeCamera,
    invert_transform,
    pose_error,
    rotation_about,
    transform_from_rt,
)
from calgraph.estimation.handeye import HandEyeSigmas, calibrate  # noqa: E402
from calgraph.estimation.handeye.planning import (  # noqa: E402
    Candidates,
    Robot,
    check_station,
    example_truth,
    inverse_kinematics,
    load_robot,
    plan_stations,
    sample_candidates,
    simulate_session,
    station_information,
    x_covariance,
)
from calgraph.perception.chessboard import DEFAULT_BOARD  # noqa: E402

CAM = PinholeCamera()
PTS = DEFAULT_BOARD.points
SIGMAS = HandEyeSigmas()
MAX_TILT = 50.0
FLOOR = 0.0
N_MAX = 30
N_START = 3
#: the equal-count comparison: predicted 1-sigma with this many stations (or all feasible, if fewer)
N_EQUAL = 10
#: (rotation deg, translation mm) targets of the largest 1-sigma of X
TARGETS = ((0.08, 0.8), (0.05, 0.5))


def _look_at(position: np.ndarray, target: np.ndarray, roll_rad: float) -> np.ndarray:
    """(4, 4) ``T_target_cam`` of a camera at ``position`` looking at ``target`` (board frame)."""
    z = (target - position) / np.linalg.norm(target - position)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1) @ rotation_about([0, 0, 1], roll_rad)
    return transform_from_rt(R, position)


def _reach(robot: Robot, H: np.ndarray, rng: np.random.Generator, check: Callable[[np.ndarray], bool]) -> Any:
    """Feasible joints reaching hand pose ``H`` (IK from up to 12 random starts), or None."""
    cols = np.asarray(robot.chain)
    for _ in range(12):
        q0 = robot.q_rest.copy()
        q0[cols] = rng.uniform(robot.q_min[cols], robot.q_max[cols])
        q = inverse_kinematics(robot, H, q0)
        if q is not None and check(q):
            return q
    return None


def _hand_of_view(V: np.ndarray, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    return Y @ V @ invert_transform(X)


def sphere_pattern(robot, X, Y, n, rng, check) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    """The N-station spherical-cap pattern (infeasible poses dropped)."""
    c = DEFAULT_BOARD.center
    golden = np.pi * (3.0 - np.sqrt(5.0))
    out = []
    for i in range(n):
        tilt = np.radians(45.0) * np.sqrt((i + 0.5) / n) if n > 1 else 0.0
        az = i * golden
        pos = c + 0.45 * np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), -np.cos(tilt)])
        roll = np.radians((0.0, 45.0, -45.0)[i % 3])
        q = _reach(robot, _hand_of_view(_look_at(pos, c, roll), X, Y), rng, check)
        if q is not None:
            out.append(q)
    return out


def easy_handeye_pattern(robot, X, Y, rng, check) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    """easy_handeye's start pose and its 17 movements around it (infeasible poses dropped)."""
    c = DEFAULT_BOARD.center
    H0 = _hand_of_view(_look_at(c + np.array([0.0, 0.0, -0.45]), c, 0.0), X, Y)
    poses = [H0]
    for angle in (25.0, 12.5):
        for axis in np.eye(3):
            for sign in (1.0, -1.0):
                R = rotation_about(axis, np.radians(sign * angle))
                poses.append(H0 @ transform_from_rt(R, np.zeros(3)))  # about the hand's own axes
    for d in ((0.05, 0, 0), (-0.05, 0, 0), (0, 0.1, 0), (0, -0.1, 0), (0, 0, 0.1 / 3)):
        H = H0.copy()
        H[:3, 3] += d  # in the base frame
        poses.append(H)
    out = []
    for H in poses:
        q = _reach(robot, H, rng, check)
        if q is not None:
            out.append(q)
    return out


def _curve(robot: Robot, qs: list[np.ndarray], X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """(len(qs), 2) largest predicted 1-sigma of X (deg, mm) after 1..N stations, at the truth."""
    total = np.diag(np.tile(np.r_[[np.radians(30.0) ** -2] * 3, [0.5**-2] * 3], 2))  # the planning prior
    out = []
    for q in qs:
        total = total + station_information(
            "eye_in_hand", X, Y, robot.fk(q), residual="reprojection", sigmas=SIGMAS, board_points=PTS, camera=CAM
        )
        d = np.sqrt(np.diag(x_covariance(total)))
        out.append((np.degrees(d[:3].max()), 1e3 * d[3:].max()))
    return np.asarray(out)


def _needed(curve: np.ndarray, target: tuple[float, float]) -> int | None:
    ok = np.flatnonzero((curve[:, 0] <= target[0]) & (curve[:, 1] <= target[1]))
    return int(ok[0]) + 1 if ok.size else None


def _mc_error(robot: Robot, qs: list[np.ndarray], X, Y, draws: int, seed: int) -> list[tuple[float, float]]:  # type: ignore[no-untyped-def]
    out = []
    for t in range(draws):
        rng = np.random.default_rng([seed, 7, t])
        data = simulate_session(
            robot, np.stack(qs), setup="eye_in_hand", X=X, Y=Y, board=DEFAULT_BOARD, camera=CAM, rng=rng, sigmas=SIGMAS
        )
        try:
            res = calibrate(data, residual="reprojection", covariance=False)
        except CalgraphError:
            out.append((np.nan, np.nan))
            continue
        er, et = pose_error(res.X, X)
        out.append((float(np.degrees(er)), 1e3 * float(et)))
    return out


def run_seed(robot: Robot, seed: int, draws: int, pool_size: int) -> dict[str, Any]:
    rng = np.random.default_rng([seed, 2026])
    X, Y = example_truth(rng)
    kw = dict(setup="eye_in_hand", X=X, Y=Y, board_points=PTS, camera=CAM, max_tilt_deg=MAX_TILT, floor_z=FLOOR)

    def check(q: np.ndarray) -> bool:
        return check_station(robot, q, **kw).ok  # type: ignore[arg-type]

    pool = sample_candidates(robot, n=pool_size, rng=rng, **kw)  # type: ignore[arg-type]
    order = rng.permutation(len(pool))
    random_qs = [pool.q[i] for i in order[:N_MAX]]
    start = random_qs[:N_START]
    session = simulate_session(
        robot, np.stack(start), setup="eye_in_hand", X=X, Y=Y, board=DEFAULT_BOARD, camera=CAM, rng=rng, sigmas=SIGMAS
    )
    rest = pool.subset(order[N_START:])
    seqs: dict[str, list[np.ndarray]] = {"random": random_qs}
    for crit in ("D", "E"):
        plan = plan_stations(
            robot,
            session=session,
            k=N_MAX - N_START,
            criterion=crit,
            candidates=Candidates(rest.q, rest.T_base_hand, rest.tilt_deg),
            max_tilt_deg=MAX_TILT,
            floor_z=FLOOR,
        )
        seqs[f"planned ({crit})"] = start + list(plan.q)
    seqs["easy_handeye"] = easy_handeye_pattern(robot, X, Y, rng, check)
    curves = {name: _curve(robot, qs, X, Y) for name, qs in seqs.items()}
    sphere: dict[int, list[np.ndarray]] = {}
    sphere_curve = []
    for n in range(N_START, N_MAX + 1):
        sphere[n] = sphere_pattern(robot, X, Y, n, rng, check)
        c = _curve(robot, sphere[n], X, Y)
        sphere_curve.append((len(sphere[n]), c[-1] if len(c) else (np.inf, np.inf)))
    out: dict[str, Any] = {"feasible_easy_handeye": len(seqs["easy_handeye"]), "pool": len(pool)}
    for name, c in curves.items():
        out[("at", name)] = c[min(N_EQUAL, len(c)) - 1]
        out[("len", name)] = len(c)
    out[("len", "sphere")] = N_MAX
    out[("at", "sphere")] = sphere_curve[N_EQUAL - N_START][1]
    for ti, target in enumerate(TARGETS):
        for name, qs in seqs.items():
            n = _needed(curves[name], target)
            out[(ti, name)] = (n, None if n is None else _mc_error(robot, qs[:n], X, Y, draws, seed))
        hit = [n for n, (_, c) in zip(sphere, sphere_curve, strict=True) if c[0] <= target[0] and c[1] <= target[1]]
        n_s = hit[0] if hit else None
        out[(ti, "sphere")] = (
            None if n_s is None else len(sphere[n_s]),
            None if n_s is None else _mc_error(robot, sphere[n_s], X, Y, draws, seed),
        )
    return out


STRATEGIES = ("planned (D)", "planned (E)", "random", "sphere", "easy_handeye")


def _fmt(v: float | None, spec: str) -> str:
    return "-" if v is None or not np.isfinite(v) else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--draws", type=int, default=8)
    ap.add_argument("--pool", type=int, default=300)
    a = ap.parse_args(argv)
    seeds, draws, pool = (2, 3, 120) if a.quick else (a.seeds, a.draws, a.pool)
    robot = load_robot(robot="ur5_limited")
    runs = [run_seed(robot, s, draws, pool) for s in tqdm(range(seeds), desc="seeds", file=sys.stderr)]
    print(
        f"UR5 (example-robot-data ur5_limited), eye-in-hand, 9x11 board, 0.5 px, hand 0.1 deg / 1 mm; "
        f"{seeds} seeds x {draws} noise draws; candidate pool {runs[0]['pool']}; "
        f"easy_handeye poses feasible: {[r['feasible_easy_handeye'] for r in runs]} of 18\n"
    )
    for ti, (tr, tt) in enumerate(TARGETS):
        print(f"### Target: largest 1-sigma of X <= {tr} deg and <= {tt} mm (at most {N_MAX} stations)\n")
        print(
            "| strategy | stations needed (median) | per seed | reached | MC error rot deg (median) "
            f"| MC error trans mm (median) | predicted 1-sigma at {N_EQUAL} stations, deg / mm (median) |"
        )
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for name in STRATEGIES:
            ns = [r[(ti, name)][0] for r in runs]
            errs = [e for r in runs if r[(ti, name)][1] for e in r[(ti, name)][1]]
            reached = [n for n in ns if n is not None]
            med = float(np.median(reached)) if len(reached) == len(ns) else None
            lens = [r[("len", name)] for r in runs]
            if med is not None:
                needed = f"{med:.1f}"
            elif max(lens) < N_MAX:
                needed = f"not reached with all its feasible poses ({min(lens)}-{max(lens)})"
            else:
                needed = f"> {N_MAX} on {len(ns) - len(reached)} of {len(ns)} seeds"
            e = np.asarray(errs, dtype=float).reshape(-1, 2)
            e = e[np.all(np.isfinite(e), axis=1)]
            er = float(np.median(e[:, 0])) if len(e) else None
            et = float(np.median(e[:, 1])) if len(e) else None
            at = np.median(np.stack([r[("at", name)] for r in runs]), axis=0)
            print(
                f"| {name} | {needed} | "
                f"{' '.join('-' if n is None else str(n) for n in ns)} | {len(reached)}/{len(ns)} | "
                f"{_fmt(er, '.4f')} | {_fmt(et, '.3f')} | {at[0]:.3f} / {at[1]:.2f} |"
            )
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
