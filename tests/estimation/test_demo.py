"""The end-to-end demo at reduced size: every stage's error against the simulated truth, and the recording."""

from __future__ import annotations

import pytest

from calgraph.datasets.demo_world import DemoConfig
from calgraph.estimation.demo import run_demo
from calgraph.estimation.state import SharedState
from calgraph.estimation.state.rerun_sink import open_recording, read_entity_rows

#: the whole end-to-end pipeline runs for these tests (several seconds each)
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo.rrd"
    state = SharedState()
    state.add_sink(open_recording("demo", out=out))
    result = run_demo(DemoConfig.small(seed=2), state, progress=_record_progress)
    state.close()
    return result, read_entity_rows(out)


#: (desc, total, items yielded) of every progress bar the demo fixture's run asked for
BARS: list[list] = []


def _record_progress(iterable, *, total=None, desc=""):
    bar = [desc, total, 0]
    BARS.append(bar)
    for item in iterable:
        bar[2] += 1
        yield item


def test_the_progress_bars_say_what_they_count(demo):
    result, _ = demo
    world = result.world
    assert [tuple(b) for b in BARS] == [
        (f"range from flow, area A: {len(world.views_a)} views", len(world.views_a), len(world.views_a)),
        (f"range from flow, area B: {len(world.views_b)} views", len(world.views_b), len(world.views_b)),
    ]


def test_each_stage_is_close_to_the_simulated_truth(demo):
    result, _ = demo
    m = {r.stage: r.metrics for r in result.reports}
    # hand/eye: 10 stations at 0.1 deg / 1 mm noise; the graph reports ~0.1 deg / ~1 mm 1-sigma
    assert m["hand/eye"]["rot_err_deg"] < 0.5 and m["hand/eye"]["trans_err_mm"] < 5.0
    assert m["hand/eye"]["casadi_rot_diff_deg"] < 1e-4  # the CasADi re-solve agrees
    # range from flow on the rendered scene, checked against the renderer's exact range
    assert m["range from flow"]["median_rel_range_err"] < 0.05
    # object centres from clustering + sphere fits, against the true sphere centres
    assert m["clustering"]["median_center_err_m"] < 0.08
    # map integration: T_a_b against the true relative pose of the two map frames
    assert m["map integration"]["matches"] >= 3
    assert m["map integration"]["rot_err_deg"] < 3.0 and m["map integration"]["trans_err_m"] < 0.15
    # the loop closure from the merged map improves the trajectory over odometry alone
    assert m["pose graph"]["ate_after_m"] < m["pose graph"]["ate_before_m"]
    # planning: V*GRAPH equals VGRAPH, stays clear of the true objects; E*GRAPH's path meets nobody
    assert m["planning"]["length_m"] == pytest.approx(m["planning"]["vgraph_length_m"], rel=1e-9)
    assert m["planning"]["true_clearance_m"] > 0.0
    assert m["planning"]["estar_collisions"] == 0
    assert m["planning"]["estar_arrival_s"] >= m["planning"]["length_m"] / result.world.config.robot_speed_mps - 1e-9


def test_the_recording_holds_every_stage(demo):
    _, rows = demo
    for root in (
        "/world",
        "/calibration",
        "/perception/range",
        "/perception/cluster",
        "/mapmerge",
        "/posegraph",
        "/planning/static",
        "/planning/moving",
        "/summary",
    ):
        assert any(p == root or p.startswith(root + "/") for p in rows), root
    assert rows["/world/base"] == 2 * len(result_poses(demo))  # Transform3D + axes, once per base pose


def test_the_cli_runs_the_demo_and_prints_one_json_object(cli):
    r = cli("demo", "--small", "--seed", "2", "--json", "--quiet")
    assert r.code == 0, r.stderr
    stages = r.json["stages"]
    assert set(stages) == {"hand_eye", "range_from_flow", "clustering", "map_integration", "pose_graph", "planning"}
    assert r.json["recording"] == "demo.rrd"


def result_poses(demo) -> dict:
    return demo[0].posegraph.poses
