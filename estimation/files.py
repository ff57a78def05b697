"""Reading input files with named errors, writing files so that an interrupted run never leaves a
half-written one, and checking the keys of what was read.

Every input file is read through :func:`read_bytes` (text through :func:`read_text`, JSON
through :func:`load_json`): a missing file, a directory, a name too long, unreadable bytes, binary
content, a file over the size limit or JSON nested too deeply is an :class:`InputError` naming the
file, never a traceback.

Every output calgraph writes (recordings aside, which :mod:`calgraph.estimation.state.rerun_sink` renames
itself) goes through :func:`write_atomic`: the data go to a temporary file in the target's
directory, are flushed to disk, and the temporary file is renamed over the target in one
step. Every JSON (or YAML, or npz) reader checks the keys of each object it reads with
:func:`check_keys`, so that a key it does not know is an error naming the key's path, where it
belongs if it is a known key in the wrong place, and the keys accepted there. This module imports
nothing from the project but the errors, so every package may use it.
"""

from __future__ import annotations

import contextlib
import difflib
import errno
import json
import math
import os
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from calgraph.estimation.errors import InputError

__all__ = [
    "MAX_INPUT_BYTES",
    "MAX_JSON_DEPTH",
    "check_keys",
    "check_nesting",
    "decode_text",
    "key_path",
    "load_json",
    "iter_lines",
    "read_bytes",
    "read_text",
    "to_jsonable",
    "write_atomic",
]

#: default size limit of a text input file (bytes)
MAX_INPUT_BYTES = 1 << 30
#: default limit of the nesting depth of a JSON (or YAML) document: lists and objects within each other
MAX_JSON_DEPTH = 64


def read_bytes(
    path: str | os.PathLike[str],
    *,
    max_bytes: int | None = MAX_INPUT_BYTES,
    what: str = "file",
    field: str | None = None,
) -> bytes:
    """The bytes of ``path``, or an :class:`InputError` naming the file for any reason it cannot be read.

    Parameters
    ----------
    path
        The file to read.
    max_bytes
        Refuse files larger than this (read at most ``max_bytes + 1`` bytes, so a device or a
        growing file cannot exhaust memory); None: no limit.
    what
        What the file is, for the messages (``"sweep spec"``).
    field
        The option or field that named the file (e.g. ``--input``), if any.
    """
    p = Path(path)
    try:
        with open(p, "rb") as f:
            raw = f.read() if max_bytes is None else f.read(max_bytes + 1)
    except FileNotFoundError:
        raise InputError(f"{what} not found", path=p, field=field) from None
    except IsADirectoryError:
        raise InputError(f"is a directory; expected a {what}", path=p, field=field) from None
    except PermissionError:
        raise InputError(f"permission denied: cannot read the {what}", path=_short(p), field=field) from None
    except OSError as exc:
        reason = "file name too long" if exc.errno == errno.ENAMETOOLONG else (exc.strerror or str(exc))
        raise InputError(f"cannot read the {what}: {reason}", path=_short(p), field=field) from None
    if max_bytes is not None and len(raw) > max_bytes:
        raise InputError(f"the {what} is larger than the limit of {max_bytes} bytes", path=p, field=field)
    return raw


def iter_lines(
    path: str | os.PathLike[str], *, what: str = "file", field: str | None = None
) -> Iterable[tuple[int, str]]:
    """``(line number, text)`` of every line of ``path``, read as a stream (memory bounded by the longest line).

    The same :class:`InputError` as :func:`read_bytes` for a file that cannot be opened, and as
    :func:`decode_text` (with the line) for bytes that are not UTF-8.
    """
    p = Path(path)
    try:
        f = open(p, "rb")  # noqa: SIM115  (closed below, after the last line)
    except FileNotFoundError:
        raise InputError(f"{what} not found", path=p, field=field) from None
    except IsADirectoryError:
        raise InputError(f"is a directory; expected a {what}", path=p, field=field) from None
    except PermissionError:
        raise InputError(f"permission denied: cannot read the {what}", path=_short(p), field=field) from None
    except OSError as exc:
        reason = "file name too long" if exc.errno == errno.ENAMETOOLONG else (exc.strerror or str(exc))
        raise InputError(f"cannot read the {what}: {reason}", path=_short(p), field=field) from None
    with f:
        try:
            for k, raw in enumerate(f, 1):
                yield k, decode_text(raw, path=p, line=k, field=field)
        except IsADirectoryError:
            raise InputError(f"is a directory; expected a {what}", path=p, field=field) from None
        except OSError as exc:
            raise InputError(f"cannot read the {what}: {exc.strerror or exc}", path=_short(p), field=field) from None


def decode_text(
    raw: bytes, *, path: str | os.PathLike[str] | None = None, line: int | None = None, field: str | None = None
) -> str:
    """``raw`` as UTF-8, or an :class:`InputError` naming the file and the line of the first bad byte.

    ``line`` is the line ``raw`` starts on, if it is one line of a larger file.
    """
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        at = line if line is not None else raw.count(b"\n", 0, exc.start) + 1
        raise InputError(
            f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); is it a binary file?",
            path=None if path is None else _short(Path(path)),
            line=at,
            field=field,
        ) from None


def read_text(
    path: str | os.PathLike[str],
    *,
    max_bytes: int | None = MAX_INPUT_BYTES,
    what: str = "file",
    field: str | None = None,
) -> str:
    """The UTF-8 text of ``path`` (:func:`read_bytes`, then :func:`decode_text`): every failure an
    :class:`InputError` naming the file."""
    return decode_text(read_bytes(path, max_bytes=max_bytes, what=what, field=field), path=path, field=field)


def _short(p: Path) -> str:
    """The path for a message: names over 255 characters are shortened (the OS refused them anyway)."""
    s = str(p)
    return s if len(s) <= 255 else f"{s[:60]}...({len(s)} characters)...{s[-40:]}"


def check_nesting(
    obj: Any,
    *,
    max_depth: int = MAX_JSON_DEPTH,
    max_nodes: int | None = None,
    path: str | os.PathLike[str] | None = None,
) -> None:
    """Raise :class:`InputError` when ``obj`` nests lists/objects deeper than ``max_depth``, holds more
    than ``max_nodes`` values counting shared parts (YAML aliases) once per use, or contains itself.

    Iterative, and each distinct list or object is visited once, so an alias bomb costs time
    linear in the file, not in its expansion.
    """
    height: dict[int, int] = {}
    size: dict[int, int] = {}
    on_path: set[int] = set()
    stack: list[tuple[Any, int, bool]] = [(obj, 1, False)]
    while stack:
        o, d, leaving = stack.pop()
        if isinstance(o, dict):
            kids = list(o.values())
        elif isinstance(o, list):
            kids = o
        else:
            continue
        i = id(o)
        if leaving:
            on_path.discard(i)
            inner = [c for c in kids if isinstance(c, (dict, list))]
            height[i] = 1 + max((height[id(c)] for c in inner), default=0)
            size[i] = 1 + len(kids) - len(inner) + sum(size[id(c)] for c in inner)
            if max_nodes is not None and size[i] > max_nodes:
                raise InputError(
                    f"more than the limit of {max_nodes} values (counting each use of a YAML alias)", path=path
                )
            continue
        if i in on_path:
            raise InputError("a list or object contains itself (a recursive YAML alias)", path=path)
        if d + height.get(i, 1) - 1 > max_depth:
            raise InputError(f"lists and objects nested deeper than the limit of {max_depth}", path=path)
        if i in height:
            continue
        on_path.add(i)
        stack.append((o, d, True))
        stack.extend((c, d + 1, False) for c in kids if isinstance(c, (dict, list)))


def load_json(
    path: str | os.PathLike[str],
    *,
    max_bytes: int = MAX_INPUT_BYTES,
    max_depth: int = MAX_JSON_DEPTH,
    what: str = "file",
    field: str | None = None,
) -> Any:
    """Read and parse a JSON file through :func:`read_text`; bad JSON names its line.

    Raises :class:`InputError` for anything :func:`read_text` refuses, invalid JSON, numbers Python
    cannot hold (integers of more than 4300 digits) and nesting deeper than ``max_depth``.
    """
    text = read_text(path, max_bytes=max_bytes, what=what, field=field)
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"invalid JSON: {exc.msg} (column {exc.colno})", path=path, line=exc.lineno, field=field
        ) from None
    except RecursionError:
        raise InputError(
            f"invalid JSON: lists and objects nested deeper than the limit of {max_depth}", path=path, field=field
        ) from None
    except ValueError as exc:  # e.g. an integer literal over sys.get_int_max_str_digits()
        raise InputError(f"invalid JSON: {exc}", path=path, field=field) from None
    check_nesting(obj, max_depth=max_depth, path=path)
    return obj


def write_atomic(path: str | os.PathLike[str], data: bytes | str, *, field: str | None = None) -> Path:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` atomically; returns the path.

    Raises :class:`InputError` (naming ``field``) when the directory does not exist. On any
    failure the temporary file is removed and the target is left as it was.
    """
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"directory {str(parent)!r} does not exist", path=p, field=field)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".partial", dir=parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it 0600
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return p


def to_jsonable(x: Any) -> Any:
    """Numpy arrays and scalars to lists and floats; NaN and inf to None."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    return x


def key_path(where: str, key: object) -> str:
    """The path of ``key`` inside the object at ``where`` (``""`` for the top level): ``maps[0].stereo``."""
    return f"{where}.{key}" if where else str(key)


def check_keys(
    obj: Mapping[Any, Any],
    accepted: Iterable[str],
    *,
    where: str = "",
    path: str | os.PathLike[str] | None = None,
    belongs: Mapping[str, str] | None = None,
) -> None:
    """Raise :class:`InputError` for the first key of ``obj`` that is not in ``accepted``.

    Parameters
    ----------
    obj
        The object (a parsed JSON object, a YAML mapping, an npz's arrays) whose keys to check.
    accepted
        The keys allowed in this object; listed in the message, in this order.
    where
        The path of ``obj`` inside the file, e.g. ``"maps[0]"``; ``""`` for the top level. The
        error's field is the key's path (:func:`key_path`), e.g. ``maps[0].stereo``.
    path
        The file, for the message.
    belongs
        Keys known elsewhere in the format -> where they belong (e.g. ``{"stereo": "inside each
        map (maps[0], maps[1])"}``); such a key is reported as misplaced rather than unknown.
    """
    allowed = list(accepted)
    allowed_set = set(allowed)
    listed = ", ".join(allowed) if allowed else "none"
    here = f"in {where}" if where else "at the top level"
    for key in obj:
        if key in allowed_set:
            continue
        name = str(key)
        field = key_path(where, name)
        if belongs is not None and name in belongs:
            message = f"key {name!r} does not belong {here}: it belongs {belongs[name]}; accepted {here}: {listed}"
        else:
            close = difflib.get_close_matches(name, allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            message = f"unknown key {name!r}{hint}; accepted {here}: {listed}"
        raise InputError(message, path=path, field=field)
