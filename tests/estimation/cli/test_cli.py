import json

import pytest

from calgraph.estimation.cli import COMMANDS


def test_top_level_help_lists_every_command(cli):
    r = cli("--help")
    assert r.code == 0
    for name in COMMANDS:
        assert name in r.stdout


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_subcommand_has_help_with_common_options(cli, name):
    r = cli(name, "--help")
    assert r.code == 0
    assert "--json" in r.stdout and "--quiet" in r.stdout
    # --seed only where something is random (test_cli_output checks the others have none)
    assert ("--seed" in r.stdout) == (name not in ("datasets", "batch", "batch-summary"))


def test_datasets_list_names_the_gtsam_shipped_pose_graphs_with_sizes(cli):
    r = cli("datasets", "list", "--json")
    assert r.code == 0
    rows = {d["name"]: d for d in r.json["datasets"]}
    assert rows["sphere2500"]["size"] == "4949 edges (no vertices)"
    assert rows["pose3example"]["size"] == "5 vertices, 6 edges"
    assert rows["w10000"]["available"] is True


def test_json_mode_prints_exactly_one_object_on_stdout(cli):
    r = cli("datasets", "--json")
    assert r.code == 0
    assert r.stdout.count("\n") == 1
    json.loads(r.stdout)


@pytest.mark.parametrize(
    "argv",
    [("datasets", "--bogus"), ("datasets", "--seed", "x"), ("nosuchjob",), ("datasets", "--kind")],
)
def test_bad_arguments_exit_2_with_one_line(cli, argv):
    r = cli(*argv)
    assert r.code == 2
    assert r.stderr.strip().count("\n") == 0, r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("name", ["cluster", "range", "mapmerge", "plan", "handeye", "posegraph"])
def test_jobs_run_on_their_default_dataset(cli, name):
    r = cli(name, "--json", "--quiet")
    assert r.code == 0, r.stderr
    assert r.json["command"] == name
