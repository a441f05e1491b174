"""The worker process: runs one preset at a time through `run_preset`, the code `duet run` uses.

Started with the *spawn* context, so it shares nothing with the server but its pipe. Messages to
the server (tuples, so they pickle without this module's classes):
  ("ready",)                                     imports done, send a job
  ("progress", run_id, fraction, summary)        at most PROGRESS_HZ
  ("done", run_id, metrics) | ("failed", run_id, error)

The job carries the preset exactly as it was read (the TOML table or the request's JSON) plus the
`--set` overrides, and the worker does what `duet run` does with them (`validate`, then
`apply_overrides`), so both see bit-identical presets.
"""

from __future__ import annotations

import ctypes
import errno
import math
import os
import re
import resource
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

PROGRESS_HZ = 10.0
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


@dataclass(frozen=True)
class Job:
    run_id: str
    spec: dict[str, Any]
    overrides: list[str]
    base_dir: str | None
    out_dir: str


def _exit_with_parent(parent_pid: int) -> None:
    """A SIGKILLed server cannot stop its workers: the kernel kills them with it (PDEATHSIG), so
    no run keeps going (and writing files) behind a restarted server's back. Where prctl is not
    available, a thread notices being orphaned within 0.5 s."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(3)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(3)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def json_safe(value: Any) -> Any:
    """NaN/±inf → None: JSON responses must be strict JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def live_summary(session: Any) -> dict[str, Any]:
    """What the run is doing now: the last telemetry row, in the stream's units."""
    if session is None or session.telemetry.n == 0:
        return {}
    tel, i = session.telemetry, session.telemetry.n - 1
    try:
        move_index = min(session.state.move_index, len(session.run.moves) - 1)
        summary = {
            "sim_time_s": float(tel.cols["time_s"][i, 0]),
            "move_index": move_index,
            "move": session.run.moves[move_index].name,
            "contact": bool(tel.cols["contact_true"][i, 0] > 0.5),
            "contact_force_n": float(tel.cols["contact_force_true_n"][i, 0]),
            "tracking_angle_error_deg": math.degrees(
                float(tel.cols["tracking_angle_error_rad"][i, 0])
            ),
        }
    except (AttributeError, KeyError, IndexError, TypeError):
        # a renamed telemetry column must cost the stream its detail, never the run itself
        return {}
    return json_safe(summary)


_ABS_PATH = re.compile(r"(?<![\w.])/(?:[^\s'\"/]+/)+([^\s'\"/]*)")


def user_message(e: BaseException, memory_mb: int | None = None) -> str:
    """One line for the user: the error's kind and first line, server paths cut to file names
    (the traceback goes to the server's log, not to the client)."""
    if isinstance(e, MemoryError) or (isinstance(e, OSError) and e.errno == errno.ENOMEM):
        # ENOMEM: an allocation outside Python's (a memory map, a thread's stack) under the cap
        limit = f" of {memory_mb} MB" if memory_mb else ""
        return f"the run ran out of memory (the worker's limit{limit}); make the task smaller"
    first = (str(e).strip().splitlines() or [""])[0]
    first = _ABS_PATH.sub(lambda m: m.group(1) or "…", first)
    return f"{type(e).__name__}: {first}" if first else type(e).__name__


def _address_space_bytes() -> int:
    """This process's virtual address space now (Linux: /proc/self/statm's first field)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[0]) * resource.getpagesize()


def _limit_memory(memory_mb: int | None) -> None:
    """Cap the worker's address space at what it holds once ready (its imports and the loaded
    numba kernels: ~1 GB of mostly reserved address space, which varies with the libraries'
    versions) plus `memory_mb` for its runs: an oversize run fails with MemoryError in this
    process instead of pushing the host into swap or the OOM killer."""
    if memory_mb:
        limit = _address_space_bytes() + memory_mb * 2**20
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def _run(job: Job, conn: Connection, memory_mb: int | None = None) -> None:
    from server.session.runner import run_preset
    from task_library.overrides import apply_overrides
    from task_library.storage import PresetError, validate

    last = 0.0
    session: Any = None  # handed over by run_preset before the run starts

    def keep_session(s: Any) -> None:
        nonlocal session
        session = s

    def progress(fraction: float) -> None:
        nonlocal last
        now = time.monotonic()
        if fraction < 1.0 and now - last < 1.0 / PROGRESS_HZ:
            return
        last = now
        conn.send(("progress", job.run_id, float(fraction), live_summary(session)))

    try:
        preset = validate(job.spec)
        if job.overrides:
            preset = apply_overrides(preset, job.overrides)
        base = Path(job.base_dir) if job.base_dir else None
        metrics, _ = run_preset(
            preset, Path(job.out_dir), base_dir=base, progress=progress, on_session=keep_session
        )
    except PresetError as e:
        conn.send(("failed", job.run_id, "; ".join([str(e).splitlines()[0], *e.problems])))
    except Exception as e:  # any failure of a run is reported to the server, never raised
        print(f"run {job.run_id} failed:\n{traceback.format_exc()}", file=sys.stderr, flush=True)
        conn.send(("failed", job.run_id, user_message(e, memory_mb)))
        if isinstance(e, MemoryError) or (isinstance(e, OSError) and e.errno == errno.ENOMEM):
            # ENOMEM: an allocation outside Python's (a memory map, a thread's stack) under the cap
            os._exit(4)  # a fresh process for the next run: this one's heap may be in pieces
    else:
        conn.send(("done", job.run_id, metrics))


def worker_main(conn: Connection, parent_pid: int, memory_mb: int | None = None) -> None:
    # Ctrl-C in a terminal reaches the whole process group; the server decides when we stop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _exit_with_parent(parent_pid)
    # MuJoCo, pinocchio and matplotlib once, up front: before the memory cap, which the mapping
    # of their libraries would overrun (duet run imports matplotlib only for the report)
    import server.session.report
    import server.session.runner  # noqa: F401
    from server.session.warmup import compile_hot_path

    # the compiled kernels loaded (or compiled) before the limit: LLVM cannot load code into an
    # address space that a run has filled, and aborts the process when it tries
    compile_hot_path()
    _limit_memory(memory_mb)  # after the imports and kernels: their address space is not the run's

    conn.send(("ready",))
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        _run(job, conn, memory_mb)
