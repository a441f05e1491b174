"""What one API server owns: its data folder (locked), the run store and the run manager."""

from __future__ import annotations

import fcntl
import os
import shutil
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from scenes.errors import DuetError
from server.api.options import (
    DEFAULT_KEEP_DAYS,
    DEFAULT_KEEP_RUNS,
    DEFAULT_RUN_WALL_CLOCK_S,
    DEFAULT_WORKER_MEMORY_MB,
)
from server.api.runs import RunManager
from server.api.store import RunRecord, RunStore

INTERRUPTED = "interrupted: the API server stopped while the run was queued or running"


@dataclass(frozen=True)
class Retention:
    """Finished runs kept: the newest `keep_runs`, none older than `keep_days` (None: no age
    limit). Older records and their result folders are deleted, so listing stays fast and the
    data folder does not grow without end."""

    keep_runs: int = DEFAULT_KEEP_RUNS
    keep_days: float | None = DEFAULT_KEEP_DAYS
    prune_every_s: float = 60.0


@dataclass(frozen=True)
class WorkerLimits:
    run_wall_clock_s: float = DEFAULT_RUN_WALL_CLOCK_S
    memory_mb: int | None = DEFAULT_WORKER_MEMORY_MB


class DataDirBusyError(DuetError, RuntimeError):
    pass


class NotFound(DuetError):
    pass


class Conflict(DuetError):
    pass


class ApiContext:
    """What one app instance owns: the data folder (locked), the run store, the run manager."""

    def __init__(
        self,
        data_dir: Path,
        *,
        workers: int,
        queue_size: int,
        limits: WorkerLimits = WorkerLimits(),
        retention: Retention = Retention(),
    ) -> None:
        self.data_dir = Path(data_dir)
        self.runs_dir = self.data_dir / "runs"
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        # One server per data folder: a second one would mark the first one's runs failed.
        self._lock_fd = os.open(self.data_dir / "api.lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._lock_fd)
            raise DataDirBusyError(f"another duet API server is using {self.data_dir}") from None
        self.store = RunStore(self.data_dir / "runs.sqlite")
        # Nobody can be running these any more: their server (maybe killed) is gone.
        self.recovered = self.store.fail_all_active(INTERRUPTED)
        self.retention = retention
        self._pruned_at = 0.0
        self._prune_lock = threading.Lock()
        self.remove_orphaned_results()
        self.prune()
        self.manager = RunManager(
            self.store,
            self.runs_dir,
            workers=workers,
            queue_size=queue_size,
            run_wall_clock_s=limits.run_wall_clock_s,
            worker_memory_mb=limits.memory_mb,
        )
        self._closed = False

    def remove_orphaned_results(self) -> list[str]:
        """Result folders that no finished run owns: those of runs marked failed (a half-written
        result of a killed worker or server) and those with no record at all."""
        keep = self.store.ids("done")
        active = self.store.ids("queued") | self.store.ids("running")
        gone = [
            d.name
            for d in self.runs_dir.iterdir()
            if d.is_dir() and d.name not in keep and d.name not in active
        ]
        for name in gone:
            shutil.rmtree(self.runs_dir / name, ignore_errors=True)
        return gone

    def prune(self, *, force: bool = True) -> list[str]:
        """Apply the retention rule (at most every `prune_every_s` unless forced)."""
        now = time.monotonic()
        with self._prune_lock:
            if not force and now - self._pruned_at < self.retention.prune_every_s:
                return []
            self._pruned_at = now
            max_age = None if self.retention.keep_days is None else self.retention.keep_days * 86400
            ids = self.store.expired(keep=self.retention.keep_runs, max_age_s=max_age)
            self.store.delete(ids)
        for run_id in ids:
            shutil.rmtree(self.runs_dir / run_id, ignore_errors=True)
        return ids

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.manager.close()
        self.store.close()
        os.close(self._lock_fd)  # releases the flock

    def run_file(self, r: RunRecord, name: str) -> Path:
        if r.status != "done":
            raise Conflict(f"run {r.id} is {r.status}; {name} exists once it is done")
        path = self.runs_dir / r.id / name
        if not path.is_file():
            raise NotFound(f"run {r.id} has no {name}")
        return path

    def get_run(self, run_id: str) -> RunRecord:
        r = self.store.get(run_id)
        if r is None:
            raise NotFound(f"no run {run_id!r}")
        return r
