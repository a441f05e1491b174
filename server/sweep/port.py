"""The workbench's side of sweeps (`web_panels.robustness_panel.SweepPort`) over a
`SweepService`: a sweep of the preset being edited, as `duet sweep` would plan it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from server.sweep.objective import DEFAULT_METRIC, Objective
from server.sweep.plan import make_plan
from server.sweep.service import SweepService, SweepView
from server.sweep.spec import parse_axes
from task_library.schema import Preset

MAX_PANEL_VARIANTS = 64


class WorkbenchSweeps:
    def __init__(self, service: SweepService) -> None:
        self.service = service

    def start(
        self,
        preset: Preset,
        base_dir: Path | None,
        *,
        vary: list[str],
        settings: list[str],
        samples: int | None,
        seed: int,
    ) -> str:
        """Plan (every variant checked: a SweepError names the bad field) and queue it."""
        plan = make_plan(
            preset.name,
            parse_axes(vary),
            base_sets=settings,
            samples=samples,
            seed=seed,
            max_variants=MAX_PANEL_VARIANTS,
            preset=preset,
            base_dir=str(base_dir) if base_dir else None,
        )
        return self.service.submit(plan, Objective.of(DEFAULT_METRIC))

    def view(self, sweep_id: str) -> SweepView | None:
        return self.service.view(sweep_id)

    def outcome_map(self, sweep_id: str) -> Any:
        return self.service.outcome_map(sweep_id)

    def close(self) -> None:
        self.service.close()
