"""The entity layout: one blueprint per recording job, and writers that never import Rerun."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from calgraph.estimation.cli import COMMANDS, _load
from calgraph.estimation.state import GRID, ROOTS, VIEWS, SharedState, log_posegraph
from calgraph.estimation.state.rerun_sink import make_blueprint

ROOT = Path(__file__).resolve().parents[3]


def test_every_recording_job_has_views_under_the_documented_roots():
    recording = [name for name in COMMANDS if getattr(_load(name), "RECORDS", True)]
    assert sorted(VIEWS) == sorted(recording)
    assert GRID <= set(VIEWS)
    for name, views in VIEWS.items():
        assert all(v.origin.split("/", 1)[0] in ROOTS for v in views), name
        make_blueprint(views, grid=name in GRID)


def test_the_layout_and_the_state_import_no_rerun():
    code = (
        "import sys\n"
        "import calgraph.estimation.state, calgraph.estimation.state.layout\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rerun', 'gtsam', 'casadi', 'cv2')))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_a_writer_writes_state_records_only():
    from calgraph.estimation.posegraph import PoseGraph, solve_posegraph

    g = PoseGraph(dim=2)
    g.poses = {0: [0.0, 0.0, 0.0], 1: [1.0, 0.0, 0.0]}
    g.fixed = {0}
    g.add_edge(0, 1, [1.0, 0.0, 0.0], [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    sol = solve_posegraph(g, init="file")
    state = SharedState()
    log_posegraph(state, g, g.poses, sol)
    assert {w.record.path for w in state.history} >= {"posegraph/cost", "posegraph/optimised/trajectory"}
