"""The layering rule: each layer imports only downward.

Every module of a layer is imported in a fresh interpreter, and `sys.modules` is checked for
packages the layer must not pull in (directly or through anything it imports). An import error
in any module of a layer fails the test too: a layer that cannot be imported cannot be checked.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

LAYERS: dict[str, tuple[str, ...]] = {
    "task_library": ("mujoco", "viser", "fastapi", "uvicorn", "pinocchio", "numba"),
    "server.control": ("mujoco", "viser", "fastapi", "uvicorn"),
    "web_panels": ("mujoco", "fastapi", "numba"),
    # sweeps serve the CLI, the API and the workbench; the simulation is imported by the worker
    # task only, so planning, tables and reports never load MuJoCo in the client
    "server.sweep": ("mujoco", "viser", "fastapi", "uvicorn"),
}

# Runs in the child interpreter: import the package and every submodule, recording after each
# import which forbidden top-level packages have appeared in sys.modules.
_PROBE = r"""
import importlib, json, pkgutil, sys, traceback

package, forbidden = sys.argv[1], set(sys.argv[2].split(","))
report = {"modules": [], "errors": {}, "pulled": {}}

def loaded():
    return sorted(forbidden & {name.partition(".")[0] for name in sys.modules})

def record(name):
    report["modules"].append(name)
    new = [p for p in loaded() if not any(p in v for v in report["pulled"].values())]
    if new:
        report["pulled"][name] = new

def onerror(name):
    report["errors"][name] = traceback.format_exc(limit=3)

try:
    pkg = importlib.import_module(package)
    record(package)
except Exception:
    report["errors"][package] = traceback.format_exc(limit=3)
else:
    for info in pkgutil.walk_packages(pkg.__path__, package + ".", onerror=onerror):
        try:
            importlib.import_module(info.name)
        except Exception:
            report["errors"][info.name] = traceback.format_exc(limit=3)
        else:
            record(info.name)
report["loaded"] = loaded()
project = ("scenes", "server", "task_library", "web_panels")
report["project"] = sorted(m for m in sys.modules if m.partition(".")[0] in project)
print(json.dumps(report))
"""


def _probe(package: str, forbidden: tuple[str, ...]) -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, package, ",".join(forbidden)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, f"probe of {package} crashed:\n{proc.stderr}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_layer_imports_only_downward(package):
    forbidden = LAYERS[package]
    report = _probe(package, forbidden)
    assert not report["errors"], "modules that fail to import:\n" + "\n".join(
        f"--- {name}\n{tb}" for name, tb in report["errors"].items()
    )
    assert report["modules"][0] == package  # the package itself was imported and checked
    assert not report["loaded"], (
        f"{package} pulls in {report['loaded']}; first pulled by: {report['pulled']}"
    )


# The project's own layers: what each may import of the others (a module is allowed when it is
# one of these or inside one; the empty package modules `server`, `server.cell`, ... on the way
# to an allowed module are allowed too, and so is `server.kernel_cache`, which the `server`
# package's init runs: it only names numba's cache directory, and `server.compiled_record`, a
# numba type below every layer that compiled kernels take their inputs in). The panels get the loops'
# snapshot and geometry types from their MuJoCo-free modules, never the loops themselves.
PROJECT_LAYERS: dict[str, tuple[str, ...]] = {
    "scenes": ("scenes",),
    "task_library": ("task_library", "scenes"),
    "server.control": (
        "server.control", "server.kernel_cache", "server.compiled_record", "scenes",
        "task_library",
    ),
    "web_panels": (
        "web_panels", "scenes", "task_library", "server.kernel_cache",
        "server.bind", "server.session.views", "server.cell.geometry",
    ),
}  # fmt: skip


def _allowed(module: str, allowed: tuple[str, ...]) -> bool:
    return any(
        module == a or module.startswith(a + ".") or a.startswith(module + ".") for a in allowed
    )


def _project_violations(package: str) -> list[str]:
    report = _probe(package, ("mujoco",))
    assert not report["errors"], report["errors"]
    return [m for m in report["project"] if not _allowed(m, PROJECT_LAYERS.get(package, ()))]


@pytest.mark.parametrize("package", sorted(PROJECT_LAYERS))
def test_layer_imports_only_the_project_layers_below_it(package):
    assert _project_violations(package) == []


def test_the_project_layer_check_sees_a_violation():
    """The session layer imports the cell and the controller: checked against the panels' rule
    it must fail."""
    PROJECT_LAYERS["server.session"] = PROJECT_LAYERS["web_panels"]
    try:
        bad = _project_violations("server.session")
    finally:
        del PROJECT_LAYERS["server.session"]
    assert "server.cell.mujoco_cell" in bad and "server.control.task_controller" in bad


def test_probe_detects_a_violation():
    """The probe is not vacuous: the MuJoCo cell layer does pull mujoco, and the probe sees it."""
    report = _probe("server.cell", ("mujoco",))
    assert not report["errors"]
    assert "server.cell.mujoco_cell" in report["modules"]
    assert report["loaded"] == ["mujoco"]
    assert any("mujoco" in v for v in report["pulled"].values())


# --- no references to the developer machine's shared folder -----------------------------------

_FORBIDDEN_PATHS = ("../" + "shared", "/work/" + "shared")  # split so this file does not match
_SUFFIXES = {".py", ".toml", ".md", ".cfg", ".ini", ".yml", ".yaml", ".sh", ".txt"}
_NAMES = {"Makefile", "run"}  # `run` is .ci/run
_SKIP_DIRS = {".git", ".venv", "__pycache__", ".pytest_cache", ".ruff_cache", "build", "dist"}


def _project_files() -> list[Path]:
    """Tracked files plus new, not ignored ones (files being written are not tracked yet)."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=REPO,
            capture_output=True,
            check=True,
        ).stdout
        paths = [REPO / p for p in out.decode().split("\0") if p]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout (e.g. a tarball)
        paths = [
            p
            for p in REPO.rglob("*")
            if not _SKIP_DIRS & set(p.relative_to(REPO).parts) and not p.name.endswith(".egg-info")
        ]
    return [p for p in paths if p.is_file() and (p.suffix in _SUFFIXES or p.name in _NAMES)]


def test_no_file_references_the_shared_folder():
    files = _project_files()
    names = {p.relative_to(REPO).as_posix() for p in files}
    assert {"pyproject.toml", "Makefile", ".ci/run"} <= names, sorted(names)
    offenders = [
        f"{p.relative_to(REPO)}: {bad}"
        for p in files
        for bad in _FORBIDDEN_PATHS
        if bad in p.read_text(encoding="utf-8", errors="replace")
    ]
    assert not offenders, offenders
