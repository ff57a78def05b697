"""Options out of range are input errors (exit 2) naming the option, before any solver sees them."""

from __future__ import annotations

from typing import Any

import pytest


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (("handeye", "--robust", "huber", "--robust-k", "-1"), "--robust-k"),
        (("handeye", "--robust", "huber", "--robust-k", "nan"), "--robust-k"),
        (("handeye", "--robust", "cauchy", "--robust-k", "0"), "--robust-k"),
        (("posegraph", "--robust", "huber", "--robust-param", "inf"), "--robust-param"),
        (("posegraph", "--max-iterations", "-1"), "--max-iterations"),
        (("range", "--iterations", "-1"), "--iterations"),
    ],
)
def test_out_of_range_options_exit_2_naming_the_option(cli: Any, argv: tuple[str, ...], option: str) -> None:
    r = cli(*argv, "--json")
    assert r.code == 2, r.stderr
    assert r.json["exit_code"] == 2 and option in r.json["error"]
    assert "Traceback" not in r.stderr


def test_in_range_values_still_run(cli: Any) -> None:
    assert cli("handeye", "--robust", "huber", "--robust-k", "2.5", "--json").code == 0
    assert cli("posegraph", "--max-iterations", "0", "--json").code == 0
