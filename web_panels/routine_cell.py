"""The 3-D view of a cell routine's own cell (base calibration, payload identification).

While a routine runs or waits for a decision, its cell replaces the live cell in the 3-D view
(the workbench hides the live one); the live session is paused first so that both never compete
for the CPU. `RoutineCellView` draws the routine's bodies from its views; the panels that own one
call `start_paused` before they start their routine.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import viser

from server.cell.geometry import GeomInfo
from web_panels.scene_view import SceneView
from web_panels.session_port import SessionPort

SHOWN_STATES = ("running", "pending")  # the routine's cell replaces the live one in 3-D
STATE_COLOR = {"pending": "blue", "accepted": "green", "rejected": "yellow", "failed": "red"}


def settings_list(text: str) -> list[str]:
    """`key=value; key=value` (or one per line) → the list `duet calibrate --set` takes."""
    return [s.strip() for s in text.replace("\n", ";").split(";") if s.strip()]


def pause_live(session: SessionPort) -> None:
    """The live run waits while a routine runs: the routine has the CPU."""
    if session.snapshot().state == "running":
        session.pause()


class RoutineCellView:
    def __init__(
        self,
        server: viser.ViserServer,
        root: str,
        geometry: Callable[[], tuple[int, Sequence[GeomInfo]]],
    ) -> None:
        self.scene = SceneView(server, root=root, environment=False)
        self._geometry = geometry
        self._drawn_version = -1

    @staticmethod
    def shown(view: Any) -> bool:
        return view.state in SHOWN_STATES

    def update(self, view: Any) -> None:
        """The routine's bodies (inside `server.atomic()`)."""
        if view.geometry_version != self._drawn_version:
            version, geoms = self._geometry()
            self.scene.rebuild(geoms, view.body_names, None, lambda _e: None)
            self._drawn_version = version
        self.scene.set_visible(self.shown(view))
        if self.shown(view) and len(view.body_poses):
            self.scene.update(view)
