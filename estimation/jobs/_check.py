"""Parameter checks of the job functions (what argparse checks for the CLI), raising InputError naming the option."""

from __future__ import annotations

import numbers
import os
from collections.abc import Collection
from typing import Any

from calgraph.estimation.errors import InputError


def choice(value: Any, choices: Collection[Any], option: str, *, optional: bool = False) -> Any:
    """``value`` if it is one of ``choices`` (or None when ``optional``)."""
    if value is None and optional:
        return None
    if value not in choices:
        raise InputError(f"invalid choice {value!r} (choose from {', '.join(map(repr, choices))})", field=option)
    return value


def flag(value: Any, option: str) -> bool:
    """A boolean switch (``store_true`` option)."""
    if not isinstance(value, bool):
        raise InputError(f"expected true or false, got {value!r}", field=option)
    return value


def integer(value: Any, option: str, *, optional: bool = False, minimum: int | None = None) -> Any:
    """An integer (``type=int`` option), as ``int``, at least ``minimum`` if given; None passes when ``optional``."""
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputError(f"expected an integer, got {value!r}", field=option)
    n = int(value)
    if minimum is not None and n < minimum:
        raise InputError(f"expected an integer >= {minimum}, got {n}", field=option)
    return n


def number(value: Any, option: str, *, optional: bool = False) -> Any:
    """A real number (``type=float`` option), as ``float``; None passes when ``optional``."""
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"expected a number, got {value!r}", field=option)
    return float(value)


def text(value: Any, option: str, *, optional: bool = False) -> Any:
    """A string or path; None passes when ``optional``."""
    if value is None and optional:
        return None
    if not isinstance(value, (str, os.PathLike)):
        raise InputError(f"expected a string, got {value!r}", field=option)
    return value


def output(value: Any, option: str) -> Any:
    """An optional output file name (None passes), checked writable before the run does its work."""
    if value is None:
        return None
    text(value, option)
    from calgraph.estimation.files import check_output_path

    check_output_path(value, field=option)
    return value


def exclusive(first: str, given_first: bool, second: str, given_second: bool) -> None:
    """Two options that cannot be given together (argparse's mutually exclusive group)."""
    if given_first and given_second:
        raise InputError(f"not allowed with {first}", field=second)
