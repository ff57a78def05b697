"""Streams: the result on stdout (text, or one JSON object with --json), progress and messages on stderr.

One test per subcommand family; ``--quiet`` empties stderr and leaves the result on stdout.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[3]

#: subcommand (with arguments) -> a line the human result starts with
JOBS: dict[str, tuple[tuple[str, ...], str]] = {
    "datasets": (("datasets", "list"), "name "),
    "range": (("range",), "range from flow (pinhole, 5 frames of 160x120 px)"),
    "cluster": (("cluster",), "mountain: 800 points in 2-D -> 4 centres"),
    "handeye": (("handeye",), "hand/eye calibration: eye_in_hand, 20 stations, graph / pose"),
    "posegraph": (("posegraph",), "3-D pose graph, 27 poses, 44 edges"),
    "plan": (("plan",), "vstar: length "),
    "mapmerge": (("mapmerge",), "# mapmerge: "),
}


def _check_streams(cli: Any, argv: tuple[str, ...], first: str) -> None:
    human = cli(*argv)
    assert human.code == 0, human.stderr
    assert human.stdout.startswith(first), human.stdout
    assert first not in human.stderr
    quiet = cli(*argv, "--quiet")
    assert quiet.code == 0
    assert quiet.stderr == ""
    assert quiet.stdout.startswith(first)
    as_json = cli(*argv, "--json")
    assert as_json.code == 0, as_json.stderr
    assert as_json.stdout.count("\n") == 1 and isinstance(json.loads(as_json.stdout), dict)
    assert first not in as_json.stderr and first not in as_json.stdout


@pytest.mark.parametrize("name", sorted(JOBS))
def test_the_result_is_on_stdout_and_quiet_silences_stderr_only(cli: Any, name: str) -> None:
    argv, first = JOBS[name]
    _check_streams(cli, argv, first)


def test_batch_and_batch_summary_print_their_tables_on_stdout(cli: Any, tmp_path: Path) -> None:
    spec = tmp_path / "sweep.json"
    spec.write_text(
        json.dumps(
            {
                "job": "linear_fit",
                "params": {"n_points": 25},
                "axes": {"noise_sigma": [0.1, 1.0]},
                "seeds": {"start": 0, "count": 3},
            }
        )
    )
    _check_streams(cli, ("batch", str(spec), "--summary", "--resume"), "batch linear_fit: 6 task(s), ran ")
    _check_streams(cli, ("batch-summary", "sweep.jsonl"), "6 record(s), 0 failed, from sweep.jsonl")
    table = cli("batch-summary", "sweep.jsonl", "--metrics", "slope_err").stdout.splitlines()
    assert "| noise_sigma | n | failed | slope_err median | slope_err p90 |" in table


@pytest.mark.slow
def test_demo_prints_its_stage_table_on_stdout(cli: Any) -> None:
    _check_streams(cli, ("demo", "--small"), "stage ")


def test_datasets_list_pipes_into_grep() -> None:
    """``calgraph datasets list | grep posegraph``, as a shell would run it."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = f"{sys.executable} -m calgraph datasets list | grep -c posegraph"
    out = subprocess.run(["sh", "-c", cmd], env=env, capture_output=True, text=True, timeout=60, check=True)
    listed = subprocess.run(
        [sys.executable, "-m", "calgraph", "datasets", "list", "--kind", "posegraph", "--json"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert int(out.stdout) == len(json.loads(listed.stdout)["datasets"])
