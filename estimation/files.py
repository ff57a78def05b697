"""Writing files so that an interrupted run never leaves a half-written one.

Every output calgraph writes (recordings aside, which :mod:`calgraph.estimation.state.rerun_sink` renames
itself) goes through :func:`write_atomic`: the data go to a temporary file in the target's
directory, are flushed to disk, and the temporary file is renamed over the target in one
step. This module imports nothing from the project but the errors, so every package may use it.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from calgraph.estimation.errors import InputError

__all__ = ["to_jsonable", "write_atomic"]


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
