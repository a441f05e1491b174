"""A base calibration for the workbench: the routine on its own thread, seen through views.

`CalibrationRunner.start(...)` builds a `CalibrationRoutine` — its own simulated cell with the
sphere on the part arm, apart from the live session's — and runs it on a worker thread, the
single writer of that cell. The routine's tick callback paces it to `speed` × real time (so the
operator can watch the touches) and publishes, at most VIEW_HZ, an immutable `CalibrationView`:
the cell's body poses, the contact points and fitted sphere centres so far (world frame), and
at the end the result's summary. Viser callbacks only call `start`, `accept`, `reject` and read
`view()`; none of them waits for the routine.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np

from server.cell.geometry import GeomInfo
from server.session.calibration import (
    CalibrationResult,
    CalibrationRoutine,
    PoseEvent,
    ResultEvent,
    TouchEvent,
)
from server.session.pacing import Pacer
from server.session.views import CalibrationState as State
from server.session.views import CalibrationView
from task_library.calibration import CalibrationSpec, validate_calibration
from task_library.overrides import apply_to_data
from task_library.storage import PresetError

log = logging.getLogger("duet.calibration")

VIEW_HZ = 30.0  # body poses for the 3-D view; the routine itself ticks every control period


def calibration_spec(settings: list[str], poses: int | None, touches_per_pose: int | None):
    """The spec `duet calibrate --set ...` would run, cut to the first `poses` sphere poses and
    `touches_per_pose` touches (a shorter calibration; the same routine)."""
    data = apply_to_data(CalibrationSpec().model_dump(mode="json"), settings)
    if poses is not None:
        data["poses_deg"] = data["poses_deg"][: int(poses)]
    if touches_per_pose is not None:
        data.setdefault("touches", {})["per_pose"] = int(touches_per_pose)
    return validate_calibration(data, source="calibration settings")


def _frozen(a: Any) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


class CalibrationRunner:
    def __init__(self, speed: float = 1.0) -> None:
        self.pacer = Pacer(speed)
        self._lock = threading.Lock()  # start/accept/reject come from viser's thread pool
        self._thread: threading.Thread | None = None
        self._routine: CalibrationRoutine | None = None
        self._result: CalibrationResult | None = None
        self._geometry: list[GeomInfo] = []
        self._version = 0
        self._seq = 0
        self._contacts: list[np.ndarray] = []
        self._centres: list[np.ndarray] = []
        self._view = CalibrationView(0, "idle", "", 0)

    # --- public, thread-safe -----------------------------------------------------------------
    def view(self) -> CalibrationView:
        return self._view

    def geometry(self) -> tuple[int, list[GeomInfo]]:
        return self._version, self._geometry

    def start(
        self, settings: list[str], poses: int | None = None, touches_per_pose: int | None = None
    ) -> None:
        """Validate the settings (a bad one raises PresetError here) and start the routine."""
        spec = calibration_spec(settings, poses, touches_per_pose)
        with self._lock:
            if self._thread is not None and self._thread.is_alive():
                raise PresetError("a calibration is already running")
            routine = CalibrationRoutine(spec, on_tick=self._on_tick)
            self._routine, self._result = routine, None
            self._contacts, self._centres = [], []
            self._geometry = routine.cell.geometry()
            self._version += 1
            self.pacer.restart()
            self._last_view = 0.0
            self._publish("running", f"pose 1/{len(spec.poses_deg)}: approaching the sphere")
            self._thread = threading.Thread(
                target=self._run, args=(routine,), name="duet-calibration", daemon=True
            )
            self._thread.start()

    def accept(self) -> str:
        """Save the pending result for its cell (later runs use it); returns the cell key."""
        with self._lock:
            result = self._pending()
            result.accept()  # refuses a result whose residuals are too large
            self._publish("accepted", f"accepted: saved for cell {result.cell_key}", result)
            return result.cell_key

    def reject(self) -> None:
        with self._lock:
            result = self._pending()
            result.reject()
            self._publish("rejected", "rejected: the previous calibration is kept", result)

    def close(self, timeout_s: float = 5.0) -> None:
        if self._thread is not None:
            self.pacer.speed = float("inf")  # finish without pacing
            self._thread.join(timeout=timeout_s)

    # --- the worker thread -------------------------------------------------------------------
    def _pending(self) -> CalibrationResult:
        if self._result is None or self._result.status != "pending":
            raise PresetError("no calibration result waiting for a decision")
        return self._result

    def _run(self, routine: CalibrationRoutine) -> None:
        T_w_tb = routine.prior_layout.tool_arm_base.matrix()
        to_world = lambda p: T_w_tb[:3, :3] @ p + T_w_tb[:3, 3]  # noqa: E731
        n = len(routine.spec.poses_deg)
        try:
            for ev in routine.events():
                if isinstance(ev, TouchEvent) and ev.ball_centre_tool_base_m is not None:
                    # the contact is where the stylus ball meets the sphere: one tip radius on
                    contact = ev.ball_centre_tool_base_m + routine.tool.tip_radius_m * np.asarray(
                        ev.direction_tool_base
                    )
                    self._contacts.append(to_world(contact))
                    msg = f"pose {ev.pose_index + 1}/{n}: touch {ev.touch_index + 1} made contact"
                    self._publish("running", msg)
                elif isinstance(ev, PoseEvent):
                    self._centres.append(to_world(ev.centre_tool_base_m))
                    msg = f"pose {ev.pose_index + 1}/{n}: sphere centre fitted"
                    self._publish("running", msg)
                elif isinstance(ev, ResultEvent):
                    with self._lock:
                        self._result = ev.result
                        self._publish("pending", "solved: accept or reject", ev.result)
        except Exception as e:  # a missed touch, degenerate poses, a bug: say so, keep the store
            log.warning("calibration failed: %s", e, exc_info=not isinstance(e, ValueError))
            self._publish("failed", f"{type(e).__name__}: {e}")

    def _on_tick(self) -> None:
        """After each step of the routine's cell (worker thread): publish a view, pace."""
        routine = self._routine
        if routine is None:
            return
        now = time.perf_counter()
        if now - self._last_view >= 1.0 / VIEW_HZ:
            self._last_view = now
            self._publish(self._view.state, self._view.message)
        sim = routine.cell.read().time_s
        while self.pacer.wait(sim):  # the routine steps again when this returns
            pass

    def _publish(self, state: State, message: str, result: CalibrationResult | None = None) -> None:
        routine = self._routine
        self._seq += 1
        summary = result.summary() if result is not None else self._view.summary
        if state == "running":
            summary = None
        self._view = CalibrationView(
            seq=self._seq,
            state=state,
            message=message,
            geometry_version=self._version,
            body_names=tuple(routine.cell.body_names()) if routine else (),
            body_poses=_frozen(routine.cell.body_poses()) if routine else np.zeros((0, 7)),
            contacts_world_m=_frozen(self._contacts).reshape(-1, 3),
            centres_world_m=_frozen(self._centres).reshape(-1, 3),
            poses_done=len(self._centres),
            poses_total=len(routine.spec.poses_deg) if routine else 0,
            summary=summary,
        )
