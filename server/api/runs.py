"""The run queue: a bounded list of pending runs and a pool of worker processes.

Each worker has its own pipe, not one shared multiprocessing.Queue: cancelling a run terminates
the process running it, and a process killed while writing would corrupt a shared queue for
everyone. One monitor thread owns the workers' lifecycle (reads their messages, reaps and
replaces dead ones); request handlers only enqueue, dispatch and signal, under one lock.

The server process is the only writer of the run store; workers just report.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

from scenes.errors import DuetError
from server.api.options import DEFAULT_RUN_WALL_CLOCK_S, DEFAULT_WORKER_MEMORY_MB
from server.api.store import RunStore
from server.api.worker import Job, json_safe, worker_main

SHUTDOWN_REASON = "the API server shut down while the run was queued or running"
# A worker that dies before it is ready (broken install, no memory) is replaced after a growing
# pause instead of at once, and after a few such deaths in a row the waiting runs fail: no spin.
MAX_START_FAILURES = 3
# Per run: a worker that exceeds either limit is ended and the run is `failed` with the reason.
# The schema bounds a run to 900 s of simulated time, which takes ~1.5 min of wall time here; the
# memory cap is address space (imports and thread stacks included), far above a bounded run's use.


class QueueFullError(DuetError, RuntimeError):
    """No room for another run now (429); try again after Retry-After."""


class ShuttingDownError(QueueFullError):
    """The server is stopping (503): a client should retry, possibly elsewhere."""


def default_workers() -> int:
    """Cores this process may use, minus one for the server itself; at least one."""
    return max(1, len(os.sched_getaffinity(0)) - 1)


@dataclass
class _Worker:
    proc: BaseProcess
    conn: Connection
    ready: bool = False  # imports done and not being terminated
    was_ready: bool = False
    run_id: str | None = None
    started_at: float = 0.0  # monotonic time the current run was dispatched


class RunManager:
    def __init__(
        self,
        store: RunStore,
        runs_dir: Path,
        *,
        workers: int,
        queue_size: int,
        run_wall_clock_s: float = DEFAULT_RUN_WALL_CLOCK_S,
        worker_memory_mb: int | None = DEFAULT_WORKER_MEMORY_MB,
    ) -> None:
        if workers < 1 or queue_size < 1:
            raise ValueError("workers and queue_size must be at least 1")
        self.run_wall_clock_s = run_wall_clock_s
        self.worker_memory_mb = worker_memory_mb
        self.store = store
        self.runs_dir = Path(runs_dir)
        self.n_workers = workers
        self.queue_size = queue_size
        self._ctx = mp.get_context("spawn")
        self._lock = threading.Lock()
        self._pending: deque[Job] = deque()
        self._workers: list[_Worker] = []
        self._live: dict[str, dict[str, Any]] = {}
        self._respawn_at: list[float] = []  # monotonic times at which to start a replacement
        self._start_failures = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # --- lifecycle -------------------------------------------------------------------------
    def _start_locked(self) -> None:
        """Workers start with the first run, so a server that only serves presets and results
        (and the tests of validation) never pays for spawning MuJoCo processes."""
        if self._thread is not None or self._stop.is_set():
            return
        # Spawned by the monitor thread, never here (a request's pool thread): a worker's
        # parent-death signal fires when the *thread* that started it ends, and the pool's idle
        # threads end after a few seconds — it killed healthy workers mid-run (exit −9).
        self._respawn_at = [time.monotonic()] * self.n_workers
        self._thread = threading.Thread(target=self._monitor, name="duet-api-runs", daemon=True)
        self._thread.start()

    def _spawn(self) -> _Worker:
        """Only on the monitor thread (see `_start_locked`)."""
        parent, child = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(
            target=worker_main,
            args=(child, os.getpid(), self.worker_memory_mb),
            name="duet-api-worker",
            daemon=True,
        )
        proc.start()
        child.close()  # the child has its copy; ours would keep EOF from ever arriving
        return _Worker(proc, parent)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        with self._lock:
            self._pending.clear()
            workers, self._workers = self._workers, []
        for w in workers:
            w.proc.terminate()
        for w in workers:
            w.proc.join(timeout=5.0)
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join(timeout=5.0)
            w.conn.close()
        self.store.fail_all_active(SHUTDOWN_REASON)

    # --- requests --------------------------------------------------------------------------
    def submit(
        self,
        run_id: str,
        *,
        preset: str,
        source: str,
        spec: dict[str, Any],
        overrides: list[str],
        base_dir: str | None,
    ) -> None:
        with self._lock:
            if self._stop.is_set():
                raise ShuttingDownError("the server is shutting down")
            if len(self._pending) >= self.queue_size:
                raise QueueFullError(f"the run queue is full ({self.queue_size} waiting)")
            self.store.insert(
                run_id,
                preset=preset,
                source=source,
                overrides=overrides,
                spec=spec,
                base_dir=base_dir,
            )
            out_dir = str(self.runs_dir / run_id)
            self._pending.append(Job(run_id, spec, overrides, base_dir, out_dir))
            self._start_locked()
            self._dispatch_locked()

    def cancel(self, run_id: str) -> bool:
        """Cancel a queued or running run; False if it is not active (any more)."""
        with self._lock:
            for job in self._pending:
                if job.run_id == run_id:
                    self._pending.remove(job)
                    return self.store.mark_cancelled(run_id)
            for w in self._workers:
                if w.run_id == run_id:
                    ok = self.store.mark_cancelled(run_id)
                    # the monitor reaps and replaces it; until then nothing is sent to it
                    w.run_id, w.ready = None, False
                    self._live.pop(run_id, None)
                    w.proc.terminate()
                    return ok
        return False

    def live(self, run_id: str) -> dict[str, Any] | None:
        with self._lock:
            return self._live.get(run_id)

    def stats(self) -> dict[str, int]:
        with self._lock:
            busy = sum(w.run_id is not None for w in self._workers)
            return {"workers": self.n_workers, "busy": busy, "queued": len(self._pending)}

    # --- internals (caller holds the lock) -------------------------------------------------
    def _dispatch_locked(self) -> None:
        for w in self._workers:
            if not self._pending:
                return
            if not w.ready or w.run_id is not None:
                continue
            job = self._pending[0]
            try:
                w.conn.send(job)
            except OSError:  # died since it said ready: the monitor will replace it
                w.ready = False
                continue
            self._pending.popleft()
            w.run_id, w.started_at = job.run_id, time.monotonic()
            self.store.mark_running(job.run_id)
            self._live[job.run_id] = {}

    def _handle_locked(self, w: _Worker, msg: tuple) -> None:
        kind = msg[0]
        if kind == "ready":
            w.ready = w.was_ready = True
            self._start_failures = 0
        elif kind == "progress":
            _, run_id, fraction, summary = msg
            if run_id == w.run_id:
                self.store.set_progress(run_id, fraction)
                self._live[run_id] = {"progress": fraction, **json_safe(summary)}
        elif kind in ("done", "failed"):
            run_id = msg[1]
            if kind == "done":
                self.store.mark_done(run_id, msg[2])
            else:
                self.store.mark_failed(run_id, msg[2])
            self._live.pop(run_id, None)
            if run_id == w.run_id:
                w.run_id = None
        self._dispatch_locked()

    def _reap_locked(self, w: _Worker) -> None:
        self._workers.remove(w)
        w.proc.join(timeout=5.0)
        if w.run_id is not None:
            code = w.proc.exitcode
            why = f"the worker process died (exit code {code})"
            if code in (-6, -9, -11) and self.worker_memory_mb:  # abort / kill / segfault
                why += (
                    f"; a run that needs more than the worker's {self.worker_memory_mb} MB dies so"
                )
            self.store.mark_failed(w.run_id, why)
            self._live.pop(w.run_id, None)
        w.conn.close()
        delay = 0.0
        if not w.was_ready:
            self._start_failures += 1
            delay = min(30.0, 0.5 * 2**self._start_failures)
            if self._start_failures >= MAX_START_FAILURES:
                reason = f"worker processes fail to start (last exit code {w.proc.exitcode})"
                for job in self._pending:
                    self.store.mark_failed(job.run_id, reason)
                self._pending.clear()
        self._respawn_at.append(time.monotonic() + delay)
        self._dispatch_locked()

    def _respawn_due_locked(self) -> None:
        now = time.monotonic()
        due = [t for t in self._respawn_at if t <= now]
        self._respawn_at = [t for t in self._respawn_at if t > now]
        for _ in due:
            self._workers.append(self._spawn())

    def _end_overdue_locked(self) -> None:
        now = time.monotonic()
        for w in self._workers:
            if w.run_id is not None and now - w.started_at > self.run_wall_clock_s:
                self.store.mark_failed(
                    w.run_id,
                    f"the run exceeded the wall-clock limit of {self.run_wall_clock_s:g} s "
                    "and was stopped",
                )
                self._live.pop(w.run_id, None)
                w.run_id, w.ready = None, False  # the monitor reaps and replaces it
                w.proc.kill()

    def _monitor(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                self._end_overdue_locked()
                self._respawn_due_locked()
                by_conn = {w.conn: w for w in self._workers}
                by_sentinel = {w.proc.sentinel: w for w in self._workers}
            ready = wait([*by_conn, *by_sentinel], timeout=0.2)
            for obj in ready:
                if obj in by_conn:
                    self._drain(by_conn[obj])
            for obj in ready:
                if obj in by_sentinel:
                    w = by_sentinel[obj]
                    self._drain(w)  # a last message may still sit in the pipe
                    with self._lock:
                        if w in self._workers:
                            self._reap_locked(w)

    def _drain(self, w: _Worker) -> None:
        while True:
            try:
                if w.conn.closed or not w.conn.poll(0):
                    return
                msg = w.conn.recv()
            except (EOFError, OSError):
                return
            with self._lock:
                self._handle_locked(w, msg)
