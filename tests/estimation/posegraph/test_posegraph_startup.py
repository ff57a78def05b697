"""Start-up of ``calgraph posegraph``: what its ``--help`` and a certified Newton run import, and the quick exit."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calgraph.datasets.gtsam_data import posegraph_file
from calgraph.datasets.posegraph_io import read_g2o
from calgraph.estimation.posegraph import options
from calgraph.estimation.posegraph.solve import SOLVERS, solve_posegraph
from calgraph.estimation.state.rerun_sink import read_entity_rows

ROOT = Path(__file__).resolve().parents[3]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def _modules_after(argv: list[str], cwd: Path) -> tuple[int, list[str]]:
    """Run ``main(argv)`` in a fresh interpreter; its exit code and the heavy modules it imported."""
    code = (
        "import sys, contextlib, io\n"
        "from calgraph.estimation.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
        "    try:\n"
        f"        rc = main({argv!r})\n"
        "    except SystemExit as exc:\n"
        "        rc = exc.code\n"
        "heavy = ('gtsam', 'scipy', 'rerun', 'casadi', 'cv2', 'shapely', 'calgraph.datasets.demo_world')\n"
        "print(rc, sorted(m for m in sys.modules if m in heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=ENV, cwd=cwd, capture_output=True, text=True, check=True)
    rc, mods = out.stdout.split(" ", 1)
    return int(rc), eval(mods)  # noqa: S307  (our own print of a list of names)


def test_subcommand_help_imports_no_solver_no_recorder_no_dataset_registry(tmp_path):
    rc, mods = _modules_after(["posegraph", "--help"], tmp_path)
    assert rc == 0 and mods == []


def test_certified_newton_run_never_imports_gtsam(tmp_path):
    path = posegraph_file("pose3example-grid").path
    rc, mods = _modules_after(["posegraph", "--input", str(path), "--certify", "--out", "r.rrd"], tmp_path)
    assert rc == 0
    assert "gtsam" not in mods and {"scipy", "rerun"} <= set(mods)  # the solver's sparse algebra, the recording
    assert (tmp_path / "r.rrd").is_file()


def test_quick_exit_loses_nothing(tmp_path):
    """``python -m calgraph posegraph`` ends with ``os._exit`` after a success: the result on stdout, the
    messages on stderr and the recording (checked complete by the sink) are all there, and the exit code is 0;
    a failing run exits as before (code 2, one line)."""
    path = posegraph_file("pose3example-grid").path
    cmd = [sys.executable, "-m", "calgraph", "posegraph", "--input", str(path), "--certify", "--json"]
    r = subprocess.run([*cmd, "--out", "q.rrd"], env=ENV, cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["certified"] is True and out["optimizer"] == "newton"
    assert "wrote q.rrd" in r.stderr
    rows = read_entity_rows(tmp_path / "q.rrd")
    assert rows["/posegraph/cost"] == out["iterations"] + 1
    bad = subprocess.run([*cmd, "--out", "q.txt"], env=ENV, cwd=tmp_path, capture_output=True, text=True)
    assert bad.returncode == 2 and "must end in .rrd" in bad.stderr
    assert json.loads(bad.stdout)["exit_code"] == 2


def test_solvers_vocabulary_is_gtsams_batch_optimisers_then_isam2_and_newton():
    from calgraph.estimation.solve import OPTIMIZERS

    assert SOLVERS == options.OPTIMIZERS == (*OPTIMIZERS, "isam2", "newton")


def test_newton_solution_builds_its_gtsam_problem_on_demand_with_the_same_cost():
    """Newton needs no gtsam; the gtsam Frobenius problem built afterwards evaluates to the same SE-Sync f."""
    g = read_g2o(posegraph_file("pose3example-grid").path)
    sol = solve_posegraph(g, optimizer="newton", weights="sesync", init="chordal")
    assert sol.values is None and sol.problem is None
    values, problem = sol.gtsam_problem(g)
    assert float(problem.edge_graph.error(values)) == pytest.approx(sol.final_cost, rel=1e-12)
    start = solve_posegraph(g, optimizer="gn", weights="sesync", init="chordal", max_iterations=0)
    assert sol.initial_cost == pytest.approx(start.initial_cost, rel=1e-12)
    assert sol.gtsam_problem(g)[1] is problem  # built once
    assert np.isfinite(sol.final_cost)


def test_magnitude_checks_name_the_first_offending_vertex_or_edge_line(tmp_path):
    """The vectorised checks of the job report what the per-edge loop did: the first vertex, else the first
    edge (information before measurement on one edge), with the edge's line."""
    from calgraph.estimation.errors import InputError
    from calgraph.estimation.jobs.posegraph import posegraph

    info = " ".join(["1", "0", "0", "1", "0", "1"])
    rows = ["VERTEX_SE2 0 0 0 0", "VERTEX_SE2 1 1 0 0", "VERTEX_SE2 2 2 0 0"]
    cases = [
        (rows + [f"EDGE_SE2 0 1 1 0 0 {info}", f"EDGE_SE2 1 2 1e200 0 0 {info}"], r"edge 1-2: a measurement", 5),
        (rows + ["EDGE_SE2 0 1 1 0 0 1e150 0 0 1e150 0 1e150", f"EDGE_SE2 1 2 1e2 0 0 {info}"], r"edge 0-1: an in", 4),
        (["VERTEX_SE2 0 0 0 0", "VERTEX_SE2 1 1e300 0 0", "VERTEX_SE2 2 2 0 0", f"EDGE_SE2 0 1 1 0 0 {info}",
          f"EDGE_SE2 1 2 1 0 0 {info}"], r"vertex 1: a pose value", None),
    ]  # fmt: skip
    for k, (lines, message, line) in enumerate(cases):
        p = tmp_path / f"m{k}.g2o"
        p.write_text("\n".join(lines) + "\n")
        with pytest.raises(InputError, match=message) as exc:
            posegraph(input=str(p))
        assert exc.value.line == line
