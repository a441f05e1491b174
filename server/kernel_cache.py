"""Where numba keeps the compiled kernels: one directory per version of the package's sources.

numba's disk cache (`cache=True`) checks a compiled function against the one file it is defined
in. The control pass and the cell's period are compiled with kernels of other modules inlined, so
after a change to one of those (a `git pull`, an edit) the cached pass would go on running the
old code, silently. The cache directory is therefore named by a hash of every source file of the
package: any change compiles afresh, and the directories of other versions are removed.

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


def sources_fingerprint(package_dir: Path) -> str:
    """A hash of every `.py` file under `package_dir`, names and contents."""
    h = hashlib.sha1()
    for path in sorted(package_dir.rglob("*.py")):
        h.update(path.relative_to(package_dir).as_posix().encode())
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
