"""The CLI is a leaf: nothing outside estimation/cli imports it, and ``calgraph --help`` imports no estimator."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
#: the ``python -m calgraph`` entry point
ALLOWED = {"calgraph/__main__.py"}


def _imports_cli(tree: ast.AST) -> list[int]:
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            if any(
                a.name == "calgraph.estimation.cli" or a.name.startswith("calgraph.estimation.cli.") for a in node.names
            ):
                lines.append(node.lineno)
        elif isinstance(node, ast.ImportFrom) and node.module is not None:
            m = node.module
            if m == "calgraph.estimation.cli" or m.startswith("calgraph.estimation.cli."):
                lines.append(node.lineno)
            elif m == "calgraph.estimation" and any(a.name == "cli" for a in node.names):
                lines.append(node.lineno)
    return lines


def test_nothing_outside_the_cli_imports_it():
    offenders = []
    for top in ("calgraph", "estimation", "planning", "perception", "datasets", "benchmarks"):
        for dirpath, _dirnames, filenames in os.walk(ROOT / top):  # does not follow calgraph/'s links
            rel_dir = Path(dirpath).relative_to(ROOT)
            if rel_dir.parts[:2] == ("estimation", "cli"):
                continue
            for name in filenames:
                if not name.endswith(".py"):
                    continue
                rel = (rel_dir / name).as_posix()
                if rel in ALLOWED:
                    continue
                tree = ast.parse((ROOT / rel).read_text(), filename=rel)
                offenders += [f"{rel}:{line}" for line in _imports_cli(tree)]
    assert not offenders, f"import calgraph.estimation.cli outside estimation/cli: {offenders}"


def test_the_scan_sees_an_import_of_the_cli():
    assert _imports_cli(ast.parse("from calgraph.estimation.cli import main")) == [1]
    assert _imports_cli(ast.parse("import calgraph.estimation.cli.handeye")) == [1]
    assert _imports_cli(ast.parse("from calgraph.estimation import cli")) == [1]
    assert _imports_cli(ast.parse("from calgraph.estimation import jobs")) == []


def test_top_level_help_imports_no_heavy_module():
    code = (
        "import sys, contextlib, io\n"
        "from calgraph.estimation.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        "        main(['--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
        "heavy = ('gtsam', 'casadi', 'rerun', 'cv2', 'calgraph.estimation.handeye', 'calgraph.estimation.posegraph',\n"
        "         'calgraph.estimation.mapmerge', 'calgraph.estimation.batch', 'calgraph.estimation.demo')\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in heavy or m in heavy\n"
        "             or m.startswith('calgraph.estimation.jobs.') and m != 'calgraph.estimation.jobs.context'))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


SUBCOMMANDS = (
    "posegraph",
    "handeye",
    "handeye-plan",
    "plan",
    "mapmerge",
    "cluster",
    "range",
    "batch",
    "batch-summary",
    "demo",
    "datasets",
)


def test_no_subcommand_help_imports_a_solver_or_the_recorder():
    code = (
        "import sys, contextlib, io\n"
        "from calgraph.estimation.cli import main\n"
        "out = {}\n"
        f"for name in {SUBCOMMANDS!r}:\n"
        "    with contextlib.redirect_stdout(io.StringIO()):\n"
        "        try:\n"
        "            main([name, '--help'])\n"
        "        except SystemExit:\n"
        "            pass\n"
        "    out[name] = sorted(m for m in sys.modules if m in ('gtsam', 'casadi', 'rerun', 'cv2', 'numba', 'scipy'))\n"
        "print(out)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    seen = eval(out.stdout)  # noqa: S307  (our own print of a dict of lists of names)
    assert set(seen) == set(SUBCOMMANDS)
    assert all(mods == [] for mods in seen.values()), seen
