"""Robustness panel: a small sweep of the loaded task, and its outcome map when it is done.

The sweep runs beside the live session (`SweepPort`, `server.sweep.port` over Dask worker
processes); this panel only starts it and draws its view: progress and outcome counts while it
runs, then the outcome map (each variant at its two first swept values, coloured by outcome)
and where the table and `sweep.html` are.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import viser

from task_library.schema import Preset
from web_panels.guard import Guard
from web_panels.routine_cell import settings_list

if TYPE_CHECKING:
    from server.sweep.service import SweepView
    from web_panels.editor import PresetEditor

DEFAULT_VARY = "cell.friction=0.05,0.3; cell.compliance_n_mm=3,8"
STATE_COLOR = {"done": "green", "failed": "red"}


class SweepPort(Protocol):
    """Sweeps beside the live session: `start` returns an id at once (or raises a PresetError
    naming the bad field); `view(id)` is an immutable `SweepView`; `outcome_map(id)` an image."""

    def start(
        self,
        preset: Preset,
        base_dir: Path | None,
        *,
        vary: list[str],
        settings: list[str],
        samples: int | None,
        seed: int,
    ) -> str: ...

    def view(self, sweep_id: str) -> SweepView | None: ...

    def outcome_map(self, sweep_id: str) -> np.ndarray | None: ...

    def close(self) -> None: ...


class RobustnessPanel:
    def __init__(
        self, server: viser.ViserServer, guard: Guard, editor: PresetEditor, sweeps: SweepPort
    ) -> None:
        self.guard, self.editor, self.sweeps = guard, editor, sweeps
        gui = server.gui
        with gui.add_folder("Robustness", expand_by_default=False):
            self.gui_vary = gui.add_text(
                "vary", DEFAULT_VARY, hint="KEY=SPEC; … as `duet sweep --vary` takes them"
            )
            self.gui_settings = gui.add_text(
                "sweep settings", "", hint="key=value; … applied to every variant (--set)"
            )
            self.gui_samples = gui.add_number("random samples", 0, min=0, max=64, step=1,
                                              hint="0 = the grid of the listed values")  # fmt: skip
            self.gui_run = gui.add_button("Run sweep")
            self.gui_status = gui.add_markdown("")
            self.gui_map = gui.add_image(np.full((8, 8, 3), 255, np.uint8), label="outcome map",
                                         format="png", visible=False)  # fmt: skip
            self.gui_result = gui.add_markdown("")
        self.gui_run.on_click(guard.wrap(self._on_run, "robustness sweep"))
        self.sweep_id: str | None = None
        self._shown: tuple[str, int] | None = None

    def _on_run(self, event: Any) -> None:
        samples = int(self.gui_samples.value)
        self.sweep_id = self.sweeps.start(
            self.editor.preset,
            self.editor.base_dir,
            vary=settings_list(self.gui_vary.value),
            settings=settings_list(self.gui_settings.value),
            samples=samples or None,
            seed=0,
        )
        self.gui_run.disabled = True
        self.gui_map.visible = False
        self.gui_result.content = ""
        self.gui_status.content = "**queued**"

    def update(self) -> None:
        """Called by the pusher at its slow rate: redraw only when the view changed."""
        if self.sweep_id is None:
            return
        view = self.sweeps.view(self.sweep_id)
        if view is None or self._shown == (view.status, view.finished):
            return
        self._shown = (view.status, view.finished)
        counts = ", ".join(f"{k} {v}" for k, v in sorted(view.outcomes.items()))
        self.gui_status.content = (
            f"**{view.status}** · {view.finished}/{view.total} variants"
            + (f" · {counts}" if counts else "")
            + (f" · {view.error}" if view.error else "")
        )
        if view.status in ("done", "failed"):
            self.gui_run.disabled = False
            self.guard.notify(f"Sweep {view.status}", self.gui_status.content,
                              color=STATE_COLOR[view.status])  # fmt: skip
        if view.status == "done":
            img = self.sweeps.outcome_map(self.sweep_id)
            if img is not None:
                self.gui_map.image = img
                self.gui_map.visible = True
            self.gui_result.content = f"table `{view.table}`  \nreport `{view.report}`"
