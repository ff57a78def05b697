"""The package face: every public name resolves from its module, and importing the types stays cheap."""

from __future__ import annotations

import subprocess
import sys

import calgraph.estimation.handeye as handeye


def test_every_public_name_resolves_to_its_home_module() -> None:
    assert sorted(handeye.__all__) == sorted(handeye._HOME)
    for name in handeye.__all__:
        value = getattr(handeye, name)
        module = f"calgraph.estimation.handeye.{handeye._HOME[name]}"
        assert getattr(sys.modules[module], name) is value


def test_the_data_types_and_datasets_import_without_gtsam_casadi_or_cv2() -> None:
    code = (
        "import sys, calgraph.estimation.handeye.data, calgraph.datasets; "
        "print(sorted(m for m in ('gtsam', 'casadi', 'cv2') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
