"""A real Dask cluster on loopback for tests: one scheduler and N `dask worker` processes.

Every process gets this checkout first on PYTHONPATH, so workers run the code under test.
`loopback_only(pids)` lists any socket of those processes (and their children) that is not
127.0.0.1 on both ends.
"""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]
DASK = Path(sys.executable).parent / "dask"
# Short runs: approach (~1 s), 20 mm of tracking, a 2 mm retract.
SHORT = [
    "moves.track.stop.closed_loop=false",
    "moves.track.stop.distance_mm=20",
    "moves.retract.stop.distance_mm=2",
]


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [e.get("PYTHONPATH")])])
    return e


def _wait_for(log: Path, proc: subprocess.Popen, pattern: str, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = re.search(pattern, log.read_text(errors="replace"))
        if m:
            return m.group(1)
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    raise RuntimeError(f"no {pattern!r} within {timeout_s} s:\n{log.read_text()[-3000:]}")


@contextlib.contextmanager
def loopback_cluster(
    log_dir: Path, n_workers: int = 2
) -> Iterator[tuple[str, list[subprocess.Popen]]]:
    """(scheduler address, [scheduler, worker, …]) — all bound to 127.0.0.1, no dashboard.
    Each process logs to log_dir/NAME.log."""
    procs: list[subprocess.Popen] = []
    logs: list[Path] = []

    def start(name: str, cmd: list[str]) -> subprocess.Popen:
        log = log_dir / f"{name}.log"
        logs.append(log)
        with log.open("w") as f:
            p = subprocess.Popen(cmd, env=env(), stderr=f, stdout=f)
        procs.append(p)
        return p

    try:
        sched = start("scheduler", [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                    "--no-dashboard", "--dashboard-address", "127.0.0.1:0"])  # fmt: skip
        address = _wait_for(logs[0], sched, r"Scheduler at:\s+(tcp://127\.0\.0\.1:\d+)", 60)
        for i in range(n_workers):
            start(f"worker-{i}", [str(DASK), "worker", address, "--host", "127.0.0.1",
                                  "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                                  "--dashboard-address", "127.0.0.1:0",
                                  "--name", f"cli-worker-{i}"])  # fmt: skip
        for log, w in zip(logs[1:], procs[1:], strict=True):
            _wait_for(log, w, r"(Starting established connection)", 90)
        yield address, procs
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:  # a graceful Dask shutdown is not what is tested
                p.kill()
                p.wait()


def non_loopback_sockets(pids: list[int]) -> list[str]:
    bad = []
    procs = []
    for pid in pids:
        with contextlib.suppress(psutil.NoSuchProcess):
            p = psutil.Process(pid)
            procs += [p, *p.children(recursive=True)]
    for p in procs:
        with contextlib.suppress(psutil.NoSuchProcess, psutil.AccessDenied):
            for c in p.net_connections(kind="inet"):
                ends = [c.laddr, *([c.raddr] if c.raddr else [])]
                if any(e.ip not in ("127.0.0.1", "::1") for e in ends):
                    bad.append(f"pid {p.pid}: {c.laddr} → {c.raddr} ({c.status})")
    return bad
