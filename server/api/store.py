"""Run records in one SQLite file: status, progress, outcome, metrics, error, timestamps.

Only the API server process writes here (workers report over pipes), so one connection behind a
lock is enough; WAL lets readers and the writer overlap and survives a killed process. Every state
change is a conditional UPDATE from a non-terminal status, so a late message from a worker can
never resurrect a run that was cancelled or already failed.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

Status = Literal["queued", "running", "done", "failed", "cancelled"]
ACTIVE: tuple[Status, ...] = ("queued", "running")
TERMINAL: tuple[Status, ...] = ("done", "failed", "cancelled")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    seq         INTEGER PRIMARY KEY AUTOINCREMENT,
    id          TEXT NOT NULL UNIQUE,
    preset      TEXT NOT NULL,
    source      TEXT NOT NULL,
    overrides   TEXT NOT NULL,
    spec        TEXT NOT NULL,
    base_dir    TEXT,
    status      TEXT NOT NULL,
    progress    REAL NOT NULL DEFAULT 0,
    outcome     TEXT,
    metrics     TEXT,
    error       TEXT,
    created_at  REAL NOT NULL,
    started_at  REAL,
    finished_at REAL
);
CREATE INDEX IF NOT EXISTS runs_status ON runs(status);
"""


@dataclass(frozen=True)
class RunRecord:
    id: str
    preset: str
    source: Literal["preset", "spec"]
    overrides: list[str]
    spec: dict[str, Any]
    base_dir: str | None
    status: Status
    progress: float
    outcome: str | None
    metrics: dict[str, Any] | None
    error: str | None
    created_at: float
    started_at: float | None
    finished_at: float | None


class RunStore:
    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        # check_same_thread=False: request handlers run on a thread pool; the lock serialises.
        self._db = sqlite3.connect(self.path, check_same_thread=False, timeout=10.0)
        self._db.row_factory = sqlite3.Row
        self._lock = threading.Lock()
        with self._lock, self._db:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")  # durable against a killed process
            self._db.executescript(_SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    # --- writes ----------------------------------------------------------------------------
    def insert(
        self,
        run_id: str,
        *,
        preset: str,
        source: str,
        overrides: list[str],
        spec: dict[str, Any],
        base_dir: str | None,
    ) -> None:
        with self._lock, self._db:
            self._db.execute(
                "INSERT INTO runs (id, preset, source, overrides, spec, base_dir, status,"
                " created_at) VALUES (?, ?, ?, ?, ?, ?, 'queued', ?)",
                (
                    run_id,
                    preset,
                    source,
                    json.dumps(overrides),
                    json.dumps(spec),
                    base_dir,
                    time.time(),
                ),
            )

    def _update(self, run_id: str, frm: tuple[str, ...], sets: dict[str, Any]) -> bool:
        cols = ", ".join(f"{k} = ?" for k in sets)
        marks = ", ".join("?" for _ in frm)
        with self._lock, self._db:
            cur = self._db.execute(
                f"UPDATE runs SET {cols} WHERE id = ? AND status IN ({marks})",
                (*sets.values(), run_id, *frm),
            )
        return cur.rowcount == 1

    def mark_running(self, run_id: str) -> bool:
        return self._update(run_id, ("queued",), {"status": "running", "started_at": time.time()})

    def set_progress(self, run_id: str, progress: float) -> bool:
        return self._update(run_id, ("running",), {"progress": min(1.0, max(0.0, progress))})

    def mark_done(self, run_id: str, metrics: dict[str, Any]) -> bool:
        sets = {
            "status": "done",
            "progress": 1.0,
            "outcome": metrics.get("outcome"),
            "metrics": json.dumps(metrics),
            "finished_at": time.time(),
        }
        return self._update(run_id, ("running",), sets)

    def mark_failed(self, run_id: str, error: str) -> bool:
        sets = {"status": "failed", "error": error, "finished_at": time.time()}
        return self._update(run_id, ACTIVE, sets)

    def mark_cancelled(self, run_id: str) -> bool:
        sets = {"status": "cancelled", "error": "cancelled by request", "finished_at": time.time()}
        return self._update(run_id, ACTIVE, sets)

    def fail_all_active(self, reason: str) -> list[str]:
        """Runs left queued/running by a previous server (or this one shutting down) → failed."""
        with self._lock, self._db:
            ids = [
                r["id"]
                for r in self._db.execute(
                    "SELECT id FROM runs WHERE status IN ('queued', 'running')"
                )
            ]
            self._db.execute(
                "UPDATE runs SET status = 'failed', error = ?, finished_at = ?"
                " WHERE status IN ('queued', 'running')",
                (reason, time.time()),
            )
        return ids

    def delete(self, ids: list[str]) -> None:
        with self._lock, self._db:
            self._db.executemany("DELETE FROM runs WHERE id = ?", [(i,) for i in ids])

    # --- reads -----------------------------------------------------------------------------
    def ids(self, status: Status | None = None) -> set[str]:
        where, args = ("WHERE status = ?", (status,)) if status else ("", ())
        with self._lock:
            return {r[0] for r in self._db.execute(f"SELECT id FROM runs {where}", args)}

    def expired(self, *, keep: int, max_age_s: float | None) -> list[str]:
        """Finished runs past the retention rule: all but the newest `keep`, and any that finished
        more than `max_age_s` ago."""
        with self._lock:
            rows = self._db.execute(
                "SELECT id, finished_at FROM runs WHERE status IN ('done', 'failed', 'cancelled')"
                " ORDER BY seq DESC"
            ).fetchall()
        cutoff = time.time() - max_age_s if max_age_s is not None else None
        return [
            r["id"]
            for i, r in enumerate(rows)
            if i >= keep or (cutoff is not None and (r["finished_at"] or 0.0) < cutoff)
        ]

    def get(self, run_id: str) -> RunRecord | None:
        with self._lock:
            row = self._db.execute("SELECT * FROM runs WHERE id = ?", (run_id,)).fetchone()
        return None if row is None else _record(row)

    def page(
        self, offset: int, limit: int, *, status: Status | None = None
    ) -> tuple[int, list[RunRecord]]:
        """Newest first; `status` None: all runs."""
        where, args = ("WHERE status = ?", (status,)) if status else ("", ())
        with self._lock:
            total = self._db.execute(f"SELECT COUNT(*) FROM runs {where}", args).fetchone()[0]
            rows = self._db.execute(
                f"SELECT * FROM runs {where} ORDER BY seq DESC LIMIT ? OFFSET ?",
                (*args, limit, offset),
            ).fetchall()
        return total, [_record(r) for r in rows]


def _record(row: sqlite3.Row) -> RunRecord:
    return RunRecord(
        id=row["id"],
        preset=row["preset"],
        source=row["source"],
        overrides=json.loads(row["overrides"]),
        spec=json.loads(row["spec"]),
        base_dir=row["base_dir"],
        status=row["status"],
        progress=row["progress"],
        outcome=row["outcome"],
        metrics=None if row["metrics"] is None else json.loads(row["metrics"]),
        error=row["error"],
        created_at=row["created_at"],
        started_at=row["started_at"],
        finished_at=row["finished_at"],
    )
