"""The planning JSON reader: the shipped examples load; unknown and misplaced keys are named by their path."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calgraph.estimation.errors import InputError
from calgraph.planning.problem import MovingProblem, StaticProblem, load_problem

EXAMPLES = Path(__file__).resolve().parents[2] / "datasets" / "examples"


def test_shipped_examples_load() -> None:
    s = load_problem(EXAMPLES / "plan_static.json")
    assert isinstance(s, StaticProblem) and len(s.obstacles) == 3
    m = load_problem(EXAMPLES / "plan_moving.json")
    assert isinstance(m, MovingProblem) and len(m.obstacles) == 3
    assert m.speeds == (0.5, 1.0) and m.allow_wait and m.robot_radius_m == 0.3
    np.testing.assert_array_equal(m.obstacles[0].final_velocity, [0.0, 0.4])


def _moving() -> dict[str, Any]:
    return json.loads((EXAMPLES / "plan_moving.json").read_text())


@pytest.mark.parametrize(
    ("mutate", "field", "words"),
    [
        # a moving obstacle's velocity given at the top level
        (
            lambda d: d.update(velocity=[0, 1]),
            "velocity",
            "key 'velocity' does not belong at the top level: it belongs inside a moving obstacle object",
        ),
        # the robot's speed given inside an obstacle
        (
            lambda d: d["obstacles"][1].update(speed=2.0),
            "obstacles[1].speed",
            "key 'speed' does not belong in obstacles[1]: it belongs at the top level; "
            "accepted in obstacles[1]: vertices, velocity, waypoints",
        ),
        (
            lambda d: d["obstacles"][0].update(vel=[0, 1]),
            "obstacles[0].vel",
            "unknown key 'vel'; accepted in obstacles[0]: vertices, velocity, waypoints",
        ),
        (
            lambda d: d.update(robot_radius_m=0.3),
            "robot_radius_m",
            "unknown key 'robot_radius_m' (did you mean 'robot_radius'?); accepted at the top level: obstacles, "
            "start, goal, robot_radius, boundary, name, description, speed, speeds, allow_wait",
        ),
    ],
)
def test_unknown_and_misplaced_keys(tmp_path: Path, mutate: Any, field: str, words: str) -> None:
    d = _moving()
    mutate(d)
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(d))
    with pytest.raises(InputError) as e:
        load_problem(f)
    assert e.value.field == field and e.value.path == str(f)
    assert words in str(e.value)


def test_unknown_key_in_a_static_problem(tmp_path: Path) -> None:
    d = json.loads((EXAMPLES / "plan_static.json").read_text())
    d["goals"] = [[1, 1]]
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(d))
    with pytest.raises(InputError, match=r"\[goals\]: unknown key 'goals' \(did you mean 'goal'\?\)"):
        load_problem(f)
