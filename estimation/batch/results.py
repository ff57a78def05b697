"""The results file: JSON lines, one record per task, appended and fsynced as tasks finish; torn tails cut off."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import decode_text, read_bytes

__all__ = ["read_results"]


def _scan(path: Path) -> tuple[list[dict[str, Any]], int, bool]:
    """Complete records of a results file, the byte length they span, and whether a torn tail follows.

    Every record is written as one line ending in a newline, in one write; bytes after the last
    newline are a line torn by a kill and are ignored. A bad line before that is an error.
    """
    if not path.exists():
        return [], 0, False
    lines = read_bytes(path, max_bytes=None, what="results file").split(b"\n")
    records: list[dict[str, Any]] = []
    good_end = 0
    for i, line in enumerate(lines[:-1]):
        good_end += len(line) + 1
        if not line.strip():
            continue
        text = decode_text(line, path=path, line=i + 1)
        try:
            rec = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"corrupt record: {exc.msg}", path=path, line=i + 1) from exc
        except (RecursionError, ValueError) as exc:  # nested too deeply; an integer of > 4300 digits
            raise InputError(f"corrupt record: {type(exc).__name__}", path=path, line=i + 1) from None
        if not isinstance(rec, dict) or "task_id" not in rec:
            raise InputError("not a batch record (no task_id)", path=path, line=i + 1)
        if not isinstance(rec["task_id"], str):
            raise InputError(
                f"not a batch record (task_id is a {type(rec['task_id']).__name__}, not a string)",
                path=path,
                line=i + 1,
                field="task_id",
            )
        records.append(rec)
    return records, good_end, bool(lines[-1])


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
