"""easy_handeye2's saved samples (``*.samples``): robot and tracking transforms per sample.

The format is the YAML that easy_handeye2 (ROS 2, ``easy_handeye2/handeye_calibration.py``) saves
with "save samples" (its test data ``easy_handeye2/tests/data/*.samples``)::

    parameters:
      calibration_type: eye_in_hand        # or eye_on_base; may be ''
      ...
    samples:
    - robot:    {translation: {x:, y:, z:}, rotation: {x:, y:, z:, w:}}
      tracking: {translation: {...}, rotation: {...}}

Each transform is a ``geometry_msgs/Transform`` from tf's ``lookup_transform(target, source)``,
i.e. the pose of ``source`` in ``target``. easy_handeye2's sampler stores ``tracking`` =
``T_trackingbase_marker`` (``T_cam_target``) and ``robot`` = ``T_base_effector`` for eye-in-hand
but ``T_effector_base`` for eye-on-base (its ``_get_transforms``), so the eye-on-base robot
transform is inverted here to ``T_base_hand``. The files hold no images: the camera poses are the
tracker's, and the session is solved with the pose residual.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calgraph.estimation.errors import InputError
from calgraph.estimation.files import read_text
from calgraph.estimation.geometry import invert_transform, matrices_from_quat_xyzw
from calgraph.estimation.handeye.data import SETUPS, HandEyeData

__all__ = ["read_easy_handeye_samples"]

FloatArray = NDArray[np.float64]

#: easy_handeye's calibration_type -> calgraph's setup
_TYPES = {"eye_in_hand": "eye_in_hand", "eye_on_base": "eye_to_hand"}


def _transform(obj: Any, where: str, p: Path) -> FloatArray:
    try:
        t = obj["translation"]
        r = obj["rotation"]
        xyz = [float(t[k]) for k in "xyz"]
        q = np.array([float(r[k]) for k in "xyzw"])
    except (KeyError, TypeError, ValueError):
        raise InputError(
            "expected translation {x, y, z} and rotation {x, y, z, w} numbers", path=p, field=where
        ) from None
    if not np.all(np.isfinite(q)) or not np.all(np.isfinite(xyz)) or abs(np.linalg.norm(q) - 1) > 1e-3:
        raise InputError(
            f"rotation must be a finite unit quaternion, norm {np.linalg.norm(q):.6g}", path=p, field=where
        )
    T = np.eye(4)
    T[:3, :3] = matrices_from_quat_xyzw(q)
    T[:3, 3] = xyz
    return T


def read_easy_handeye_samples(path: str | Path, setup: str | None = None) -> HandEyeData:
    """A hand/eye session (``T_base_hand``, ``T_cam_target``) from an easy_handeye2 ``.samples`` file.

    ``setup`` ("eye_in_hand" / "eye_to_hand") is needed when the file's ``calibration_type`` is
    empty, and must agree with it otherwise. Raises :class:`InputError` naming the file and field.
    """
    p = Path(path)
    text = read_text(p, what="easy_handeye samples file")
    try:
        import yaml
    except ImportError as exc:  # pragma: no cover - pyyaml is in the dist extra
        raise InputError("easy_handeye samples need pyyaml: pip install 'calgraph[dist]'", path=p) from exc
    try:
        obj = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputError(f"not valid YAML: {exc}", path=p, line=None if mark is None else mark.line + 1) from None
    if not isinstance(obj, dict) or not isinstance(obj.get("samples"), list):
        raise InputError("expected a mapping with a 'samples' list", path=p, field="samples")
    params = obj.get("parameters") or {}
    kind = str(params.get("calibration_type") or "") if isinstance(params, dict) else ""
    if kind and kind not in _TYPES:
        raise InputError(f"expected one of {sorted(_TYPES)}, got {kind!r}", path=p, field="calibration_type")
    file_setup = _TYPES.get(kind)
    if setup is not None and setup not in SETUPS:
        raise InputError(f"setup must be one of {SETUPS}, got {setup!r}", field="setup")
    if file_setup is not None and setup is not None and setup != file_setup:
        raise InputError(f"the file says {kind!r}, not {setup!r}", path=p, field="calibration_type")
    chosen = file_setup or setup
    if chosen is None:
        raise InputError(
            "calibration_type is empty: give the setup (eye_in_hand or eye_to_hand)", path=p, field="setup"
        )
    H, C = [], []
    for i, s in enumerate(obj["samples"]):
        if not isinstance(s, dict):
            raise InputError("expected a mapping with robot and tracking", path=p, field=f"samples[{i}]")
        robot = _transform(s.get("robot"), f"samples[{i}].robot", p)
        H.append(robot if chosen == "eye_in_hand" else invert_transform(robot))
        C.append(_transform(s.get("tracking"), f"samples[{i}].tracking", p))
    if len(H) < 3:
        raise InputError(f"expected at least 3 samples, got {len(H)}", path=p, field="samples")
    return HandEyeData(
        setup=chosen,
        T_base_hand=np.stack(H),
        T_cam_target=np.stack(C),
        source=f"{p} (easy_handeye2 samples, {len(H)} stations)",
    )
