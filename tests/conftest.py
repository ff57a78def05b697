"""Shared fixtures: run the CLI in-process, locate the team's shared data."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings

from calgraph.datasets.registry import shared_dir
from calgraph.estimation.cli import main

# Property tests draw the same examples on every run (randomness from an explicit seed, never the clock).
settings.register_profile("calgraph", derandomize=True)
settings.load_profile("calgraph")


@dataclass
class CliRun:
    code: int
    stdout: str
    stderr: str

    @property
    def json(self) -> Any:
        return json.loads(self.stdout)


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Callable[..., CliRun]:
    """Run ``calgraph ARGS`` in-process inside ``tmp_path``; returns exit code and captured output."""
    monkeypatch.chdir(tmp_path)

    def run(*argv: str) -> CliRun:
        try:
            code = main(list(argv))
        except SystemExit as exc:  # argparse's --help and usage errors
            code = int(exc.code or 0)
        out, err = capsys.readouterr()
        return CliRun(code, out, err)

    return run


@pytest.fixture(scope="session")
def shared_datasets() -> Path:
    """``../shared/datasets``; tests that need it skip when it is absent (a user's fresh clone)."""
    d = shared_dir() / "datasets"
    if not d.is_dir():
        pytest.skip(f"shared datasets not found at {d} (set CALGRAPH_SHARED to the shared/ folder)")
    return d
