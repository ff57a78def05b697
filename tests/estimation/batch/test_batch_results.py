"""The results file: torn tails and corruption, one writer at a time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from batch_helpers import linear_fit_spec as _spec

from calgraph.estimation import batch
from calgraph.estimation.errors import InputError


def test_results_file_torn_tail_and_corruption(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    spec = _spec(seeds=[0, 1])
    batch.run_sweep(spec, results=out)
    good = out.read_bytes()
    out.write_bytes(good + b'{"task_id": "ab')
    assert len(batch.read_results(out)) == 8
    rep = batch.run_sweep(spec, results=out, resume=True)
    assert rep.n_ran == 0 and out.read_bytes() == good  # the torn tail was cut off
    lines = good.splitlines(keepends=True)
    out.write_bytes(b"".join(lines[:3]) + b"{not json\n" + b"".join(lines[3:]))
    with pytest.raises(InputError) as e:
        batch.read_results(out)
    assert e.value.line == 4 and e.value.path == str(out)


def test_a_results_file_has_one_writer(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    spec = _spec(seeds=[0])
    second: list[Any] = []

    def start_another(rec: dict[str, Any]) -> None:
        if not second:
            with pytest.raises(InputError, match="in use") as e:
                batch.run_sweep(spec, results=out, resume=True)
            second.append(e.value)

    batch.run_sweep(spec, results=out, on_record=start_another)
    assert second and len(batch.read_results(out)) == 4


def test_unreadable_results_files_are_named_errors(tmp_path: Path) -> None:
    (tmp_path / "d.jsonl").mkdir()
    with pytest.raises(InputError, match="is a directory; expected a results file") as e:
        batch.read_results(tmp_path / "d.jsonl")
    assert e.value.path == str(tmp_path / "d.jsonl")
    out = tmp_path / "r.jsonl"
    good = b'{"task_id": "a", "status": "ok"}\n'
    for bad, words in (
        (b"\x89PNG\xff\n", "not UTF-8 text"),
        (b"[" * 50_000 + b"\n", "RecursionError"),
        (b'{"task_id": ' + b"9" * 5000 + b"}\n", "ValueError"),
        (b'{"task_id": ["a"]}\n', "task_id is a list"),
    ):
        out.write_bytes(good + bad)
        with pytest.raises(InputError, match=words) as e:
            batch.read_results(out)
        assert e.value.path == str(out) and e.value.line == 2
    out.write_bytes(good)
    assert batch.read_results(out) == [{"task_id": "a", "status": "ok"}]
