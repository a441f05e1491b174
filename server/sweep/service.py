"""Sweeps in the background, one at a time, for the API and the workbench.

`SweepService` owns a queue, one thread and — opened at the first sweep, kept until `close()` —
one Dask client (a loopback `LocalCluster`, or a scheduler by address). `submit` returns an id at
once; `view(id)` is an immutable snapshot (progress, outcome counts, rows so far, where the
table and report are once done). Each sweep writes to `root/ID/` exactly what `duet sweep`
writes: results.jsonl, results.csv, sweep.html.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import secrets
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from scenes.errors import DuetError
from server.sweep.objective import Objective
from server.sweep.plan import SweepPlan

log = logging.getLogger("duet.sweep")

State = Literal["queued", "running", "done", "failed"]
KEPT = 200  # finished sweeps remembered for GET (their files stay on disk either way)


class SweepQueueFullError(DuetError, RuntimeError):
    """No room for another sweep now; try again later."""


@dataclass(frozen=True)
class SweepView:
    id: str
    preset: str
    status: State
    finished: int
    total: int
    outcomes: dict[str, int] = field(default_factory=dict)
    rows: tuple[dict[str, Any], ...] = ()
    error: str | None = None
    out_dir: Path | None = None
    map_keys: tuple[str, ...] = ()

    @property
    def progress(self) -> float:
        return self.finished / self.total if self.total else 0.0

    @property
    def table(self) -> Path | None:
        return self.out_dir / "results.csv" if self.status == "done" and self.out_dir else None

    @property
    def report(self) -> Path | None:
        return self.out_dir / "sweep.html" if self.status == "done" and self.out_dir else None


@dataclass
class _Job:
    plan: SweepPlan
    objective: Objective
    view: SweepView


class SweepService:
    def __init__(
        self,
        root: Path,
        *,
        workers: int | None = None,
        address: str | None = None,
        queue_size: int = 4,
        write_runs: bool = False,
        memory_mb: int | None = None,
    ) -> None:
        self.root = Path(root)
        self.memory_mb = memory_mb
        self.workers, self.address, self.write_runs = workers, address, write_runs
        self.queue_size = queue_size
        self._jobs: dict[str, _Job] = {}
        self._lock = threading.Lock()
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._client_cm: Any = None
        self._client: Any = None
        self._thread: threading.Thread | None = None
        self._closed = False

    # --- the caller's side -----------------------------------------------------------------
    def submit(self, plan: SweepPlan, objective: Objective) -> str:
        with self._lock:
            if self._closed:
                raise SweepQueueFullError("the sweep service is shutting down")
            waiting = sum(j.view.status in ("queued", "running") for j in self._jobs.values())
            if waiting >= self.queue_size:
                raise SweepQueueFullError(f"the sweep queue is full ({waiting} queued or running)")
            finished = [k for k, j in self._jobs.items() if j.view.status in ("done", "failed")]
            for k in finished[: max(0, len(finished) - KEPT + 1)]:  # oldest first (dict order)
                del self._jobs[k]
            sweep_id = secrets.token_hex(8)
            keys = tuple(a.key for a in plan.axes[:2])
            view = SweepView(sweep_id, plan.preset.name, "queued", 0, len(plan.variants),
                             out_dir=self.root / sweep_id, map_keys=keys)  # fmt: skip
            self._jobs[sweep_id] = _Job(plan, objective, view)
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, name="duet-sweeps", daemon=True)
                self._thread.start()
        self._queue.put(sweep_id)
        return sweep_id

    def view(self, sweep_id: str) -> SweepView | None:
        with self._lock:
            job = self._jobs.get(sweep_id)
            return job.view if job else None

    def plan(self, sweep_id: str) -> SweepPlan | None:
        with self._lock:
            job = self._jobs.get(sweep_id)
            return job.plan if job else None

    def outcome_map(self, sweep_id: str) -> Any:
        """The outcome map of the rows so far as an (H, W, 3) uint8 image, None without rows."""
        from server.sweep.report import outcome_map_rgb

        with self._lock:
            job = self._jobs.get(sweep_id)
        if job is None or not job.view.rows:
            return None
        return outcome_map_rgb(job.plan, list(job.view.rows), job.objective)

    def close(self) -> None:
        with self._lock:
            self._closed = True
        self._queue.put(None)
        # Closing the client first cancels a running sweep's tasks; its thread then ends.
        if self._client_cm is not None:
            with contextlib.suppress(Exception):
                self._client_cm.__exit__(None, None, None)
            self._client_cm = self._client = None
        if self._thread is not None:
            self._thread.join(timeout=30)

    # --- the worker thread -----------------------------------------------------------------
    def _set(self, sweep_id: str, **changes: Any) -> None:
        with self._lock:
            job = self._jobs[sweep_id]
            job.view = replace(job.view, **changes)

    def _client_now(self) -> Any:
        if self._client is None:
            from server.sweep.cluster import open_client

            self._client_cm = open_client(
                address=self.address, workers=self.workers, memory_mb=self.memory_mb
            )
            self._client = self._client_cm.__enter__()
        return self._client

    def _work(self) -> None:
        while True:
            sweep_id = self._queue.get()
            if sweep_id is None:
                return
            with self._lock:
                job = self._jobs[sweep_id]
                closed = self._closed
            if closed:
                self._set(sweep_id, status="failed", error="the sweep service shut down")
                continue
            try:
                self._run(sweep_id, job)
            except Exception as e:  # a failed sweep is a status, never a dead service
                if self._closed:  # cancelled by close(): expected, no traceback
                    log.warning("sweep %s stopped: the service shut down", sweep_id)
                else:
                    log.exception("sweep %s failed", sweep_id)
                self._set(sweep_id, status="failed", error=f"{type(e).__name__}: {e}")

    def _run(self, sweep_id: str, job: _Job) -> None:
        from server.sweep.execute import run_sweep
        from server.sweep.report import write_sweep_report
        from server.sweep.table import write_csv

        self._set(sweep_id, status="running")
        out = self.root / sweep_id
        rows: list[dict[str, Any]] = []
        counts: dict[str, int] = {}

        def on_row(row: dict[str, Any], finished: int, total: int) -> None:
            rows.append(row)
            o = str(row.get("outcome"))
            counts[o] = counts.get(o, 0) + 1
            self._set(sweep_id, finished=finished, outcomes=dict(counts), rows=tuple(rows))

        ordered, _ = run_sweep(self._client_now(), job.plan, out, on_row=on_row,
                               write_runs=self.write_runs)  # fmt: skip
        write_csv(job.plan, ordered, out / "results.csv")
        write_sweep_report(job.plan, ordered, out, objective=job.objective)
        self._set(sweep_id, status="done", rows=tuple(ordered))
