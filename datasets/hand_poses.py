"""The hand-poses file of an image-folder hand/eye session: one robot pose per image.

Format (text, one station per line)::

    # image              T_base_hand, metres
    000_image.jpg  r00 r01 r02 tx  r10 r11 r12 ty  r20 r21 r22 tz  0 0 0 1
    001_image.jpg, x, y, z, qx, qy, qz, qw

Each line is the image's file name (relative to the image folder) followed by either 16 numbers
(the 4x4 ``T_base_hand`` row-major) or 7 (translation ``x y z`` in metres, then the rotation as a
unit quaternion ``qx qy qz qw``, the ROS / tf order). Fields are separated by whitespace and/or
commas; ``#`` starts a comment; blank lines are ignored. Every problem raises
:class:`calgraph.estimation.errors.InputError` with the file and line number.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import read_text, write_atomic
from calgraph.estimation.geometry import as_transform, matrices_from_quat_xyzw

__all__ = ["read_hand_poses", "write_hand_poses"]

FloatArray = NDArray[np.float64]

_SPLIT = re.compile(r"[\s,]+")
#: a quaternion whose norm differs from 1 by more than this is rejected (a typo, not rounding)
QUAT_NORM_TOL = 1e-3


def read_hand_poses(path: str | Path) -> list[tuple[str, FloatArray]]:
    """``(image name, T_base_hand (4, 4))`` per line of ``path``, in file order.

    Raises :class:`InputError` (file, line) for a wrong number of fields, a non-number, a
    non-rigid matrix, a quaternion of norm far from 1, or an image named twice.
    """
    p = Path(path)
    out: list[tuple[str, FloatArray]] = []
    seen: dict[str, int] = {}
    for lineno, raw in enumerate(read_text(p).splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f for f in _SPLIT.split(line) if f]
        name, values = fields[0], fields[1:]
        if len(values) not in (7, 16):
            raise InputError(
                f"expected an image name and 16 numbers (T_base_hand row-major) or 7 (x y z qx qy qz qw), "
                f"got {len(values)} numbers after {name!r}",
                path=p,
                line=lineno,
            )
        try:
            v = np.array([float(x) for x in values])
        except ValueError as exc:
            raise InputError(f"not a number: {exc}", path=p, line=lineno) from None
        if not np.all(np.isfinite(v)):
            raise InputError("numbers must be finite", path=p, line=lineno)
        if len(v) == 16:
            try:
                T = as_transform(v.reshape(4, 4), field=name)
            except InputError as exc:
                raise InputError(exc.message, path=p, line=lineno) from None
        else:
            norm = float(np.linalg.norm(v[3:]))
            if abs(norm - 1.0) > QUAT_NORM_TOL:
                raise InputError(
                    f"quaternion (qx qy qz qw) has norm {norm:.6g}, expected 1 (within {QUAT_NORM_TOL})",
                    path=p,
                    line=lineno,
                )
            T = np.eye(4)
            T[:3, :3] = matrices_from_quat_xyzw(v[3:])
            T[:3, 3] = v[:3]
        if name in seen:
            raise InputError(f"image {name!r} already given on line {seen[name]}", path=p, line=lineno)
        seen[name] = lineno
        out.append((name, T))
    if not out:
        raise InputError("no hand poses in the file", path=p)
    return out


def write_hand_poses(path: str | Path, poses: list[tuple[str, FloatArray]]) -> None:
    """Write ``(image name, T_base_hand)`` pairs in the 16-number form (full double precision, atomically)."""
    lines = ["# image  T_base_hand (4x4 row-major, metres)"]
    for name, T in poses:
        if _SPLIT.search(name) or "#" in name:
            raise InputError(f"image name {name!r} contains a separator or '#'", field="image")
        lines.append(name + " " + " ".join(repr(float(x)) for x in np.asarray(T, dtype=float).ravel()))
    write_atomic(path, "\n".join(lines) + "\n")
