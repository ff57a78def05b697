"""Files that are not what they claim (issue 16): every reader names the file, exit 2, no traceback.

Binary bytes, a directory, a 300-character name, a missing file and JSON nested too deeply, for
each JSON/CSV/text reader, through the one helper that opens input files
(:func:`calgraph.estimation.files.read_text` / :func:`~calgraph.estimation.files.load_json`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from calgraph.datasets.cluster_synth import load_points_csv
from calgraph.datasets.handeye_json import load_handeye_json
from calgraph.datasets.handeye_real import read_camera_info, read_pose_file
from calgraph.datasets.mapmerge_json import read_mapmerge_json
from calgraph.estimation.errors import InputError
from calgraph.estimation.files import MAX_JSON_DEPTH, load_json, read_text
from calgraph.planning.problem import load_problem

READERS: dict[str, Callable[[Path], Any]] = {
    "handeye": load_handeye_json,
    "mapmerge": read_mapmerge_json,
    "plan": load_problem,
    "cluster": load_points_csv,
    "camera_info": read_camera_info,
    "pose_file": read_pose_file,
}
# 0xff 0xfe: not UTF-8; the NUL and PNG-like bytes of a binary file, after a first line
BINARY = b'{"a": 1}\n\x89PNG\r\n\x1a\n\xff\xfe\x00\x00'


def _case(tmp_path: Path, kind: str) -> tuple[Path, str]:
    if kind == "binary":
        p = tmp_path / "in.bin"
        p.write_bytes(BINARY)
        return p, "not UTF-8 text (byte 0x89 at offset 9); is it a binary file?"
    if kind == "directory":
        p = tmp_path / "adir.json"
        p.mkdir()
        return p, "is a directory; expected a"
    if kind == "long_name":
        return tmp_path / ("n" * 300 + ".json"), "file name too long"
    return tmp_path / "nope.json", "not found"


@pytest.mark.parametrize("kind", ["binary", "directory", "long_name", "missing"])
@pytest.mark.parametrize("reader", sorted(READERS))
def test_unreadable_files_are_input_errors_naming_the_file(tmp_path: Path, reader: str, kind: str) -> None:
    p, words = _case(tmp_path, kind)
    with pytest.raises(InputError) as e:
        READERS[reader](p)
    assert words in str(e.value)
    assert e.value.path is not None
    if kind == "long_name":  # shortened in the message, but still recognisable
        full = str(p)
        assert e.value.path == f"{full[:60]}...({len(full)} characters)...{full[-40:]}"
    else:
        assert e.value.path == str(p)
    if kind == "binary":
        assert e.value.line == 2


@pytest.mark.parametrize("reader", ["handeye", "mapmerge", "plan"])
def test_json_nested_too_deeply(tmp_path: Path, reader: str) -> None:
    p = tmp_path / "deep.json"
    for depth in (50_000, MAX_JSON_DEPTH + 1):  # past Python's recursion limit, and just past ours
        p.write_text("[" * depth + "]" * depth)
        with pytest.raises(InputError, match=f"nested deeper than the limit of {MAX_JSON_DEPTH}") as e:
            READERS[reader](p)
        assert e.value.path == str(p)


def test_depth_and_size_limits_at_their_boundary(tmp_path: Path) -> None:
    p = tmp_path / "d.json"
    p.write_text("[" * 5 + "]" * 5)
    assert load_json(p, max_depth=5) == [[[[[]]]]]
    with pytest.raises(InputError, match="limit of 4"):
        load_json(p, max_depth=4)
    p.write_bytes(b"x" * 100)
    assert read_text(p, max_bytes=100) == "x" * 100
    with pytest.raises(InputError, match="larger than the limit of 99 bytes"):
        read_text(p, max_bytes=99)


@pytest.mark.parametrize("command", ["handeye", "mapmerge", "plan", "cluster"])
def test_cli_directory_and_binary_inputs_exit_2(cli, tmp_path: Path, command: str) -> None:
    (tmp_path / "adir").mkdir()
    (tmp_path / "bin.json").write_bytes(BINARY)
    for name, words in (("adir", "is a directory"), ("bin.json", "not UTF-8 text")):
        r = cli(command, "--input", name, "--json")
        assert r.code == 2, r.stderr
        assert r.json["exit_code"] == 2 and name in r.json["error"] and words in r.json["error"]
        assert "Traceback" not in r.stderr
