"""What the CLI says: output paths once at the end on stderr, labelled progress, formatted numbers,
datasets of the right kind, no meaningless --seed, the datasets table's units and frames column."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from calgraph import datasets
from calgraph.estimation.cli import range as range_cli
from calgraph.estimation.jobs.mapmerge import mapmerge
from calgraph.estimation.jobs.range import range_image


def _wrote(stderr: str) -> list[str]:
    return [m.group(1) for m in re.finditer(r"^wrote (\S+)", stderr, flags=re.MULTILINE)]


@pytest.mark.parametrize(
    ("argv", "paths"),
    [
        (("range", "--save-range", "r.npy", "--out", "r.rrd"), ["r.rrd", "r.npy"]),
        (("posegraph", "--write", "opt.g2o"), ["posegraph.rrd", "opt.g2o"]),
        (("plan",), ["plan.rrd"]),
        (("cluster", "--out", "c.rrd"), ["c.rrd"]),
        (("mapmerge",), ["mapmerge.rrd"]),
        (("handeye",), ["handeye.rrd"]),
    ],
)
def test_every_output_path_is_printed_once_at_the_end_on_stderr(
    cli: Any, tmp_path: Path, argv: tuple[str, ...], paths: list[str]
) -> None:
    r = cli(*argv)
    assert r.code == 0, r.stderr
    assert _wrote(r.stderr) == paths
    tail = r.stderr.rstrip("\n").splitlines()[-len(paths) :]
    assert [line.split()[1] for line in tail] == paths  # the last lines
    assert all((tmp_path / p).is_file() for p in paths)
    for p in paths:
        assert p not in r.stdout
    assert f"(open it with: rerun {paths[0]})" in r.stderr


def test_batch_and_batch_summary_name_what_they_wrote(cli: Any, tmp_path: Path) -> None:
    spec = tmp_path / "s.json"
    spec.write_text(json.dumps({"job": "linear_fit", "axes": {"noise_sigma": [0.1, 1.0]}, "seeds": {"count": 3}}))
    r = cli("batch", "s.json", "--results", "out.jsonl")
    assert r.code == 0, r.stderr
    assert _wrote(r.stderr) == ["out.jsonl"] and "out.jsonl" not in r.stdout
    r = cli("batch-summary", "out.jsonl", "--metrics", "slope_err", "--plot", "p.png", "--markdown", "t.md")
    assert r.code == 0, r.stderr
    assert _wrote(r.stderr) == ["p.png", "t.md"]
    assert (tmp_path / "p.png").is_file() and (tmp_path / "t.md").is_file()


def test_the_range_job_labels_its_rendering_bar_with_its_size() -> None:
    bars: list[tuple[str, int | None, int]] = []

    def record(iterable: Any, *, total: int | None = None, desc: str = "") -> Any:
        items = list(iterable)
        bars.append((desc, total, len(items)))
        return iter(items)

    range_image(size="64x48", frames=3, progress=record)
    # then the estimate's own bar: 2 pyramid levels, each derivatives + 1 warped step + masks
    assert bars == [("rendering 3 frames of 64x48 px", 3, 3), ("range from flow", 6, 6)]


def test_the_mapmerge_sweep_labels_its_bar_with_the_number_of_thresholds() -> None:
    bars: list[tuple[str, int | None, int]] = []

    def record(iterable: Any, *, total: int | None = None, desc: str = "") -> Any:
        items = list(iterable)
        bars.append((desc, total, len(items)))
        return iter(items)

    out = mapmerge(sweep=True, progress=record)
    n = len(out["sweep"]["eps_grid_m"])
    assert bars == [(f"threshold sweep: {n} values of eps0", n, n)]


def test_human_numbers_are_formatted_to_their_precision() -> None:
    result = {
        "model": "pinhole",
        "shape": [5, 120, 160],
        "valid_fraction": 0.87512,
        "median_range_m": 3.3764625787734985,
        "estimate_time_s": 0.0123456,
        "megapixels_per_s": 1.5555,
    }
    text = range_cli.format_human(result)
    assert "  median range   3.376 m" in text.splitlines()
    assert "3.3764" not in text
    assert "median range   none (no valid pixel)" in range_cli.format_human({**result, "median_range_m": None})


@pytest.mark.parametrize("name", ["datasets", "batch-summary", "batch"])
def test_jobs_without_randomness_offer_no_seed(cli: Any, name: str) -> None:
    r = cli(name, "--help")
    assert r.code == 0 and "--seed" not in r.stdout
    bad = cli(name, "list" if name == "datasets" else "x", "--seed", "1")
    assert bad.code == 2 and "--seed" in bad.stderr


def test_datasets_json_has_no_seed_but_seeded_jobs_keep_it(cli: Any) -> None:
    assert "seed" not in cli("datasets", "--json").json
    assert cli("plan", "--json", "--quiet", "--seed", "3").json["seed"] == 3


@pytest.mark.parametrize(
    ("job", "kind"),
    [
        ("range", "range"),
        ("cluster", "cluster"),
        ("handeye", "handeye"),
        ("posegraph", "posegraph"),
        ("plan", "planning"),
        ("mapmerge", "mapmerge"),
    ],
)
def test_an_unknown_or_wrong_dataset_lists_only_the_names_of_its_kind(cli: Any, job: str, kind: str) -> None:
    names = sorted((d.name for d in datasets.list_datasets(kind)), key=str.lower)
    other = next(d.name for d in datasets.list_datasets() if d.kind != kind)
    for given, start in ((f"no_such_{kind}", f"unknown {kind} dataset"), (other, f"dataset {other!r} is a ")):
        r = cli(job, "--dataset", given)
        assert r.code == 2
        line = r.stderr.strip()
        assert line.count("\n") == 0 and start in line, line
        listed = line.rsplit(": ", 1)[1].split(", ")
        assert listed == names


def test_the_datasets_table_shows_units_and_frames(cli: Any) -> None:
    rows = cli("datasets", "list", "--json").json["datasets"]
    table = cli("datasets", "list").stdout.splitlines()
    header = table[0]
    assert header.split("  ")[0:1] == ["name"] and "units, frames" in header
    col = header.index("units, frames")
    assert len(table) == 1 + len(rows)
    for line, row in zip(table[1:], rows, strict=True):
        assert line.startswith(row["name"] + " ")
        assert line[col:].startswith(row["units_frames"] + "  ")
