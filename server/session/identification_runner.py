"""A payload identification for the workbench: `duet identify`'s routine on its own thread.

`IdentificationRunner.start(preset, base_dir, settings)` builds an `IdentificationRoutine` on a
cell of its own built from the preset's `cell` settings (plus `settings`, `key=value` as
`duet identify --set` takes them) and runs it on a worker thread (`routine_runner`). Its
`IdentificationView` holds the cell's body poses, the static poses measured so far with their
raw F/T readings and, at the end, the fit's summary. Accepted, the result is stored for the
cell and tool, and the next run of that cell uses it (`setup.controller_payload`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from server.session.identification import (
    IdentificationResult,
    IdentificationResultEvent,
    IdentificationRoutine,
    StaticPoseEvent,
)
from server.session.routine_runner import RoutineRunner, frozen
from server.session.views import IdentificationView
from task_library.overrides import apply_overrides
from task_library.schema import Preset


class IdentificationRunner(RoutineRunner[IdentificationResult, IdentificationView]):
    what = "identification"
    kept = "the previous identification is kept"

    def __init__(self, speed: float = 1.0) -> None:
        self._poses: list[tuple[float, float, float]] = []
        self._wrenches: list[np.ndarray] = []
        super().__init__(speed)

    def start(self, preset: Preset, base_dir: Path | None, settings: list[str] = ()) -> None:
        """Validate the settings (a bad one raises PresetError here) and start the routine."""
        if settings:
            preset = apply_overrides(preset, list(settings))
        self._launch(
            lambda on_tick: IdentificationRoutine(preset, base_dir=base_dir, on_tick=on_tick),
            "pose 1: moving the tool arm's wrist",
        )

    def _clear(self) -> None:
        self._poses, self._wrenches = [], []

    def _on_event(self, routine: IdentificationRoutine, ev: Any) -> str | None:
        n = len(routine.poses_deg)
        if isinstance(ev, StaticPoseEvent):
            self._poses.append(ev.pose_deg)
            self._wrenches.append(ev.wrench_sensor)
            nxt = f"; moving to pose {ev.pose_index + 2}" if ev.pose_index + 1 < n else ""
            return f"pose {ev.pose_index + 1}/{n} measured{nxt}"
        if isinstance(ev, IdentificationResultEvent):
            self._solved(ev.result)
        return None

    def _make_view(
        self, seq: int, state: Any, message: str, summary: dict[str, Any] | None
    ) -> IdentificationView:
        names, poses = self.body_view()
        routine = self._routine
        return IdentificationView(
            seq=seq,
            state=state,
            message=message,
            geometry_version=self._version,
            body_names=names,
            body_poses=poses,
            poses_deg=tuple(self._poses),
            wrenches=frozen(self._wrenches).reshape(-1, 6),
            poses_total=len(routine.poses_deg) if routine else 0,
            summary=summary,
        )
