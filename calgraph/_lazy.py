"""Lazy re-exports: a package names its public objects and imports each from its home on first use.

Used by the package face and the sub-packages whose modules pull in heavy libraries (gtsam,
casadi, rerun, cv2), so that importing a package, or the CLI's ``--help``, stays cheap.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Mapping
from typing import Any


def load(package: str, homes: Mapping[str, str], name: str) -> Any:
    """The object ``name`` of ``package``, imported from ``homes[name]`` and cached in the package.

    ``homes`` maps a public name to its module: absolute (``"calgraph.datasets"``), relative to the
    package (``".graph"``, or just ``"graph"``), optionally with the attribute after a colon when it
    has another name there (``"calgraph.datasets:load"``). For use in a module ``__getattr__``.
    """
    home = homes.get(name)
    if home is None:
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    module, _, attr = home.partition(":")
    if not module.startswith("calgraph"):
        module = f"{package}.{module.lstrip('.')}"
    value = getattr(importlib.import_module(module), attr or name)
    setattr(sys.modules[package], name, value)
    return value


def names(package: str, homes: Mapping[str, str]) -> list[str]:
    """What ``dir(package)`` lists: its loaded names and every lazy public name. For a module ``__dir__``."""
    return sorted(set(vars(sys.modules[package])) | set(homes))
