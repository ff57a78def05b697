"""The end-to-end demo at reduced size: every stage's error against the simulated truth, and the recording."""

from __future__ import annotations

import numpy as np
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
    # each centre's own error, against the true object nearest it (recomputed here from the truth)
    objs = m["clustering"]["objects"]
    assert len(objs) == m["clustering"]["centers"] == sum(len(a.local_map.points) for a in result.areas)
    T_world_map = {a.name: a.T_world_map_true for a in result.areas}
    for o in objs:
        c_world = (T_world_map[o["area"]] @ np.r_[o["center_m"], 1.0])[:3]
        d = np.linalg.norm(result.world.objects_center_m - c_world, axis=1)
        assert o["true_object"] == int(d.argmin()) and o["error_m"] == pytest.approx(d.min(), abs=1e-9)
    # centres more than a radius from every object are counted as spurious, and are rare
    far = sum(o["error_m"] > result.world.object_radius_m for o in objs)
    assert m["clustering"]["spurious_centers"] == far <= 1
    assert sorted(o["error_m"] for o in objs)[-1 - far] < 0.1  # every other centre is on its object
    # map integration: T_a_b against the true relative pose of the two map frames
    assert m["map integration"]["matches"] >= 3
    assert m["map integration"]["rot_err_deg"] < 3.0 and m["map integration"]["trans_err_m"] < 0.15
    assert m["map integration"]["wrong_matches"] == 0
    # the loop closure from the merged map never makes the trajectory worse than odometry alone by more
    # than the optimised trajectory's predicted 1-sigma ATE (from the pose marginals), and the closure's
    # error is consistent with its covariance (NEES below the chi-square 3-dof 99.9 % bound)
    assert m["pose graph"]["ate_after_m"] - m["pose graph"]["ate_before_m"] <= m["pose graph"]["ate_sigma_m"]
    assert 0.0 < m["pose graph"]["closure_nees"] < 16.27
    assert m["pose graph"]["closure_nees"] <= m["pose graph"]["closure_nees_merge_cov"]  # the drift widens it
    assert 0.0 < m["pose graph"]["ate_sigma_m"] < 0.2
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
        "/perception/cluster/A/objects",
        "/perception/cluster/B/center_error_m/c0",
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
