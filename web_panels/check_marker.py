"""Where the check before Run fails, drawn on the part: a red ball and the check in words.

The check's dry run along the part (`server.session.dry_run`) names the first place the task
would fail (a joint limit, a singularity, a collision, …) in the workpiece frame; the marker hangs
under the workpiece's scene node, so it moves with the part when the part arm holds it. The Run
panel says the same in its problem line (`RunPanel.failure`).
"""

from __future__ import annotations

from typing import Any

import viser

from web_panels.scene_view import WORKPIECE_BODY, node

MARKER_RADIUS_M = 0.008
MARKER_COLOR = (230, 30, 30)
NODE = f"{node(WORKPIECE_BODY)}/check_failure"


class CheckMarker:
    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self.ball: Any = None
        self.label: Any = None
        self.shown: tuple[tuple[float, float, float], str] | None = None  # what is drawn

    def clear(self) -> None:
        """Before the scene is rebuilt (the workpiece node goes with its children)."""
        for h in (self.ball, self.label):
            if h is not None:
                h.remove()
        self.ball = self.label = None
        self.shown = None

    def update(self, failure: tuple[tuple[float, float, float], str] | None) -> None:
        """Draw `failure` (workpiece-frame point [m], words), or nothing (None)."""
        if failure == self.shown:
            return
        self.clear()
        if failure is None:
            return
        (x, y, z), text = failure
        scene = self.server.scene
        self.ball = scene.add_icosphere(
            NODE, radius=MARKER_RADIUS_M, color=MARKER_COLOR, position=(x, y, z)
        )
        self.label = scene.add_label(
            f"{NODE}_label", text, position=(x, y, z + 2.5 * MARKER_RADIUS_M),
            font_screen_scale=0.6,
        )  # fmt: skip
        self.shown = failure
