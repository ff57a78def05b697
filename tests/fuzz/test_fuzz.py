"""Fuzz suite (issue 16.6): hostile files through every reader and the CLI boundary.

Every run of ``calgraph COMMAND ... --json`` on a hostile file must end with exit 0, 2 or 3, no
traceback, exactly one JSON object on stdout, within :data:`~tests.fuzz.hostile.HANG_S` seconds
(and, in a subprocess, bounded memory). Inputs: the kept corpus and the generic hostile files
(:func:`~tests.fuzz.hostile.corpus_cases`), seeded structural mutations, and hypothesis-drawn
values, bytes and tokens. The quick subset runs a few examples of each; ``pytest -m fuzz`` runs
the full campaign (``python -m benchmarks.fuzz_campaign`` prints its table, docs/robustness.md).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import hostile as H  # tests/fuzz/hostile.py (pytest puts this folder on sys.path, like tests/handeye_sim.py)
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from calgraph.estimation.errors import InputError

ROOT = Path(__file__).resolve().parents[2]
QUICK = settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck), database=None)
FULL = settings(max_examples=250, deadline=None, suppress_health_check=list(HealthCheck), database=None)


def _assert_clean(o: H.Outcome, what: str) -> None:
    assert not H.problems(o), f"{what}: {H.problems(o)} exit {o.code}\n{o.stderr[-3000:]}\nstdout: {o.stdout[:500]}"


# --------------------------------------------------------------------------------------------- control


@pytest.mark.parametrize("fmt", sorted(H.FORMATS))
def test_the_valid_file_of_each_format_runs(tmp_path, fmt):
    """The harness can succeed: without this, a broken harness would pass every hostile case with exit 2."""
    (case,) = [c for c in H.valid_cases() if c.format == fmt]
    o = H.run_case(case, tmp_path)
    assert o.code == 0, o.stderr[-3000:]
    _assert_clean(o, "valid")
    assert json.loads(o.stdout)["command"] == H.FORMATS[fmt][0]


# --------------------------------------------------------------------------------------------- corpus

CORPUS = H.corpus_cases(long_line_bytes=200_000)


@pytest.mark.parametrize("case", CORPUS, ids=[f"{c.format}-{c.name}" for c in CORPUS])
def test_corpus(tmp_path, case):
    o = H.run_case(case, tmp_path)
    _assert_clean(o, case.name)
    if case.name.startswith("corpus/") or case.name in ("binary", "directory", "name_300_chars", "empty", "missing"):
        # refused: a named input error (2), or a degenerate problem (3: one point left after a header)
        assert o.code in (2, 3), f"{case.name}: a named error expected, got exit {o.code}\n{o.stderr[-2000:]}"
        err = json.loads(o.stdout)["error"]
        assert "\n" not in err and len(err) < 600, err


def test_corpus_keeps_one_file_per_class():
    names = {f"{c.format}/{c.name}" for c in H.corpus_files()}
    for must in [
        "handeye_json/corpus/int_400_digits.json",
        "plan_json/corpus/coordinates_1e308.json",
        "maps_json/corpus/prior_identity.json",
        "points_csv/corpus/long_line_150k.csv",
        "flow_npz/corpus/empty.npz",
        "flow_npz/corpus/plain_npy.npz",
        "spec_yaml/corpus/alias_bomb.yaml",
        "results_jsonl/corpus/task_id_list.jsonl",
        "g2o/corpus/id_2_62.g2o",
    ]:
        assert must in names


# --------------------------------------------------------------------------------------------- mutations


@pytest.mark.parametrize("case", H.mutation_cases(3, seed=1), ids=lambda c: f"{c.format}-{c.name[:60]}")
def test_mutations_quick(tmp_path, case):
    _assert_clean(H.run_case(case, tmp_path), case.name)


@pytest.mark.fuzz
@pytest.mark.parametrize("seed", range(4))
def test_mutations_full(tmp_path, seed):
    for i, case in enumerate(H.mutation_cases(100, seed=100 + seed)):
        _assert_clean(H.run_case(case, tmp_path / str(i)), case.name)


# --------------------------------------------------------------------------------------------- hypothesis

_LEAF = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(10**400), max_value=10**400)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
)
JSON_VALUES = st.recursive(
    _LEAF, lambda c: st.lists(c, max_size=5) | st.dictionaries(st.text(max_size=6), c, max_size=4), max_leaves=24
)
JSON_FORMATS = ("handeye_json", "plan_json", "maps_json", "results_jsonl")
TEXT_FORMATS = ("g2o", "points_csv")
TOKENS = st.sampled_from(H.HOSTILE_TOKENS) | st.text(max_size=16) | st.floats().map(repr) | st.integers().map(str)


def _json_case(fmt: str, data: st.DataObject) -> H.Case:
    raw = H.valid_bytes(fmt).decode()
    if fmt == "results_jsonl":
        lines = raw.splitlines()
        j = data.draw(st.integers(0, len(lines) - 1))
        obj = json.loads(lines[j])
    else:
        obj = json.loads(raw)
    paths = list(H._paths(obj))
    path = data.draw(st.sampled_from(paths))
    value = json.dumps(data.draw(JSON_VALUES))  # NaN / Infinity stay literal (allow_nan)
    text = H.json_mutant(obj, path, value)
    if fmt == "results_jsonl":
        text = "\n".join([*lines[:j], text, *lines[j + 1 :]]) + "\n"
    return H._writer(fmt, f"hypothesis:{path}={value[:40]}", text)


def _text_case(fmt: str, data: st.DataObject) -> H.Case:
    text = H.valid_bytes(fmt).decode()
    n = len(text.splitlines())
    line, token = data.draw(st.integers(0, n - 1)), data.draw(st.integers(0, 12))
    rep = data.draw(st.none() | TOKENS)
    return H._writer(fmt, f"hypothesis:line{line}.{token}={rep!r}", H.text_mutant(text, line, token, rep))


def _bytes_case(fmt: str, data: st.DataObject) -> H.Case:
    ok = H.valid_bytes(fmt)
    cut = data.draw(st.integers(0, len(ok)))
    tail = data.draw(st.binary(max_size=300))
    return H._writer(fmt, f"hypothesis:bytes[{cut}]+{len(tail)}", ok[:cut] + tail)


def _npz_case(data: st.DataObject) -> H.Case:
    with np.load(H.VALID / "flow.npz") as z:
        arrays = {k: z[k] for k in z.files}
    key = data.draw(st.sampled_from(sorted(arrays)))
    kind = data.draw(st.sampled_from(H.NPZ_KINDS))
    return H._writer("flow_npz", f"hypothesis:{key}={kind}", H.npz_mutant(arrays, key, kind))


def _draw_case(data: st.DataObject) -> H.Case:
    fmt = data.draw(st.sampled_from(sorted(H.FORMATS)))
    kind = data.draw(st.sampled_from(["structure", "bytes"]))
    if kind == "bytes":
        return _bytes_case(fmt, data)
    if fmt in JSON_FORMATS:
        return _json_case(fmt, data)
    if fmt in TEXT_FORMATS:
        return _text_case(fmt, data)
    if fmt == "flow_npz":
        return _npz_case(data)
    return _bytes_case(fmt, data)


def _check_drawn(tmp_path_factory: pytest.TempPathFactory, data: st.DataObject) -> None:
    case = _draw_case(data)
    _assert_clean(H.run_case(case, tmp_path_factory.mktemp("h")), case.name)


@QUICK
@given(data=st.data())
def test_hypothesis_inputs_quick(tmp_path_factory, data):
    _check_drawn(tmp_path_factory, data)


@pytest.mark.fuzz
@FULL
@given(data=st.data())
def test_hypothesis_inputs_full(tmp_path_factory, data):
    _check_drawn(tmp_path_factory, data)


# --------------------------------------------------------------------------------------------- readers


def _readers() -> dict[str, Any]:
    from calgraph.datasets.cluster_synth import load_points_csv
    from calgraph.datasets.handeye_json import load_handeye_json
    from calgraph.datasets.mapmerge_json import read_mapmerge_json
    from calgraph.datasets.posegraph_io import read_posegraph
    from calgraph.estimation.batch import read_results
    from calgraph.estimation.batch.spec import load_spec
    from calgraph.estimation.jobs.range import load_npz
    from calgraph.planning.problem import load_problem

    return {
        "g2o": read_posegraph,
        "handeye_json": load_handeye_json,
        "plan_json": load_problem,
        "maps_json": read_mapmerge_json,
        "points_csv": load_points_csv,
        "flow_npz": load_npz,
        "spec_yaml": load_spec,
        "results_jsonl": read_results,
    }


READERS = _readers()


def _read(tmp_path: Path, case: H.Case) -> None:
    """Read ``case`` with its format's reader: a result or an InputError, nothing else."""
    p = case.make(tmp_path)
    try:
        READERS[case.format](p)
    except InputError as exc:
        assert str(exc) and "\n" not in str(exc), repr(exc)


@QUICK
@given(data=st.data())
def test_readers_take_any_bytes_quick(tmp_path_factory, data):
    _read(tmp_path_factory.mktemp("r"), _bytes_case(data.draw(st.sampled_from(sorted(READERS))), data))


@pytest.mark.fuzz
@FULL
@given(data=st.data())
def test_readers_take_any_bytes_full(tmp_path_factory, data):
    _read(tmp_path_factory.mktemp("r"), _bytes_case(data.draw(st.sampled_from(sorted(READERS))), data))


KEPT = H.corpus_files()


@pytest.mark.parametrize("case", KEPT, ids=[f"{c.format}-{c.name}" for c in KEPT])
def test_readers_on_the_kept_corpus(tmp_path, case):
    _read(tmp_path, case)


@pytest.mark.fuzz
def test_readers_on_the_generic_corpus(tmp_path):
    for i, case in enumerate(c for c in CORPUS if not c.name.startswith("corpus/")):
        d = tmp_path / str(i)
        d.mkdir()
        _read(d, case)


# --------------------------------------------------------------------------------------------- subprocess


def _run_bounded(argv: list[str], cwd: Path, timeout_s: float = 120.0) -> tuple[int, str, str, float]:
    """``python -m calgraph ARGV`` with its peak RSS (bytes) sampled every 20 ms; killed after ``timeout_s``."""
    import psutil

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "calgraph", *argv],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    ps = psutil.Process(proc.pid)
    peak, deadline = 0, time.monotonic() + timeout_s
    while proc.poll() is None:
        try:
            peak = max(peak, ps.memory_info().rss)
        except psutil.Error:
            break
        if time.monotonic() > deadline:
            proc.kill()
            break
        time.sleep(0.02)
    out, err = proc.communicate()
    return proc.returncode, out, err, peak


SUBPROCESS_CASES = [
    ("handeye_json", "binary"),
    ("plan_json", "deep_json"),
    ("spec_yaml", "corpus/alias_bomb.yaml"),
    ("spec_yaml", "corpus/seeds_10M.yaml"),
    ("results_jsonl", "name_300_chars"),
    ("points_csv", "long_line"),
]


@pytest.mark.slow
@pytest.mark.parametrize(("fmt", "name"), SUBPROCESS_CASES, ids=[f"{f}-{n}" for f, n in SUBPROCESS_CASES])
def test_subprocess_runs_are_bounded(tmp_path, fmt, name):
    """A real process: exit code, streams, time and peak memory (10 MB CSV line: the reader refuses it by
    its first megabyte)."""
    cases = {c.name: c for c in H.corpus_cases(long_line_bytes=10 << 20) if c.format == fmt}
    case = cases[name]
    path = case.make(tmp_path)
    code, out, err, peak = _run_bounded(H.argv_for(fmt, path, tmp_path), tmp_path)
    assert code == 2, err
    assert "Traceback" not in err
    assert json.loads(out)["exit_code"] == 2
    assert peak < 1.5e9, f"peak RSS {peak / 1e6:.0f} MB"
