"""The compiled kernels' disk cache is kept per version of the sources (`server/kernel_cache.py`):
numba alone re-checks only the file a cached kernel is defined in, so a kernel that inlines
another module's kernel would go on running that kernel's old code after it changed."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from server.kernel_cache import kernel_sources, sources_fingerprint, use_kernel_cache

REPO = Path(__file__).resolve().parents[1]


def _package(tmp_path: Path, callee_returns: int) -> Path:
    """A package whose cached kernel `caller.g` inlines `callee.f` from another file."""
    pkg = tmp_path / "kpkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text(
        f"import numba\n\n@numba.njit(cache=True)\ndef f():\n    return {callee_returns}\n"
    )
    (pkg / "caller.py").write_text(
        "import numba\nfrom kpkg.callee import f\n\n"
        "@numba.njit(cache=True)\ndef g():\n    return f()\n"
    )
    return pkg


def _run_caller(tmp_path: Path, guarded: bool) -> int:
    """`kpkg.caller.g()` in a fresh interpreter: numba's own cache next to the sources, or
    (guarded) the per-version cache under tmp_path / "cache"."""
    guard = (
        "from pathlib import Path\n"
        "from server.kernel_cache import use_kernel_cache\n"
        f"use_kernel_cache(Path({str(tmp_path / 'kpkg')!r}), Path({str(tmp_path / 'cache')!r}))\n"
    )
    code = (guard if guarded else "") + "import kpkg.caller\nprint(kpkg.caller.g())\n"
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{REPO}"}
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120,
        check=True,
    )  # fmt: skip
    return int(out.stdout.split()[-1])


@pytest.mark.slow  # compiles kernels in two fresh interpreters
def test_a_change_in_an_inlined_kernels_file_is_compiled_afresh(tmp_path):
    pkg = _package(tmp_path, 1)
    assert _run_caller(tmp_path, guarded=False) == 1
    assert _run_caller(tmp_path, guarded=True) == 1
    _package(tmp_path, 2)  # the callee's file changes; the caller's does not
    os.utime(pkg / "callee.py", ns=(1, 1))
    # numba's own check misses it: the premise of the per-version cache
    assert _run_caller(tmp_path, guarded=False) == 1
    assert _run_caller(tmp_path, guarded=True) == 2


def test_the_fingerprint_follows_the_kernels_sources_and_nothing_else(tmp_path):
    pkg = _package(tmp_path, 1)
    a = sources_fingerprint(pkg)
    assert sources_fingerprint(pkg) == a
    (pkg / "callee.py").write_text((pkg / "callee.py").read_text() + "\n")
    b = sources_fingerprint(pkg)
    assert b != a  # a kernel's file changed
    (pkg / "api.py").write_text("import kpkg.caller\nROUTES = 1\n")  # uses kernels, defines none
    assert sources_fingerprint(pkg) == b
    (pkg / "api.py").write_text("import kpkg.caller\nROUTES = 2\n")
    assert sources_fingerprint(pkg) == b  # an edit there compiles nothing
    (pkg / "limits.py").write_text("MAX = 3\n")  # a constant module, not imported yet
    assert sources_fingerprint(pkg) == b
    (pkg / "callee.py").write_text(
        "import numba\nfrom kpkg import limits\n\n@numba.njit(cache=True)\ndef f():\n"
        "    return limits.MAX\n"
    )
    c = sources_fingerprint(pkg)
    (pkg / "limits.py").write_text("MAX = 4\n")  # a kernel reads it: frozen in when compiled
    d = sources_fingerprint(pkg)
    (pkg / "new_kernel.py").write_text("import numba\n")
    assert len({a, b, c, d, sources_fingerprint(pkg)}) == 5


def test_the_projects_fingerprint_leaves_out_what_defines_no_kernel():
    files = {p.relative_to(REPO).as_posix() for p in kernel_sources(REPO / "server")}
    for kernel in ("server/control/control_pass.py", "server/cell/mujoco_cell.py",
                   "server/session/telemetry.py", "scenes/arms.py"):  # fmt: skip
        assert kernel in files
    for other in ("server/cli.py", "server/serve.py", "server/session/live.py"):
        assert other not in files
    for folder in ("server/api/", "server/sweep/", "server/ros2/", "web_panels/"):
        assert not any(f.startswith(folder) for f in files), folder


def test_other_versions_are_removed_and_nothing_else(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    pkg = _package(tmp_path, 1)
    root = tmp_path / "cache"
    (root / "0123456789abcdef").mkdir(parents=True)  # an older version's
    (root / "keep-me").mkdir()  # not ours
    cache = use_kernel_cache(pkg, root)
    assert cache == root / sources_fingerprint(pkg) and cache.is_dir()
    assert sorted(p.name for p in root.iterdir()) == sorted([cache.name, "keep-me"])
    assert os.environ["NUMBA_CACHE_DIR"] == str(cache)


def test_importing_the_server_points_numba_at_this_versions_cache(tmp_path):
    env = {**os.environ, "DUET_NUMBA_CACHE_ROOT": str(tmp_path), "PYTHONPATH": str(REPO)}
    env.pop("NUMBA_CACHE_DIR", None)
    code = textwrap.dedent("""
        import os, server, numba
        print(os.environ["NUMBA_CACHE_DIR"]); print(numba.config.CACHE_DIR)
    """)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    expected = str(tmp_path / sources_fingerprint(REPO / "server"))
    assert out.stdout.split() == [expected, expected]
