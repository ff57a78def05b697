"""calgraph: optimisation-centric calibration and estimation for robotics.

One namespace, four sub-packages (the repository's top-level folders)::

    calgraph.datasets     registries, file formats, seeded generators
    calgraph.perception   clustering and range from image flow (pure functions)
    calgraph.planning     V*GRAPH and E*GRAPH planners (pure functions)
    calgraph.estimation   factor-graph estimators, the shared state, the Rerun sink, the CLI

Importing ``calgraph`` is cheap: the names below are loaded on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: public name -> "module:attribute", imported on first access
_PUBLIC: dict[str, str] = {}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str) -> Any:
    if name in _PUBLIC:
        module, attr = _PUBLIC[name].split(":")
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'calgraph' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
