"""E*GRAPH: the meeting quadratic, the static limit, dense-sampling collision checks, bad inputs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from calgraph.datasets.planning_synth import random_map, random_moving_scene
from calgraph.estimation.errors import InputError
from calgraph.planning.estar import MovingScene, first_meeting, plan_moving
from calgraph.planning.problem import MovingObstacle, MovingProblem, StaticProblem, obstacle_map, problem_from_dict
from calgraph.planning.verify import moving_path_collisions
from calgraph.planning.vstar import VStarPlanner


def _numeric_first_meeting(d, u, v, horizon=2000.0):
    """First sign change of |d + u tau| - v tau on a fine grid, refined by Brent's method."""
    f = lambda tau: np.hypot(*(d + u * tau)) - v * tau  # noqa: E731
    taus = np.linspace(1e-9, horizon, 100001)
    vals = np.hypot(*(d[None] + u[None] * taus[:, None]).T) - v * taus
    sign = np.flatnonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))
    zero = np.flatnonzero(vals == 0)
    if len(zero) and (not len(sign) or zero[0] <= sign[0]):
        return taus[zero[0]]
    if not len(sign):
        # tangential touch (double root): the minimum reaches zero
        k = int(np.argmin(vals))
        return taus[k] if abs(vals[k]) < 1e-6 else np.inf
    k = sign[0]
    return brentq(f, taus[k], taus[k + 1], xtol=1e-14)


def test_meeting_roots_match_numeric_root_finding():
    rng = np.random.default_rng(11)
    checked = {"slow": 0, "fast_meet": 0, "fast_miss": 0}
    for _ in range(150):
        d = rng.uniform(-10, 10, 2)
        u = rng.normal(size=2) * rng.uniform(0, 3)
        v = rng.uniform(0.3, 2.0)
        tau = float(first_meeting(d, u, v))
        ref = _numeric_first_meeting(d, u, v)
        kind = "slow" if np.hypot(*u) < v else ("fast_meet" if np.isfinite(ref) else "fast_miss")
        checked[kind] += 1
        if np.isfinite(ref):
            assert tau == pytest.approx(ref, rel=1e-7, abs=1e-7)
            assert np.hypot(*(d + u * tau)) == pytest.approx(v * tau, rel=1e-9)
        else:
            assert not np.isfinite(tau)
    assert min(checked.values()) > 10


def test_meeting_edge_cases():
    # equal speeds, heading at the robot: linear equation, tau = |d|^2 / (-2 d.u) = 100 / 20
    assert first_meeting([10.0, 0.0], [-1.0, 0.0], 1.0) == pytest.approx(5.0)
    # equal speeds, moving away: never
    assert not np.isfinite(first_meeting([10.0, 0.0], [1.0, 0.0], 1.0))
    # static target: tau = |d| / v
    assert first_meeting([3.0, 4.0], [0.0, 0.0], 2.0) == pytest.approx(2.5)
    # a window excludes the root
    assert not np.isfinite(first_meeting([3.0, 4.0], [0.0, 0.0], 2.0, lo=0.0, hi=2.0))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_static_obstacles_give_vstar_length_over_speed(seed):
    d = random_map(8, seed, extent_m=30.0)
    sprob = problem_from_dict(d)
    ref = VStarPlanner(obstacle_map(sprob), cache=False).plan(sprob.start, sprob.goal)
    for speed in (1.0, 2.5):
        obs = [MovingObstacle.constant(p) for p in sprob.obstacles]
        mprob = MovingProblem(obs, sprob.start, sprob.goal, (speed,), allow_wait=True)
        r = plan_moving(mprob)
        assert r.found
        assert r.arrival_time == pytest.approx(ref.length / speed, rel=1e-9)
        assert r.length == pytest.approx(ref.length, rel=1e-9)
    # with several speeds the fastest is used
    r = plan_moving(MovingProblem(obs, sprob.start, sprob.goal, (0.5, 1.0, 2.0)))
    assert r.arrival_time == pytest.approx(ref.length / 2.0, rel=1e-9)


@pytest.mark.parametrize("n, seed", [(5, 0), (15, 1), (30, 2), (30, 3)])
def test_moving_paths_are_collision_free_by_dense_sampling(n, seed):
    d = random_moving_scene(n, seed, extent_m=40.0, fill=0.2, max_obstacle_speed=0.8)
    prob = problem_from_dict(d)
    r = plan_moving(prob, max_expansions=3000)
    assert r.found, r.reason
    assert moving_path_collisions(prob.obstacles, r.path, dt_s=2e-3) == []
    assert r.arrival_time >= np.hypot(*(prob.goal - prob.start)) / prob.speed - 1e-9
    assert np.all(np.diff(r.path[:, 2]) > 0)
    # every leg respects the robot's speed
    legs = np.hypot(*np.diff(r.path[:, :2], axis=0).T) / np.diff(r.path[:, 2])
    assert np.all(legs <= prob.speed * (1 + 1e-9))


def test_waiting_for_an_obstacle_to_clear_the_goal():
    # a square covering the goal leaves upwards at 0.2 m/s; its bottom edge clears the goal at t = 5 s
    box = MovingObstacle.constant([[9, -1], [11, -1], [11, 1], [9, 1]], velocity=[0.0, 0.2])
    arrival = {}
    for wait in (True, False):
        prob = MovingProblem([box], np.array([8.0, 0.0]), np.array([10.0, 0.0]), (1.0,), allow_wait=wait)
        r = plan_moving(prob)
        assert r.found, r.reason
        assert r.arrival_time >= 5.0 - 1e-9
        assert moving_path_collisions(prob.obstacles, r.path, dt_s=1e-3) == []
        waits = np.all(np.diff(r.path[:, :2], axis=0) == 0, axis=1)
        assert waits.any() == wait
        assert len(r.speeds) == len(r.path) - 1 and np.all(r.speeds[waits] == 0)
        arrival[wait] = r.arrival_time
    # without waiting the robot has to keep moving and arrives later
    assert arrival[True] < arrival[False] - 0.5


@pytest.mark.parametrize("seed", [0, 2])
def test_more_speeds_never_arrive_later(seed):
    d = random_moving_scene(10, seed, extent_m=40.0, fill=0.3, max_obstacle_speed=0.9)
    one = plan_moving(problem_from_dict(d))
    d["speeds"] = [0.5, 1.0]
    prob = problem_from_dict(d)
    two = plan_moving(prob)
    assert one.found and two.found
    assert two.arrival_time <= one.arrival_time + 1e-9
    assert moving_path_collisions(prob.obstacles, two.path, dt_s=2e-3) == []
    legs = np.hypot(*np.diff(two.path[:, :2], axis=0).T) / np.diff(two.path[:, 2])
    np.testing.assert_allclose(legs[legs > 0], two.speeds[legs > 0], rtol=1e-9)


def test_relative_motion_check_against_dense_sampling():
    """legs_blocked agrees with GEOS point sampling on random legs among moving obstacles."""
    d = random_moving_scene(10, 4, extent_m=30.0, fill=0.3)
    prob = problem_from_dict(d)
    scene = MovingScene.build(prob.obstacles)
    rng = np.random.default_rng(2)
    m = 250
    W = rng.uniform(0, 30, (m, 2))
    X = rng.uniform(0, 30, (m, 2))
    t0 = rng.uniform(0, 20, m)
    t1 = t0 + rng.uniform(0.5, 10, m)
    # keep legs whose endpoints are free at their times
    free = [not scene.inside_at(W[k], t0[k]) and not scene.inside_at(X[k], t1[k]) for k in range(m)]
    W, X, t0, t1 = W[free], X[free], t0[free], t1[free]
    mine = scene.legs_blocked(W, t0, X, t1)
    ref = np.array(
        [
            bool(moving_path_collisions(prob.obstacles, [[*W[k], t0[k]], [*X[k], t1[k]]], dt_s=1e-3, depth_m=1e-4))
            for k in range(len(W))
        ]
    )
    # sampling can only miss a brief, shallow clip; it never sees a collision the exact test misses
    assert not np.any(ref & ~mine)
    assert (mine & ~ref).sum() <= 0.02 * len(W)
    assert mine.sum() > 30 and (~mine).sum() > 30


def test_obstacle_faster_than_the_robot_gives_no_path_with_reason():
    wall = MovingObstacle.constant([[2, -100], [3, -100], [3, 100], [2, 100]], velocity=[-3.0, 0.0])
    prob = MovingProblem([wall], np.array([0.0, 0.0]), np.array([10.0, 0.0]), (1.0,), allow_wait=True)
    r = plan_moving(prob)
    assert not r.found
    assert "faster than the robot" in r.reason and "[0]" in r.reason


def test_bad_moving_inputs():
    with pytest.raises(InputError, match=r"\[speed\]"):
        problem_from_dict({"obstacles": [], "start": [0, 0], "goal": [1, 1], "speed": 0})
    with pytest.raises(InputError, match=r"\[speed\]"):
        problem_from_dict({"obstacles": [{"vertices": [[0, 0], [1, 0], [0, 1]]}], "start": [5, 5], "goal": [1, 9]})
    with pytest.raises(InputError, match=r"obstacles\[0\].waypoints"):
        problem_from_dict(
            {
                "obstacles": [{"vertices": [[0, 0], [1, 0], [0, 1]], "waypoints": [[0, 0, 0], [0, 1, 1]]}],
                "start": [5, 5],
                "goal": [9, 9],
                "speed": 1,
            }
        )
    box = MovingObstacle.constant([[0, 0], [2, 0], [2, 2], [0, 2]])
    with pytest.raises(InputError, match=r"\[start\]"):
        plan_moving(MovingProblem([box], np.array([1.0, 1.0]), np.array([5.0, 5.0]), (1.0,)))
    with pytest.raises(InputError, match=r"\[speed\]"):
        plan_moving(MovingProblem([box], np.array([5.0, 1.0]), np.array([5.0, 5.0]), (0.0,)))
    with pytest.raises(InputError, match=r"\[goal\]"):
        plan_moving(MovingProblem([box], np.array([5.0, 1.0]), np.array([1.0, 1.0]), (1.0,)))


def test_static_problem_type_is_accepted_via_constant_obstacles():
    sq = [[0, 0], [2, 0], [2, 2], [0, 2]]
    sprob = StaticProblem.make([sq], [-1.0, 1.0], [3.0, 1.0])
    obs = [MovingObstacle.constant(p) for p in sprob.obstacles]
    r = plan_moving(MovingProblem(obs, sprob.start, sprob.goal, (2.0,)))
    # around a corner: 2 * hypot(1, 1) + 2 at 2 m/s
    assert r.arrival_time == pytest.approx((2 * np.hypot(1, 1) + 2) / 2.0, rel=1e-12)


def test_goal_closed_for_good_is_reported():
    # a square slides onto the goal and stops there at t = 2 s; the robot needs 10 s
    box = MovingObstacle.from_waypoints([[20, -1], [22, -1], [22, 1], [20, 1]], [[0, 0, 0], [2, -11, 0]])
    prob = MovingProblem([box], np.array([0.0, 0.0]), np.array([10.0, 0.0]), (1.0,))
    r = plan_moving(prob)
    assert not r.found
    assert "stand on the goal from t = 2.00 s" in r.reason
