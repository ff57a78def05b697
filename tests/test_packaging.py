"""Packaging: one installed namespace, ``calgraph``, that lives next to Hugging Face ``datasets``.

The slow test builds the wheel, checks what it holds, installs it into a fresh venv together with
Hugging Face's ``datasets`` and runs the CLI there, from a directory outside the repository.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import calgraph

REPO = Path(__file__).resolve().parents[1]
TOP_LEVEL = ("estimation", "planning", "perception", "datasets")

#: run in a child: where ``calgraph`` comes from and, for each repository folder name, whether a top-level
#: import of that name finds one of calgraph's folders (the module's folder is calgraph.<name>'s, or sits in a
#: checkout whose calgraph/<name> links to it); another distribution's module of that name (Hugging Face
#: datasets) is fine
_PROBE = """
import importlib, importlib.util, json
from pathlib import Path
import calgraph, calgraph.estimation.geometry
ours = {}
for name in %r:
    spec = importlib.util.find_spec(name)
    if spec is None or spec.origin is None:
        ours[name] = None
        continue
    folder = Path(spec.origin).resolve().parent
    sub = Path(importlib.import_module("calgraph." + name).__file__).resolve().parent
    linked = (folder.parent / "calgraph" / name).resolve() == folder
    ours[name] = {"origin": spec.origin, "ours": folder == sub or linked}
print(json.dumps({"calgraph": str(Path(calgraph.__file__).resolve()), "top_level": ours}))
"""


def _probe(python: Path | str, cwd: Path, env: dict[str, str]) -> dict:
    out = subprocess.run(
        [str(python), "-c", _PROBE % (TOP_LEVEL,)], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    for name, found in got["top_level"].items():
        assert found is None or not found["ours"], f"top-level {name!r} imports calgraph's folder: {found}"
    return got


def _clean_env(**extra: str) -> dict[str, str]:
    """The environment without anything that points Python at this checkout or at the parent venv."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONSTARTUP")}
    env.update(extra)
    return env


def test_version_is_the_installed_distribution_version():
    assert isinstance(calgraph.__version__, str) and calgraph.__version__
    assert calgraph.__version__ == importlib.metadata.version("calgraph")


def test_only_calgraph_is_importable_outside_the_repository(tmp_path):
    # The package under test (this checkout's calgraph/) is put on the path alone, through a link, so the
    # repository root -- where estimation/ etc. sit as folders -- is not on sys.path; the environment's
    # install (editable or wheel) is there as well and must not expose them either.
    pkg = Path(calgraph.__file__).resolve().parent
    link_dir = tmp_path / "path"
    link_dir.mkdir()
    (link_dir / "calgraph").symlink_to(pkg, target_is_directory=True)
    work = tmp_path / "work"
    work.mkdir()
    got = _probe(sys.executable, work, _clean_env(PYTHONPATH=str(link_dir)))
    assert got["calgraph"] == str(pkg / "__init__.py")
    # the probe does see the folders when the checkout root itself is put on the path
    with pytest.raises(AssertionError, match="imports calgraph's folder"):
        _probe(sys.executable, work, _clean_env(PYTHONPATH=str(pkg.parent)))


# --------------------------------------------------------------------------- wheel + fresh venv (slow)


def _run(cmd: list[str], timeout: float = 600, **kw) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, **kw)


def _copy_source(dst: Path) -> Path:
    """Copy the checkout without build outputs and caches (a stale build/lib would leak into the wheel)."""
    skip = {".git", "build", "dist", ".venv", "__pycache__", ".pytest_cache", ".mypy_cache", ".ruff_cache"}

    def ignore(folder: str, names: list[str]) -> set[str]:
        out = {n for n in names if n in skip or n.endswith(".egg-info") or n == ".hypothesis" or n.endswith(".rrd")}
        if Path(folder).resolve() == REPO / "benchmarks":
            out.add("out")
        return out

    shutil.copytree(REPO, dst, symlinks=True, ignore=ignore)
    return dst


def _venv_python(venv_dir: Path) -> Path:
    return venv_dir / ("Scripts" if os.name == "nt" else "bin") / ("python.exe" if os.name == "nt" else "python")


@pytest.mark.slow
def test_wheel_installs_next_to_hugging_face_datasets(tmp_path):
    # Is the package index reachable? (needed for the build backend and for Hugging Face datasets)
    probe = _run([sys.executable, "-m", "pip", "download", "--no-deps", "-d", tmp_path / "probe", "datasets"])
    if probe.returncode != 0:
        pytest.skip(f"package index not reachable, cannot fetch Hugging Face datasets: {probe.stderr[-300:]}")

    # ---- build the wheel from a clean copy of the repository root
    src = _copy_source(tmp_path / "src")
    wheels = tmp_path / "wheels"
    built = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", wheels, "."], cwd=src)
    assert built.returncode == 0, built.stdout[-2000:] + built.stderr[-2000:]
    (wheel,) = wheels.glob("calgraph-*.whl")
    version = importlib.metadata.version("calgraph")
    assert wheel.name.startswith(f"calgraph-{version}-")

    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"calgraph", f"calgraph-{version}.dist-info"}, tops
    assert not [n for n in names if {"tests", "benchmarks"} & set(n.split("/")[:-1])]
    for must in (
        "calgraph/__init__.py",
        "calgraph/__main__.py",
        "calgraph/estimation/__init__.py",
        "calgraph/estimation/geometry/lie.py",
        "calgraph/planning/__init__.py",
        "calgraph/perception/__init__.py",
        "calgraph/datasets/__init__.py",
    ):
        assert must in names, must
    examples = sorted(p.name for p in (REPO / "datasets" / "examples").glob("*.json"))
    assert examples and all(f"calgraph/datasets/examples/{e}" in names for e in examples)
    schemas = sorted(p.name for p in (REPO / "datasets" / "schemas").glob("*.schema.json"))
    assert schemas and all(f"calgraph/datasets/schemas/{s}" in names for s in schemas)
    entry_points = zipfile.ZipFile(wheel).read(f"calgraph-{version}.dist-info/entry_points.txt").decode()
    assert "calgraph = calgraph.estimation.cli:run_cli" in entry_points

    # ---- a fresh venv that sees the running interpreter's packages (gtsam, casadi, ... are not re-downloaded)
    venv_dir = tmp_path / "venv"
    made = _run([sys.executable, "-m", "venv", "--system-site-packages", venv_dir])
    assert made.returncode == 0, made.stderr
    py = _venv_python(venv_dir)
    child_site = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    if sys.prefix != sys.base_prefix:
        # running inside a venv: --system-site-packages reaches the base interpreter only, so point the
        # child at this venv's site-packages too (a plain path: its .pth files, e.g. an editable calgraph
        # install, are not run)
        parent_sites = [p for p in [*site.getsitepackages(), sysconfig.get_paths()["purelib"]] if Path(p).is_dir()]
        (child_site / "zz_parent_site.pth").write_text("\n".join(dict.fromkeys(parent_sites)) + "\n")

    env = _clean_env(VIRTUAL_ENV=str(venv_dir), PATH=f"{py.parent}{os.pathsep}{os.environ.get('PATH', '')}")
    inst = _run([py, "-m", "pip", "install", "--no-deps", wheel], env=env)
    assert inst.returncode == 0, inst.stdout[-2000:] + inst.stderr[-2000:]
    hf = _run([py, "-m", "pip", "install", "datasets"], env=env, timeout=900)
    unreachable = ("NewConnectionError", "Could not find a version", "timed out")
    if hf.returncode != 0 and any(s in hf.stderr for s in unreachable):
        pytest.skip(f"package index not reachable, cannot install Hugging Face datasets: {hf.stderr[-300:]}")
    assert hf.returncode == 0, hf.stdout[-2000:] + hf.stderr[-2000:]

    # ---- in the venv, from a directory outside the repository
    work = tmp_path / "work"
    work.mkdir()
    calgraph_script = py.parent / ("calgraph.exe" if os.name == "nt" else "calgraph")
    listed = _run([calgraph_script, "datasets", "list"], cwd=work, env=env, timeout=300)
    assert listed.returncode == 0 and "Traceback" not in listed.stderr, listed.stderr[-2000:]
    table = listed.stdout.splitlines()  # the result (here the table) is on stdout
    kinds = [line.split()[1] for line in table if len(line.split()) > 1]
    assert "posegraph" in kinds, table
    as_json = _run([calgraph_script, "datasets", "list", "--json", "--kind", "posegraph"], cwd=work, env=env)
    assert as_json.returncode == 0, as_json.stderr[-2000:]
    rows = json.loads(as_json.stdout)["datasets"]
    assert rows and {r["kind"] for r in rows} == {"posegraph"}
    assert any(r["available"] for r in rows)  # the gtsam-shipped graphs are found from the installed package

    code = (
        "import json, datasets, calgraph, calgraph.datasets; "
        "print(json.dumps({'hf': datasets.__file__, 'load_dataset': hasattr(datasets, 'load_dataset'), "
        "'ours': calgraph.datasets.__file__, 'calgraph': calgraph.__file__, 'version': calgraph.__version__}))"
    )
    probe = _run([py, "-c", code], cwd=work, env=env, timeout=300)
    assert probe.returncode == 0, probe.stderr[-2000:]
    got = json.loads(probe.stdout.strip().splitlines()[-1])
    installed = (child_site / "calgraph").resolve()
    # the wheel's calgraph, not the parent's editable install or this checkout
    assert Path(got["calgraph"]).resolve() == installed / "__init__.py", got
    assert Path(got["ours"]).resolve() == installed / "datasets" / "__init__.py", got
    assert got["version"] == version
    # Hugging Face's datasets from a site-packages folder, with its own API
    hf_file = Path(got["hf"]).resolve()
    assert got["load_dataset"] and "site-packages" in hf_file.parts, got
    assert not hf_file.is_relative_to(REPO) and not hf_file.is_relative_to(installed), got

    # the wheel exposes no top-level estimation, planning, perception or datasets of its own
    assert _probe(py, work, env)["calgraph"] == str(installed / "__init__.py")
    helped = _run([py, "-m", "calgraph", "--help"], cwd=work, env=env, timeout=300)
    assert helped.returncode == 0, helped.stderr[-2000:]
    shutil.rmtree(venv_dir, ignore_errors=True)  # a few hundred MB; kept when a check above fails
