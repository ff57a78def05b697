"""docs/tutorial_posegraph.md: its Python blocks run in order, in one namespace, in a fresh folder (the
blocks' own asserts check the numbers: the optimised cost below the initial one, a certified optimum, an
ATE well below the odometry's), and they leave the files the tutorial says they write."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

TUTORIAL = Path(__file__).resolve().parents[2] / "docs" / "tutorial_posegraph.md"


def blocks() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", TUTORIAL.read_text(encoding="utf-8"), flags=re.S | re.M)


def test_tutorial_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    code = blocks()
    assert len(code) >= 7
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "tutorial"}
    for k, block in enumerate(code):
        exec(compile(block, f"{TUTORIAL.name} block {k + 1}", "exec"), namespace)
    for name in ("square.g2o", "truth.tum", "square.png", "square.rrd"):
        assert (tmp_path / name).stat().st_size > 0, name
    after = namespace["after"]
    before = namespace["before"]
    assert after.count == before.count == 32  # every pose of the two laps is compared
    assert os.listdir(tmp_path) and not any(p.endswith(".partial") for p in os.listdir(tmp_path))
