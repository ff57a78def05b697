"""``calgraph SUBCOMMAND --help`` names the docs/formats.md section of the subcommand's formats, and the
section exists."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from calgraph.estimation.cli import COMMANDS, main

FORMATS = Path(__file__).resolve().parents[2] / "docs" / "formats.md"


def _anchors() -> set[str]:
    headings = re.findall(r"^## (.+)$", FORMATS.read_text(encoding="utf-8"), flags=re.M)
    return {re.sub(r"[-\s]+", "-", re.sub(r"[^\w\s-]", "", h).strip().lower()) for h in headings}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_names_its_formats_section(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([command, "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps the epilog
    named = re.findall(r"docs/formats\.md#([\w-]+)", text)
    assert named, text[-300:]
    extra = re.findall(r"(?<=[ (])#([\w-]+)", text)  # further sections named after the first
    assert set(named + extra) <= _anchors()
