"""The results file: JSON lines, one record per task, appended and fsynced as tasks finish; torn tails cut off."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import iter_lines

__all__ = ["read_results"]


class _NotJson(Exception):
    pass


def _no_constant(name: str) -> Any:
    raise _NotJson(name)


#: longest record line read (bytes): records are small (lists over 16 entries are dropped), error texts short
MAX_RECORD_BYTES = 16 << 20
#: strings up to this length are shared between records (keys, parameter values, statuses)
_SHARED_STR = 64


def _object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object whose keys (and short string values) are interned: a sweep's records repeat the
    same names, and sharing them keeps a parsed results file within about 3x its size."""
    intern = sys.intern
    return {intern(k): intern(v) if isinstance(v, str) and len(v) <= _SHARED_STR else v for k, v in pairs}


_DECODER = json.JSONDecoder(object_pairs_hook=_object, parse_constant=lambda name: _no_constant(name))


def _scan(path: Path) -> tuple[list[dict[str, Any]], int, bool]:
    """Complete records of a results file, the byte length they span, and whether a torn tail follows.

    Every record is written as one line ending in a newline, in one write; bytes after the last
    newline are a line torn by a kill and are ignored. A bad line before that is an error. The file
    is streamed line by line (:func:`calgraph.estimation.files.iter_lines`): memory holds the
    records, never the file's text.
    """
    try:
        path.stat()
    except FileNotFoundError:
        return [], 0, False
    except OSError:
        pass  # a name too long, a component that is a file, ...: iter_lines names the reason
    records: list[dict[str, Any]] = []
    good_end = 0
    torn = False
    for lineno, end, text in iter_lines(
        path, max_line_bytes=MAX_RECORD_BYTES, what="results file", keep_torn_tail=False
    ):
        if text is None:
            torn = True
            break
        good_end = end
        if not text.strip():
            continue
        try:
            rec = _DECODER.decode(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"corrupt record: {exc.msg}", path=path, line=lineno) from exc
        except _NotJson as exc:
            raise InputError(
                f"corrupt record: {exc} is not JSON (the writer never writes it)", path=path, line=lineno
            ) from None
        except (RecursionError, ValueError) as exc:  # nested too deeply; an integer of > 4300 digits
            raise InputError(f"corrupt record: {type(exc).__name__}", path=path, line=lineno) from None
        if not isinstance(rec, dict) or "task_id" not in rec:
            raise InputError("not a batch record (no task_id)", path=path, line=lineno)
        if not isinstance(rec["task_id"], str):
            raise InputError(
                f"not a batch record (task_id is a {type(rec['task_id']).__name__}, not a string)",
                path=path,
                line=lineno,
                field="task_id",
            )
        _check_record(rec, path, lineno)
        records.append(rec)
    return records, good_end, torn


#: record field -> the JSON types it may hold (absent is allowed; see :func:`calgraph.estimation.batch.jobs.run_task`)
_RECORD_TYPES: dict[str, tuple[type, ...]] = {
    "job": (str,),
    "status": (str,),
    "params": (dict,),
    "result": (dict, type(None)),
    "timings": (dict, type(None)),
    "seed": (int,),
    "repetition": (int,),
}
_TYPE_NAMES = {str: "a string", dict: "an object", type(None): "null", int: "an integer"}


def _check_record(rec: dict[str, Any], path: Path, line: int) -> None:
    """The fields the readers of a record use have the types :func:`run_task` writes."""
    for key, types in _RECORD_TYPES.items():
        if key in rec and (not isinstance(rec[key], types) or isinstance(rec[key], bool)):
            want = " or ".join(_TYPE_NAMES[t] for t in types)
            raise InputError(
                f"not a batch record ({key} is a {type(rec[key]).__name__}, expected {want})",
                path=path,
                line=line,
                field=key,
            )
    for key in ("result", "timings"):
        for k, v in (rec.get(key) or {}).items():
            if isinstance(v, int) and not isinstance(v, bool) and v.bit_length() > 1023:
                raise InputError("integer too large for a float", path=path, line=line, field=f"{key}.{k}")


def read_results(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The records of a results file (a torn last line is ignored); the last record of an id wins."""
    records, _, _ = _scan(Path(path))
    by_id = {r["task_id"]: r for r in records}
    return list(by_id.values())


class _ResultsWriter:
    """Appends records to a JSON-lines file, each line flushed and fsynced; holds an exclusive lock."""

    def __init__(self, path: Path, truncate_at: int) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(path, "ab")  # closed in close()
        try:
            import fcntl

            fcntl.flock(self.f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # pragma: no cover - not POSIX
            pass
        except OSError as exc:
            self.f.close()
            raise InputError("results file is in use by another sweep", path=path) from exc
        if self.f.tell() != truncate_at:
            self.f.truncate(truncate_at)  # cut a torn last line off before appending
            self.f.flush()
            os.fsync(self.f.fileno())
            self.f.seek(truncate_at)

    def write(self, rec: dict[str, Any]) -> None:
        from calgraph.estimation.files import to_jsonable

        self.f.write((json.dumps(to_jsonable(rec), sort_keys=True, allow_nan=False) + "\n").encode())
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self) -> None:
        self.f.close()
