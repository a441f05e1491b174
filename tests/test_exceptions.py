"""One exception root: every exception class the project defines is a `DuetError`.

Each module of the project's packages is imported in a fresh interpreter and every exception
class defined there is checked. A module that cannot be imported here for want of an optional
dependency (the ROS 2 bridge without rclpy), and any class defined inside a function, is read
from its source instead: a class whose base is an exception (a builtin one, one of the
project's, or a name ending in Error / Exception) must list `DuetError` or one of the project's
`DuetError` classes among its bases.
"""

from __future__ import annotations

import ast
import builtins
import json
import subprocess
import sys
from pathlib import Path

from scenes.errors import DuetError

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("scenes", "task_library", "server", "web_panels")

# Not yet under the root: their files were being edited elsewhere when the root came (issue 29,
# item 2). A class added here is a step back; remove one once it derives from DuetError.
PENDING = {
    "server.session.calibration_store.CalibrationStoreError",
    "web_panels.number_field.NumberInputError",
}

_PROBE = r"""
import importlib, inspect, json, pkgutil, sys

from scenes.errors import DuetError

project = set(sys.argv[1].split(","))
classes, unimported, errors = {}, [], {}
for package in sorted(project):
    names = [package]
    pkg = importlib.import_module(package)
    names += [i.name for i in pkgutil.walk_packages(pkg.__path__, package + ".")]
    for name in names:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if (e.name or "").partition(".")[0] in project:
                errors[name] = repr(e)
            else:
                unimported.append(name)  # an optional dependency is missing here
            continue
        except Exception as e:
            errors[name] = repr(e)
            continue
        for obj in vars(module).values():
            if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == name:
                classes[f"{name}.{obj.__name__}"] = issubclass(obj, DuetError)
print(json.dumps({"classes": classes, "unimported": unimported, "errors": errors}))
"""


def _probe() -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, ",".join(PACKAGES)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"probe crashed:\n{proc.stderr}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _module(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _base_names(node: ast.ClassDef) -> list[str]:
    out = []
    for base in node.bases:
        if isinstance(base, ast.Name):
            out.append(base.id)
        elif isinstance(base, ast.Attribute):
            out.append(base.attr)
    return out


def _builtin_exception(name: str) -> bool:
    obj = getattr(builtins, name, None)
    return isinstance(obj, type) and issubclass(obj, BaseException)


def _outside_the_root(report: dict) -> set[str]:
    classes: dict[str, bool] = report["classes"]
    project_names = {key.rpartition(".")[2] for key in classes}
    duet_names = {key.rpartition(".")[2] for key, ok in classes.items() if ok} | {"DuetError"}
    outside = {key for key, ok in classes.items() if not ok}
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            module = _module(path)
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if not isinstance(node, ast.ClassDef) or f"{module}.{node.name}" in classes:
                    continue
                bases = _base_names(node)
                is_exception = any(
                    _builtin_exception(b)
                    or b in project_names
                    or b.endswith(("Error", "Exception"))
                    for b in bases
                )
                if is_exception and not any(b in duet_names for b in bases):
                    outside.add(f"{module}.{node.name}")
    return outside


def test_every_exception_class_of_the_project_is_a_duet_error():
    report = _probe()
    assert not report["errors"], f"modules that fail to import: {report['errors']}"
    assert "task_library.storage.PresetError" in report["classes"]  # the walk saw the classes
    outside = _outside_the_root(report)
    assert outside <= PENDING, f"exception classes not under DuetError: {sorted(outside - PENDING)}"


def test_the_root_keeps_each_class_s_own_base():
    from scenes.workpiece import UnknownWorkpieceError, WorkpieceError
    from task_library.storage import PresetNotFoundError

    assert issubclass(WorkpieceError, DuetError) and issubclass(WorkpieceError, ValueError)
    assert issubclass(UnknownWorkpieceError, DuetError)
    assert issubclass(PresetNotFoundError, KeyError) and issubclass(PresetNotFoundError, ValueError)
    try:
        raise UnknownWorkpieceError("no such part")
    except ValueError as e:  # what callers catch today still catches it
        assert isinstance(e, DuetError)


def test_the_source_check_sees_a_class_outside_the_root(tmp_path, monkeypatch):
    me = sys.modules[__name__]
    pkg = tmp_path / "scenes"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text(
        "from scenes.errors import DuetError\n"
        "class Good(DuetError, ValueError): pass\n"
        "class Bad(RuntimeError): pass\n"
        "def f():\n    class Inner(KeyError): pass\n"
        "class NotAnError: pass\n"
    )
    monkeypatch.setattr(me, "REPO", tmp_path)
    monkeypatch.setattr(me, "PACKAGES", ("scenes",))
    found = me._outside_the_root({"classes": {}, "unimported": ["scenes.a"], "errors": {}})
    assert found == {"scenes.a.Bad", "scenes.a.Inner"}
