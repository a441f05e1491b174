"""Where numba keeps the compiled kernels: one directory per version of the kernels' sources.

numba's disk cache (`cache=True`) checks a compiled function against the one file it is defined
in. The control pass and the cell's period are compiled with kernels of other modules inlined, so
after a change to one of those (a `git pull`, an edit) the cached pass would go on running the
old code, silently. The cache directory is therefore named by a hash of the kernels' sources:
every file of the package that imports numba, and every project module those import, however
indirectly (module-level constants a kernel reads are frozen into it when it compiles). An edit
of anything else — the API, the sweeps, the panels, the CLI — compiles nothing; a change to a
kernel's sources compiles afresh, and the directories of other versions are removed.

`server/__init__.py` calls `use_kernel_cache` before any module defines a kernel. It only sets
numba's `NUMBA_CACHE_DIR` (and numba's config, when numba is already imported), so the layers
that never compile anything do not import numba for it. `DUET_NUMBA_CACHE_ROOT` moves the root
(default: `.numba_cache` next to the package).
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import sys
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
ROOT_ENV = "DUET_NUMBA_CACHE_ROOT"
_FINGERPRINT = re.compile(r"[0-9a-f]{16}")


_USES_NUMBA = re.compile(rb"^[ \t]*(?:import numba|from numba[ .])", re.MULTILINE)


def project_modules(root: Path) -> dict[str, Path]:
    """Every module of the project's packages under root (top-level folders with an
    `__init__.py`), by dotted name: a package by its name, its `__init__.py` as the file."""
    out: dict[str, Path] = {}
    for top in sorted(root.iterdir()):
        if not (top / "__init__.py").is_file():
            continue
        for path in top.rglob("*.py"):
            parts = path.relative_to(root).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


# `import a.b, c as d` and `from .a import (b, c as d)` (parenthesised over lines, too), anywhere
# in a file: function-level imports count. A text scan, not a parse: it runs at every start of a
# server process (~20 ms for the kernels' files, where `ast` took ~0.4 s); a line in a docstring
# that reads like an import only ever adds a file, which costs a needless compile, never a stale
# kernel.
_IMPORT = re.compile(
    r"^[ \t]*(?:from[ \t]+(\.*[\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n#;]*)|import[ \t]+([^\n#;]*))",
    re.MULTILINE,
)


def _names(listed: str) -> list[str]:
    """`a, b as c` or `(a,\n b)` → ["a", "b"]."""
    out = []
    for item in listed.strip("()").replace("\\", " ").split(","):
        words = item.split()
        if words:
            out.append(words[0])
    return out


def project_imports(root: Path, path: Path, modules: dict[str, Path] | None = None) -> set[Path]:
    """The project files `path` imports anywhere in it (function-level imports included), with
    the `__init__.py` of every package on the way. `modules`: `project_modules(root)`, if the
    caller has it already."""
    modules = project_modules(root) if modules is None else modules
    package = path.relative_to(root).with_suffix("").parts[:-1]
    names: list[str] = []
    for m in _IMPORT.finditer(path.read_text(encoding="utf-8")):
        source, listed, plain = m.groups()
        if plain is not None:
            names += _names(plain)
            continue
        level = len(source) - len(source.lstrip("."))
        parts = list(package[: len(package) - level + 1]) if level else []
        module = ".".join([*parts, *filter(None, source.lstrip(".").split("."))])
        names.append(module)
        names += [f"{module}.{n}" for n in _names(listed)]  # `from pkg import module`
    found: set[Path] = set()
    for name in names:
        parts = name.split(".")
        for k in range(1, len(parts) + 1):
            f = modules.get(".".join(parts[:k]))
            if f is not None:
                found.add(f)
    return found


def kernel_sources(package_dir: Path) -> list[Path]:
    """The files whose change must recompile: every `.py` file under `package_dir` that imports
    numba, and the project files (under its parent) they import, transitively."""
    root = package_dir.parent
    modules = project_modules(root)
    todo = [p for p in sorted(package_dir.rglob("*.py")) if _USES_NUMBA.search(p.read_bytes())]
    seen: set[Path] = set()
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        todo += sorted(project_imports(root, path, modules) - seen)
    return sorted(seen)


def sources_fingerprint(package_dir: Path) -> str:
    """A hash of the kernels' sources (`kernel_sources`), names and contents."""
    h = hashlib.sha1()
    root = package_dir.parent
    for path in kernel_sources(package_dir):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def use_kernel_cache(package_dir: Path = PACKAGE_DIR, root: Path | None = None) -> Path:
    """Point numba's cache at `root / <fingerprint of package_dir>` (removing the other
    versions' directories under `root`); returns that directory."""
    if root is None:
        root = Path(os.environ.get(ROOT_ENV, package_dir.parent / ".numba_cache"))
    cache = root / sources_fingerprint(package_dir)
    if not cache.is_dir():
        if root.is_dir():
            for stale in root.iterdir():  # only our own: directories named like a fingerprint
                if stale.is_dir() and _FINGERPRINT.fullmatch(stale.name):
                    shutil.rmtree(stale, ignore_errors=True)  # another process may race us
        cache.mkdir(parents=True, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = str(cache)
    numba = sys.modules.get("numba")
    if numba is not None:  # imported first: its config has read the environment already
        numba.config.CACHE_DIR = str(cache)
    return cache
