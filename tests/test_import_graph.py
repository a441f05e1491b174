"""No import circles between the project's modules: every import counts, at module level or
inside a function (a function-level import hides a circle, it does not remove it), read from the
sources (`server.kernel_cache.project_imports`), so nothing is imported to check it."""

from __future__ import annotations

import re
from pathlib import Path

from server.kernel_cache import project_imports, project_modules

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("server", "scenes", "task_library", "web_panels")
# circles still to be untied; empty: any circle fails the test
KNOWN: set[frozenset[str]] = set()


def _module(path: Path, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    root = root.resolve()
    """module → the project modules it imports (its own packages' __init__ left out: a module
    always runs its package's __init__ first, which is no circle of its making)."""
    graph: dict[str, set[str]] = {}
    modules = project_modules(root)
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):  # (a resolved root: resolved paths)
            m = _module(path, root)
            deps = {_module(f, root) for f in project_imports(root, path, modules)}
            graph[m] = {d for d in deps if d != m and not m.startswith(d + ".")}
    return graph


def circles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[frozenset[str]] = []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in graph:
                    continue
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = set()
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.add(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        found.append(frozenset(comp))
    return found


def test_the_project_has_no_import_circle_but_the_known_ones():
    found = set(circles(import_graph()))
    assert found <= KNOWN, f"new import circles: {[sorted(c) for c in found - KNOWN]}"


def test_the_check_sees_a_circle_through_a_function_level_import(tmp_path):
    pkg = tmp_path / "server"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from server import b\n")
    (pkg / "b.py").write_text("def f():\n    from server.c import g\n")
    (pkg / "c.py").write_text("import server.a\n")
    (pkg / "d.py").write_text("import server.a\n")  # imports into the circle, is not in it
    for other in PACKAGES[1:]:
        (tmp_path / other).mkdir()
    assert circles(import_graph(tmp_path)) == [frozenset({"server.a", "server.b", "server.c"})]


_FROM_IMPORT = re.compile(
    r"^[ \t]*from[ \t]+(scenes[\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n#;]*)", re.MULTILINE
)


def test_no_scenes_module_takes_a_private_name_from_another():
    """The scenes floor is split by job (generators, registry, collision helpers): what one module
    shares with another is public, so no `_name` crosses a file."""
    crossing = []
    for path in sorted((ROOT / "scenes").rglob("*.py")):
        for m in _FROM_IMPORT.finditer(path.read_text(encoding="utf-8")):
            names = [item.split()[0] for item in m.group(2).strip("()").split(",") if item.split()]
            crossing += [f"{path.name}: {m.group(1)}.{n}" for n in names if n.startswith("_")]
    assert not crossing, crossing
