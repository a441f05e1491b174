"""A cell routine for the workbench: run on its own thread, seen through immutable views.

`RoutineRunner` is what the base calibration's and the payload identification's runners share:
`_launch(routine)` runs the routine's `events()` on a worker thread (the single writer of the
routine's own cell); the routine's tick callback paces it to `speed` × real time (the one pacing
rule, `pacing.Pacer`, as the live session) and publishes, at most VIEW_HZ, a view with the
cell's body poses. A result event leaves the result pending for the operator: `accept()` stores
it for its cell, `reject()` keeps what was stored before. Viser callbacks only call `start`,
`accept`, `reject` and read `view()`; none of them waits for the routine.

A subclass says what a view holds (`_make_view`), what an event adds to it (`_on_event`) and
clears its progress in `_clear`.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any, Generic, Protocol, TypeVar

import numpy as np

from server.cell.geometry import GeomInfo
from server.session.pacing import Pacer
from task_library.storage import PresetError

log = logging.getLogger("duet.routine")

VIEW_HZ = 30.0  # body poses for the 3-D view; the routine itself ticks every control period


class PendingResult(Protocol):
    status: str

    def accept(self) -> Any: ...

    def reject(self) -> None: ...

    def summary(self) -> dict[str, Any]: ...


R = TypeVar("R", bound=PendingResult)
V = TypeVar("V")


def frozen(a: Any) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


class RoutineRunner(Generic[R, V]):
    what = "routine"  # for messages: "calibration", "identification"
    kept = "the previous result is kept"

    def __init__(self, speed: float = 1.0) -> None:
        self.pacer = Pacer(speed)
        self._lock = threading.Lock()  # start/accept/reject come from viser's thread pool
        self._thread: threading.Thread | None = None
        self._routine: Any = None
        self._result: R | None = None
        self._geometry: list[GeomInfo] = []
        self._version = 0
        self._seq = 0
        self._last_view = 0.0
        self._summary: dict[str, Any] | None = None
        self._view: V = self._make_view(0, "idle", "", None)

    # --- public, thread-safe -----------------------------------------------------------------
    def view(self) -> V:
        return self._view

    def geometry(self) -> tuple[int, list[GeomInfo]]:
        return self._version, self._geometry

    def accept(self) -> str:
        """Store the pending result for its cell (later runs use it); returns the cell key."""
        with self._lock:
            result = self._pending()
            result.accept()  # refuses a result that is not acceptable
            key = str(result.summary()["cell"])
            self._publish("accepted", f"accepted: saved for cell {key}", result)
            return key

    def reject(self) -> None:
        with self._lock:
            result = self._pending()
            result.reject()
            self._publish("rejected", f"rejected: {self.kept}", result)

    def close(self, timeout_s: float = 5.0) -> None:
        if self._thread is not None:
            self.pacer.speed = float("inf")  # finish without pacing
            self._thread.join(timeout=timeout_s)

    # --- for subclasses ------------------------------------------------------------------------
    def _launch(self, make_routine: Any, message: str) -> None:
        """Build the routine (`make_routine(on_tick)`) and run it on the worker thread."""
        with self._lock:
            if self._thread is not None and self._thread.is_alive():
                raise PresetError(f"a {self.what} is already running")
            routine = make_routine(self._on_tick)
            self._routine, self._result, self._summary = routine, None, None
            self._clear()
            self._geometry = routine.cell.geometry()
            self._version += 1
            self.pacer.restart()
            self._last_view = 0.0
            self._publish("running", message)
            self._thread = threading.Thread(
                target=self._run, args=(routine,), name=f"duet-{self.what}", daemon=True
            )
            self._thread.start()

    def _clear(self) -> None:
        """Forget the previous routine's progress (under the lock, before the first view)."""

    def _on_event(self, routine: Any, event: Any) -> str | None:
        """Record an event; the progress message to publish, or None."""
        raise NotImplementedError

    def _make_view(self, seq: int, state: str, message: str, summary: dict[str, Any] | None) -> V:
        raise NotImplementedError

    def _solved(self, result: R) -> None:
        with self._lock:
            self._result = result
            self._publish("pending", "solved: accept or reject", result)

    def body_view(self) -> tuple[tuple[str, ...], np.ndarray]:
        """(body names, poses) of the routine's cell for the 3-D view."""
        routine = self._routine
        if routine is None:
            return (), np.zeros((0, 7))
        return tuple(routine.cell.body_names()), frozen(routine.cell.body_poses())

    # --- the worker thread ---------------------------------------------------------------------
    def _pending(self) -> R:
        if self._result is None or self._result.status != "pending":
            raise PresetError(f"no {self.what} result waiting for a decision")
        return self._result

    def _run(self, routine: Any) -> None:
        try:
            for ev in routine.events():
                message = self._on_event(routine, ev)
                if message is not None:
                    self._publish("running", message)
        except Exception as e:  # a collision, a missed touch, a bad fit, a bug: say so
            log.warning("%s failed: %s", self.what, e, exc_info=not isinstance(e, ValueError))
            self._publish("failed", f"{type(e).__name__}: {e}")

    def _on_tick(self) -> None:
        """After each step of the routine's cell (worker thread): publish a view, pace."""
        routine = self._routine
        if routine is None:
            return
        now = time.perf_counter()
        if now - self._last_view >= 1.0 / VIEW_HZ:
            self._last_view = now
            self._publish(self._state, self._message)
        sim = routine.cell.read().time_s
        while self.pacer.wait(sim):  # the routine steps again when this returns
            pass

    @property
    def _state(self) -> str:
        return self._view.state  # type: ignore[attr-defined]

    @property
    def _message(self) -> str:
        return self._view.message  # type: ignore[attr-defined]

    def _publish(self, state: str, message: str, result: R | None = None) -> None:
        self._seq += 1
        if result is not None:
            self._summary = result.summary()
        summary = None if state == "running" else self._summary
        self._view = self._make_view(self._seq, state, message, summary)
