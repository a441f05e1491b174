"""Compile the hot path once, before anything is timed or paced.

The cell's period and the control tick's stages are numba kernels cached on disk
(`cache=True`, in `.numba_cache/<hash of the sources>`: `server/kernel_cache.py`). On a fresh
install, and after any change to the server's code, the first run compiles them (~1–2 min on a
2-core machine); after that they load from the cache in ~2 s per process. A live
session that compiled on the operator's first Run would freeze for those seconds, and two test
workers would compile the same kernels side by side, so the workbench and the test command
call `compile_hot_path` first: three short headless runs, one per kind of kernel signature
(a part held by the part arm in relative mode; a part on the table, one arm; deburring, whose
cell runs the cutting process's kernel too).
"""

from __future__ import annotations

import gc
import time

from server.session.loop import Session
from server.session.setup import prepare
from task_library.storage import load

# presets whose first periods touch every compiled stage (relative mode with the part held, the
# null-space objectives and tracking; single mode with the part on the table; the feed law and
# the cutting process)
_WARMUP_PRESETS = ("ring_3d_dual", "disc_single", "deburr_dual")
_PERIODS = 20
_ready = False  # this process has loaded the kernels
_frozen = False  # this process's long-lived objects are out of the collector's passes


def compile_hot_path() -> float:
    """Run `_PERIODS` control periods of each warm-up preset headless (default cell), once per
    process; returns the wall time [s] (large only when the kernels were compiled, 0 once
    loaded)."""
    global _ready
    if _ready:
        return 0.0
    t0 = time.perf_counter()
    for name in _WARMUP_PRESETS:
        session = Session(prepare(load(name)))
        session.begin()
        for _ in range(_PERIODS):
            session.step()
    _ready = True
    freeze_long_lived()
    return time.perf_counter() - t0


def freeze_long_lived() -> None:
    """Leave every object alive now — the libraries, the loaded kernels, the process's set-up —
    out of the cyclic garbage collector's passes from now on (`gc.freeze`), once per process.
    They live as long as the process anyway, and a full pass over them stops a control loop for
    ~80 ms here (~170 000 objects), several times a run: 20 periods of a live cell, and ~3 % of
    a headless run's time. Objects made later are collected as before (and what refcounting
    frees is freed whether frozen or not). No last collection before it: measured before a
    `duet run`, it found 7 unreachable objects among 170 000 and took 0.13-0.2 s of the run's
    process, and frozen garbage is only memory."""
    global _frozen
    if _frozen:
        return
    gc.freeze()
    _frozen = True


def main() -> int:
    print(
        "compiling the control kernels (once per version of the code, ~1–2 min; cached after) …",
        flush=True,
    )
    print(f"ready in {compile_hot_path():.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
