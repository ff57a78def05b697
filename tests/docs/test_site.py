"""The documentation site (mkdocs.yml, docs/api/*.md): every entry point of the ``calgraph`` face has its
reference, every ``::: name`` of the API pages names a real object, and the nav lists every page. The
strict build itself (``mkdocs build --strict``, warnings as errors) runs in .ci/run."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import calgraph

REPO = Path(__file__).resolve().parents[2]
API = REPO / "docs" / "api"


def _documented() -> set[str]:
    names: set[str] = set()
    for page in API.glob("*.md"):
        names |= set(re.findall(r"^::: ([\w.]+)$", page.read_text(encoding="utf-8"), flags=re.M))
    return names


def _resolve(dotted: str) -> object:
    """The object ``dotted`` names: the longest importable module prefix, then attributes."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:k]))
        except ModuleNotFoundError:
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)
        return obj
    raise AssertionError(f"{dotted} names nothing importable")


def test_every_entry_point_of_the_face_has_its_reference() -> None:
    documented = _documented()
    missing = []
    for name in calgraph._PUBLIC:
        obj = getattr(calgraph, name)
        if f"{obj.__module__}.{obj.__name__}" not in documented:
            missing.append(f"{name} ({obj.__module__}.{obj.__name__})")
    assert not missing, missing


def test_every_reference_names_a_real_object() -> None:
    documented = _documented()
    assert len(documented) > 40
    for dotted in sorted(documented):
        obj = _resolve(dotted)
        if not isinstance(obj, type(calgraph)):  # a module documents itself; others must be defined there
            assert f"{obj.__module__}.{obj.__name__}" == dotted, dotted  # type: ignore[attr-defined]


def test_nav_lists_every_page() -> None:
    nav = (REPO / "mkdocs.yml").read_text(encoding="utf-8")
    pages = {str(p.relative_to(REPO / "docs")) for p in (REPO / "docs").rglob("*.md")}
    listed = set(re.findall(r":\s*([\w/]+\.md)\s*$", nav, flags=re.M))
    assert pages == listed, pages ^ listed
