"""The full fuzz campaign runs only when asked for: ``pytest -m fuzz`` (its small version always runs)."""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    expr = config.option.markexpr or ""
    if "fuzz" in expr and "not fuzz" not in expr:
        return
    skip = pytest.mark.skip(reason="the full fuzz campaign: run it with pytest -m fuzz")
    for item in items:
        if item.get_closest_marker("fuzz") is not None:
            item.add_marker(skip)
