"""A base calibration for the workbench: the routine on its own thread, seen through views.

`CalibrationRunner.start(...)` builds a `CalibrationRoutine` — its own simulated cell with the
sphere on the part arm, apart from the live session's — and runs it on a worker thread
(`routine_runner.RoutineRunner`: paced to `speed` × real time so the operator can watch the
touches). Its `CalibrationView` holds the cell's body poses, the contact points of the planned
touches and fitted sphere centres so far (world frame; the coarse search's probes are told in the
message), and at the end the result's summary.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from server.session.calibration import (
    CalibrationResult,
    CalibrationRoutine,
    PoseEvent,
    ResultEvent,
    TouchEvent,
)
from server.session.routine_runner import VIEW_HZ, RoutineRunner, frozen
from server.session.views import CalibrationView
from task_library.calibration import CalibrationSpec, validate_calibration
from task_library.overrides import apply_to_data

__all__ = ["VIEW_HZ", "CalibrationRunner", "calibration_spec"]


def calibration_spec(settings: list[str], poses: int | None, touches_per_pose: int | None):
    """The spec `duet calibrate --set ...` would run, cut to the first `poses` sphere poses and
    `touches_per_pose` touches (a shorter calibration; the same routine)."""
    data = apply_to_data(CalibrationSpec().model_dump(mode="json"), settings)
    if poses is not None:
        data["poses_deg"] = data["poses_deg"][: int(poses)]
    if touches_per_pose is not None:
        data.setdefault("touches", {})["per_pose"] = int(touches_per_pose)
    return validate_calibration(data, source="calibration settings")


class CalibrationRunner(RoutineRunner[CalibrationResult, CalibrationView]):
    what = "calibration"
    kept = "the previous calibration is kept"

    def __init__(self, speed: float = 1.0) -> None:
        self._contacts: list[np.ndarray] = []
        self._centres: list[np.ndarray] = []
        super().__init__(speed)

    def start(
        self, settings: list[str], poses: int | None = None, touches_per_pose: int | None = None
    ) -> None:
        """Validate the settings (a bad one raises PresetError here) and start the routine."""
        spec = calibration_spec(settings, poses, touches_per_pose)
        self._launch(
            lambda on_tick: CalibrationRoutine(spec, on_tick=on_tick),
            f"pose 1/{len(spec.poses_deg)}: approaching the sphere",
        )

    def _clear(self) -> None:
        self._contacts, self._centres = [], []

    def _on_event(self, routine: CalibrationRoutine, ev: Any) -> str | None:
        T_w_tb = routine.prior_layout.tool_arm_base.matrix()
        n = len(routine.spec.poses_deg)
        if isinstance(ev, TouchEvent) and ev.search:
            hit = "hit" if ev.contact else "missed"
            return f"pose {ev.pose_index + 1}/{n}: coarse search, probe {ev.touch_index + 1} {hit}"
        if isinstance(ev, TouchEvent) and ev.ball_centre_tool_base_m is not None:
            # the contact is where the stylus ball meets the sphere: one tip radius on
            contact = ev.ball_centre_tool_base_m + routine.tool.tip_radius_m * np.asarray(
                ev.direction_tool_base
            )
            self._contacts.append(T_w_tb[:3, :3] @ contact + T_w_tb[:3, 3])
            return f"pose {ev.pose_index + 1}/{n}: touch {ev.touch_index + 1} made contact"
        if isinstance(ev, PoseEvent):
            self._centres.append(T_w_tb[:3, :3] @ ev.centre_tool_base_m + T_w_tb[:3, 3])
            return f"pose {ev.pose_index + 1}/{n}: sphere centre fitted"
        if isinstance(ev, ResultEvent):
            self._solved(ev.result)
        return None

    def _make_view(
        self, seq: int, state: Any, message: str, summary: dict[str, Any] | None
    ) -> CalibrationView:
        names, poses = self.body_view()
        routine = self._routine
        return CalibrationView(
            seq=seq,
            state=state,
            message=message,
            geometry_version=self._version,
            body_names=names,
            body_poses=poses,
            contacts_world_m=frozen(self._contacts).reshape(-1, 3),
            centres_world_m=frozen(self._centres).reshape(-1, 3),
            poses_done=len(self._centres),
            poses_total=len(routine.spec.poses_deg) if routine else 0,
            summary=summary,
        )
