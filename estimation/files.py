"""Writing files so that an interrupted run never leaves a half-written one; checking the keys read.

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
import math
import os
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from calgraph.estimation.errors import InputError

__all__ = ["check_keys", "key_path", "to_jsonable", "write_atomic"]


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
