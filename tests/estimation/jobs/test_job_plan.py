"""The ``calgraph plan`` CLI: JSON output, recordings, bad files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from calgraph.estimation.state import SharedState
from calgraph.estimation.state.rerun_sink import read_entity_rows
from calgraph.planning.estar import plan_moving
from calgraph.planning.problem import load_problem, problem_from_dict
from calgraph.planning.verify import moving_path_collisions

EXAMPLES = Path(__file__).resolve().parents[3] / "datasets" / "examples"


def test_static_example_all_algorithms_agree(cli):
    lengths = {}
    for algo in ("vstar", "vgraph", "astar", "estar"):
        run = cli("plan", "--input", str(EXAMPLES / "plan_static.json"), "--algorithm", algo, "--json", "--quiet")
        assert run.code == 0, run.stderr
        out = run.json
        assert out["found"] is True
        assert {"path", "length", "expanded", "visibility_tests"} <= set(out)
        lengths[algo] = out["length"]
    assert len({round(v, 9) for v in lengths.values()}) == 1


def test_moving_example_json_and_recording(cli, tmp_path):
    rrd = tmp_path / "m.rrd"
    run = cli("plan", "--input", str(EXAMPLES / "plan_moving.json"), "--out", str(rrd), "--json", "--quiet")
    assert run.code == 0, run.stderr
    out = run.json
    assert out["found"] and out["moving"]
    path = np.asarray(out["path"])
    assert path.shape[1] == 3 and out["arrival_time"] == pytest.approx(path[-1, 2])
    prob = load_problem(EXAMPLES / "plan_moving.json")
    from calgraph.planning.geometry import inflate
    from calgraph.planning.problem import MovingObstacle

    grown = [
        MovingObstacle(inflate([o.polygon], prob.robot_radius_m)[0], o.times, o.offsets, o.final_velocity)
        for o in prob.obstacles
    ]
    assert moving_path_collisions(grown, path, dt_s=2e-3) == []
    rows = read_entity_rows(rrd)
    for ent in ("planning/obstacles", "planning/path", "planning/scene/robot", "planning/scene/obstacles"):
        assert any(k.strip("/") == ent for k in rows), (ent, sorted(rows))


def test_datasets_run(cli):
    for name in ("planning_static", "planning_moving"):
        run = cli("plan", "--dataset", name, "--json", "--quiet", "--seed", "3")
        assert run.code == 0, run.stderr
        assert run.json["found"]


@pytest.mark.parametrize(
    "doc, field",
    [
        ({"obstacles": [[[0, 0], [1, 1], [1, 0], [0, 1]]], "start": [5, 5], "goal": [6, 6]}, "obstacles[0]"),
        ({"obstacles": [], "start": [math.nan, 0], "goal": [6, 6]}, "start"),
        ({"obstacles": [[[0, 0], [2, 0], [2, 2], [0, 2]]], "start": [1, 1], "goal": [6, 6]}, "start"),
        ({"obstacles": [], "start": [0, 0], "goal": [6, 6], "speed": 0}, "speed"),
        ({"obstacles": [], "start": [0, 0], "goal": [6, 6], "robot_radius": -1}, "robot_radius"),
        ({"obstacles": [], "start": [0, 0], "goal": [6, 6], "colour": "red"}, "colour"),
    ],
)
def test_bad_files_exit_2_naming_file_and_field(cli, tmp_path, doc, field):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(doc).replace("NaN", "NaN"))
    run = cli("plan", "--input", str(f), "--json", "--quiet")
    assert run.code == 2
    assert "bad.json" in run.json["error"] and field in run.json["error"]


def test_moving_algorithm_mismatch_and_broken_json(cli, tmp_path):
    run = cli("plan", "--input", str(EXAMPLES / "plan_moving.json"), "--algorithm", "vstar", "--json", "--quiet")
    assert run.code == 2 and "estar" in run.json["error"]
    f = tmp_path / "broken.json"
    f.write_text('{"obstacles": [\n  [1, 2],\n')
    run = cli("plan", "--input", str(f), "--json", "--quiet")
    assert run.code == 2 and "broken.json:" in run.json["error"]


def test_unreachable_goal_is_reported_not_raised(cli, tmp_path):
    f = tmp_path / "fast.json"
    wall = {"vertices": [[2, -100], [3, -100], [3, 100], [2, 100]], "velocity": [-3.0, 0.0]}
    f.write_text(json.dumps({"obstacles": [wall], "start": [0, 0], "goal": [10, 0], "speed": 1.0}))
    run = cli("plan", "--input", str(f), "--json", "--quiet")
    assert run.code == 0
    assert run.json["found"] is False and "faster than the robot" in run.json["reason"]


def test_log_plan_writes_into_a_shared_state():
    from calgraph.estimation.state.layout import log_plan

    prob = problem_from_dict(json.loads((EXAMPLES / "plan_moving.json").read_text()))
    res = plan_moving(prob)
    state = SharedState()
    log_plan(state, prob, res, prefix="planning", frames=10)
    paths = {w.record.path for w in state.history}
    assert {"planning/obstacles", "planning/path", "planning/scene/robot"} <= paths
    times = sorted({w.time_s for w in state.writes_under("planning/scene/robot")})
    assert len(times) == 10 and times[-1] == pytest.approx(res.arrival_time)
