"""The package face: ``import calgraph`` is cheap and every entry point it names resolves to its home."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import calgraph


@pytest.mark.parametrize("name", sorted(calgraph._PUBLIC))
def test_every_public_name_is_the_object_in_its_home_module(name: str) -> None:
    module, attr = calgraph._PUBLIC[name].split(":")
    assert getattr(calgraph, name) is getattr(importlib.import_module(module), attr)
    assert name in calgraph.__all__ and name in dir(calgraph)


def test_unknown_names_raise_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        calgraph.nope  # noqa: B018


def test_importing_calgraph_loads_no_heavy_module() -> None:
    code = "import sys, calgraph; print(sorted(m for m in ('gtsam', 'casadi', 'rerun', 'cv2') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
