"""Hostile inputs for every file-reading subcommand, and one way to run the CLI on them (issue 16).

Shared by the fuzz tests (``tests/fuzz/``) and the campaign (``python -m benchmarks.fuzz_campaign``);
no pytest here. An input is a :class:`Case`: a format (one of :data:`FORMATS`), a name, and a
function writing the file (or directory) into a scratch folder. Three sources:

- :func:`corpus_cases`: the files kept in ``tests/fuzz/corpus/`` (one folder per format) plus the
  generic hostile files every format gets (:func:`generic_cases`: binary bytes, a directory, a
  300-character name, empty, a plain ``.npy``, an empty ``.npz``, a truncated or byte-flipped valid
  file, a long line, deep nesting, 400-digit integers, 1e308);
- :func:`mutation_cases`: seeded structural mutations of the valid file of each format (JSON: one
  leaf or container replaced by a hostile value; text: one token replaced; npz: one array replaced;
  YAML spec and JSONL records: hostile field values);
- the hypothesis strategies in ``tests/fuzz/test_fuzz.py`` (they use :func:`json_mutant` etc.).

:func:`run_cli` runs ``calgraph COMMAND ... --json`` in-process on a file and returns an
:class:`Outcome`; :func:`problems` lists what breaks the contract: an exit code outside {0, 2, 3},
a traceback on stderr, not exactly one JSON object on stdout, or an over-long run.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import random
import signal
import time
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

CORPUS = Path(__file__).resolve().parent / "corpus"
VALID = CORPUS / "valid"

#: format -> (subcommand, arguments with ``{f}`` for the file and ``{d}`` for a scratch folder, valid file)
FORMATS: dict[str, tuple[str, list[str], str]] = {
    "g2o": ("posegraph", ["--input", "{f}", "--max-iterations", "20"], "graph.g2o"),
    "handeye_json": ("handeye", ["--input", "{f}"], "handeye.json"),
    "plan_json": ("plan", ["--input", "{f}"], "plan.json"),
    "maps_json": ("mapmerge", ["--input", "{f}"], "maps.json"),
    "points_csv": ("cluster", ["--input", "{f}"], "points.csv"),
    "flow_npz": ("range", ["--input", "{f}"], "flow.npz"),
    "spec_yaml": ("batch", ["{f}", "--results", "{d}/results.jsonl"], "spec.yaml"),
    "results_jsonl": ("batch-summary", ["{f}", "--markdown", "{d}/summary.md"], "results.jsonl"),
}

#: exit codes a hostile input may end with: success, bad input, degenerate problem
ALLOWED_EXITS = (0, 2, 3)
#: a run longer than this (seconds) is a hang
HANG_S = 60.0


@dataclass(frozen=True)
class Case:
    """One hostile input: ``make(folder)`` writes it and returns its path (the name ends in the format's suffix)."""

    format: str
    name: str
    make: Callable[[Path], Path]


@dataclass
class Outcome:
    """What one CLI run on a case did."""

    code: int
    stdout: str
    stderr: str
    seconds: float
    hung: bool = False


def _suffix(fmt: str) -> str:
    return Path(FORMATS[fmt][2]).suffix


def _writer(fmt: str, name: str, data: bytes | str) -> Case:
    raw = data.encode() if isinstance(data, str) else data

    def make(d: Path) -> Path:
        p = d / f"in{_suffix(fmt)}"
        p.write_bytes(raw)
        return p

    return Case(fmt, name, make)


def valid_bytes(fmt: str) -> bytes:
    return (VALID / FORMATS[fmt][2]).read_bytes()


def _npz_bytes(arrays: dict[str, Any]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _deep_json(depth: int) -> str:
    return "[" * depth + "]" * depth


def generic_cases(fmt: str, *, long_line_bytes: int = 1 << 20) -> list[Case]:
    """The hostile files every format gets (issue 16's list of files that are not what they claim)."""
    ok = valid_bytes(fmt)
    cases = [
        _writer(fmt, "binary", b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe" + bytes(range(256)) * 4),
        _writer(fmt, "empty", b""),
        _writer(fmt, "nul_bytes", b"\x00" * 4096),
        _writer(fmt, "utf8_bom_and_crlf", b"\xef\xbb\xbf" + ok.replace(b"\n", b"\r\n")),
        _writer(fmt, "truncated_half", ok[: len(ok) // 2]),
        _writer(fmt, "truncated_one_byte", ok[:1]),
        _writer(fmt, "bad_utf8_tail", ok + b"\n\xff\xfe\xfd\n"),
        _writer(fmt, "long_line", b"1," * (long_line_bytes // 2) + b"\n"),
        _writer(fmt, "deep_json", _deep_json(100_000)),
        _writer(fmt, "deep_yaml_flow", "a: " + _deep_json(5_000)),
        _writer(fmt, "int_400_digits", "9" * 400 + "\n"),
        _writer(fmt, "int_5000_digits_json", "[" + "9" * 5000 + "]"),
        _writer(fmt, "float_1e308", "1e308 1e308 1e308\n"),
        _writer(
            fmt, "plain_npy_bytes", b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', 'fortran_order': False, 'shape': (3,), }"
        ),
        _writer(fmt, "empty_npz", _npz_bytes({})),
        _writer(fmt, "zip_not_npz", _zip_with({"hello.txt": b"hi"})),
        _writer(fmt, "text_words", "hello world\nthis is not the format\n"),
        _writer(fmt, "json_string", '"just a string"'),
        _writer(fmt, "json_null", "null"),
        _writer(fmt, "json_number", "1e308"),
    ]

    def directory(d: Path) -> Path:
        p = d / f"adir{_suffix(fmt)}"
        p.mkdir()
        return p

    def long_name(d: Path) -> Path:
        return d / ("n" * 300 + _suffix(fmt))

    def missing(d: Path) -> Path:
        return d / f"missing{_suffix(fmt)}"

    def fifo_like_dev_null(d: Path) -> Path:
        return Path("/dev/null")

    cases += [
        Case(fmt, "directory", directory),
        Case(fmt, "name_300_chars", long_name),
        Case(fmt, "missing", missing),
        Case(fmt, "dev_null", fifo_like_dev_null),
    ]
    return cases


def _zip_with(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for k, v in files.items():
            z.writestr(k, v)
    return buf.getvalue()


def corpus_files() -> list[Case]:
    """The files kept in ``tests/fuzz/corpus/FORMAT/`` (hand-made hostile files, one per class)."""
    cases = []
    for fmt in FORMATS:
        folder = CORPUS / fmt
        if not folder.is_dir():
            continue
        for f in sorted(folder.iterdir()):
            cases.append(_writer(fmt, f"corpus/{f.name}", f.read_bytes()))
    return cases


def corpus_cases(*, long_line_bytes: int = 1 << 20) -> list[Case]:
    """Every kept corpus file plus the generic hostile files of every format."""
    out = corpus_files()
    for fmt in FORMATS:
        out += generic_cases(fmt, long_line_bytes=long_line_bytes)
    return out


# --------------------------------------------------------------------------------------------- mutations

#: hostile replacements for a JSON value (as JSON text, so that 400-digit integers and NaN stay literal)
HOSTILE_JSON = [
    '"wide"',
    '"identity"',
    '""',
    "null",
    "true",
    "0",
    "-1",
    "1e308",
    "-1e308",
    "1e-320",
    "NaN",
    "Infinity",
    "4611686018427387904",
    "9" * 400,
    "[]",
    "{}",
    '["a"]',
    "[[1, 2], [3]]",
    "[[[[[[1]]]]]]",
    '{"x": 1}',
    "[1e308, 1e308, 1e308]",
    "[0, 0, 0, 0, 0, 0, 0, 0, 0]",
]


def _paths(obj: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:3]):  # the first few entries of a list stand for the rest
            yield from _paths(v, (*prefix, i))


_MARK = "__calgraph_fuzz_mark__"


def json_mutant(obj: Any, path: tuple[Any, ...], replacement: str | None) -> str:
    """``obj`` as JSON text with the value at ``path`` replaced by the JSON text ``replacement``
    (None: the key or entry removed)."""
    if not path:
        return replacement if replacement is not None else ""
    o = copy.deepcopy(obj)
    parent = o
    for k in path[:-1]:
        parent = parent[k]
    if replacement is None:
        del parent[path[-1]]
        return json.dumps(o)
    parent[path[-1]] = _MARK
    return json.dumps(o).replace(json.dumps(_MARK), replacement, 1)


def text_mutant(text: str, line: int, token: int, replacement: str | None) -> str:
    """``text`` with token ``token`` of line ``line`` (whitespace or comma separated) replaced (None: dropped)."""
    lines = text.splitlines()
    if not lines:
        return text
    line %= len(lines)
    sep = "," if "," in lines[line] else " "
    toks = lines[line].split(sep)
    token %= len(toks)
    if replacement is None:
        del toks[token]
    else:
        toks[token] = replacement
    lines[line] = sep.join(toks)
    return "\n".join(lines) + "\n"


HOSTILE_TOKENS = [
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "-1",
    "0",
    "abc",
    "9" * 400,
    "4611686018427387904",
    "-4611686018427387904",
    "",
    "1,2",
    "0x10",
    "1_000",
    "\x00",
    "VERTEX_SE2",
    "EDGE_SE3:QUAT",
]


def npz_mutant(arrays: dict[str, np.ndarray], key: str, kind: str) -> bytes:
    """The npz of ``arrays`` with array ``key`` replaced by a hostile array (``kind`` names it) or removed."""
    a = dict(arrays)
    x = a[key]
    hostile: dict[str, Any] = {
        "remove": None,
        "strings": np.array(["a"] * max(1, x.size)).reshape(x.shape) if x.size else np.array(["a"]),
        "nan": np.full(x.shape, np.nan),
        "inf": np.full(x.shape, np.inf),
        "huge": np.full(x.shape, 1e308),
        "zeros": np.zeros(x.shape),
        "empty": np.zeros((0,) + x.shape[1:]),
        "scalar": np.array(1.0),
        "bool": np.ones(x.shape, dtype=bool),
        "complex": np.ones(x.shape, dtype=complex),
        "int64_max": np.full(x.shape, np.iinfo(np.int64).max, dtype=np.int64),
        "flat": x.reshape(-1),
        "extra_dim": x[..., None],
        "float16": x.astype(np.float16),
        "one_frame": x[:1],
    }
    if hostile[kind] is None:
        del a[key]
    else:
        a[key] = hostile[kind]
    return _npz_bytes(a)


NPZ_KINDS = [
    "remove",
    "strings",
    "nan",
    "inf",
    "huge",
    "zeros",
    "empty",
    "scalar",
    "bool",
    "complex",
    "int64_max",
    "flat",
    "extra_dim",
    "float16",
    "one_frame",
]


def _json_cases(fmt: str, rng: random.Random, n: int) -> list[Case]:
    obj = json.loads(valid_bytes(fmt))
    paths = list(_paths(obj))
    out = []
    for i in range(n):
        path = rng.choice(paths)
        rep = None if (path and rng.random() < 0.1) else rng.choice(HOSTILE_JSON)
        out.append(_writer(fmt, f"mutant{i}:{'/'.join(map(str, path))}={rep}", json_mutant(obj, path, rep)))
    return out


def _text_cases(fmt: str, rng: random.Random, n: int) -> list[Case]:
    text = valid_bytes(fmt).decode()
    n_lines = len(text.splitlines())
    out = []
    for i in range(n):
        line, token = rng.randrange(n_lines), rng.randrange(12)
        rep = None if rng.random() < 0.1 else rng.choice(HOSTILE_TOKENS)
        out.append(_writer(fmt, f"mutant{i}:line{line}.tok{token}={rep!r}", text_mutant(text, line, token, rep)))
    return out


def _npz_cases(rng: random.Random, n: int) -> list[Case]:
    with np.load(VALID / "flow.npz") as z:
        arrays = {k: z[k] for k in z.files}
    out = []
    for i in range(n):
        key, kind = rng.choice(sorted(arrays)), rng.choice(NPZ_KINDS)
        out.append(_writer("flow_npz", f"mutant{i}:{key}={kind}", npz_mutant(arrays, key, kind)))
    return out


#: hostile sweep specs: YAML text (the valid spec is ``corpus/valid/spec.yaml``)
SPEC_VALUES = HOSTILE_JSON + ["*a", "&a [1]", "!!python/object:os.system ls", "[lm, bogus]"]


def _spec_cases(rng: random.Random, n: int) -> list[Case]:
    obj = json.loads(json.dumps(_load_yaml(valid_bytes("spec_yaml").decode())))
    paths = list(_paths(obj))
    out = []
    for i in range(n):
        path = rng.choice(paths)
        rep = None if (path and rng.random() < 0.1) else rng.choice(HOSTILE_JSON)
        out.append(_writer("spec_yaml", f"mutant{i}:{'/'.join(map(str, path))}={rep}", json_mutant(obj, path, rep)))
    return out


def _load_yaml(text: str) -> Any:
    import yaml

    return yaml.safe_load(text)


def _jsonl_cases(rng: random.Random, n: int) -> list[Case]:
    lines = valid_bytes("results_jsonl").decode().splitlines()
    out = []
    for i in range(n):
        j = rng.randrange(len(lines))
        rec = json.loads(lines[j])
        path = rng.choice(list(_paths(rec)))
        rep = None if (path and rng.random() < 0.1) else rng.choice(HOSTILE_JSON)
        new = json_mutant(rec, path, rep)
        text = "\n".join([*lines[:j], new, *lines[j + 1 :]]) + "\n"
        out.append(_writer("results_jsonl", f"mutant{i}:line{j}:{'/'.join(map(str, path))}={rep}", text))
    return out


def mutation_cases(n_per_format: int, *, seed: int = 0) -> list[Case]:
    """``n_per_format`` seeded structural mutations of each format's valid file."""
    rng = random.Random(seed)
    out: list[Case] = []
    for fmt in ("handeye_json", "plan_json", "maps_json"):
        out += _json_cases(fmt, rng, n_per_format)
    for fmt in ("g2o", "points_csv"):
        out += _text_cases(fmt, rng, n_per_format)
    out += _npz_cases(rng, n_per_format)
    out += _spec_cases(rng, n_per_format)
    out += _jsonl_cases(rng, n_per_format)
    return out


def valid_cases() -> list[Case]:
    """The valid file of each format (the harness's control: these must exit 0)."""
    return [_writer(fmt, "valid", valid_bytes(fmt)) for fmt in FORMATS]


# --------------------------------------------------------------------------------------------- running


class _Hang(BaseException):
    """Raised by the alarm in :func:`run_cli` (a BaseException, so that the CLI's handlers let it through)."""


def argv_for(fmt: str, path: Path, folder: Path) -> list[str]:
    command, args, _ = FORMATS[fmt]
    argv = [command, *(a.replace("{f}", str(path)).replace("{d}", str(folder)) for a in args), "--json"]
    if command not in ("batch", "batch-summary"):
        argv += ["--out", str(folder / "run.rrd")]
    return argv


def run_cli(argv: list[str], *, timeout_s: float = HANG_S) -> Outcome:
    """``calgraph ARGV`` in-process, stdout and stderr captured; a run over ``timeout_s`` is stopped (``hung``)."""
    from calgraph.estimation.cli import main

    out, err = io.StringIO(), io.StringIO()
    hung = False

    def _alarm(signum: int, frame: Any) -> None:
        raise _Hang

    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout_s)
    t0 = time.perf_counter()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    except _Hang:
        code, hung = -1, True
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    return Outcome(code, out.getvalue(), err.getvalue(), time.perf_counter() - t0, hung)


def run_case(case: Case, folder: Path, *, timeout_s: float = HANG_S) -> Outcome:
    """Write ``case`` into ``folder`` and run its subcommand on it with ``--json``."""
    folder.mkdir(parents=True, exist_ok=True)
    path = case.make(folder)
    return run_cli(argv_for(case.format, path, folder), timeout_s=timeout_s)


def problems(o: Outcome) -> list[str]:
    """What in ``o`` breaks the contract: ``"hang"``, ``"traceback"``, ``"exit N"``, ``"json"`` (empty if none)."""
    found = []
    if o.hung:
        return ["hang"]
    if "Traceback (most recent call last)" in o.stderr:
        found.append("traceback")
    if o.code not in ALLOWED_EXITS:
        found.append(f"exit {o.code}")
    try:
        obj = json.loads(o.stdout)
        if not isinstance(obj, dict) or (o.code != 0 and obj.get("exit_code") != o.code):
            found.append("json")
    except ValueError:
        found.append("json")
    return found
