"""Jog & start: teach-pendant idioms for the start pose.

Jog the tool (the loaded tool point) in the tool frame or the world by a step, while the cell is
idle; "Set start here" writes where the tool is now as the preset's start pose; the start pose,
and the selected move's task frame, can also be typed (xyz in mm, rpy in degrees, R = Rz·Ry·Rx).
The jog itself is a command to the session's loop (the single writer of the cell).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from scenes.rotations import matrix_to_rpy_deg
from web_panels.form import Form
from web_panels.guard import Guard
from web_panels.number_field import NumberField, Vec3Field
from web_panels.session_port import SessionPort

MOVES = ("-x", "+x", "-y", "+y", "-z", "+z")
TURNS = ("-rx", "+rx", "-ry", "+ry", "-rz", "+rz")


def jog_step(label: str, step_mm: float, step_deg: float) -> tuple[tuple, tuple]:
    """A button's label → (translation [m], rotation rpy [rad])."""
    sign = -1.0 if label[0] == "-" else 1.0
    axis = "xyz".index(label[-1])
    v = [0.0, 0.0, 0.0]
    if label[1] == "r":
        v[axis] = sign * np.deg2rad(step_deg)
        return (0.0, 0.0, 0.0), tuple(v)
    v[axis] = sign * step_mm / 1000.0
    return tuple(v), (0.0, 0.0, 0.0)


class JogPanel:
    def __init__(
        self, server: viser.ViserServer, guard: Guard, form: Form, session: SessionPort
    ) -> None:
        self.guard, self.editor, self.session = guard, form.editor, session
        gui = server.gui
        with gui.add_folder("Jog & start", expand_by_default=False):
            self.frame = gui.add_dropdown("jog in", ("tool", "world"), initial_value="world")
            self.step_mm = NumberField(gui, guard, "step [mm]", 5.0, lo=0.01, hi=100.0)
            self.step_deg = NumberField(gui, guard, "step [°]", 5.0, lo=0.01, hi=45.0)
            self.moves = gui.add_button_group("move", MOVES)
            self.moves.on_click(guard.wrap(self._on_jog, "jog"))
            self.turns = gui.add_button_group("turn", TURNS)
            self.turns.on_click(guard.wrap(self._on_jog, "jog"))
            self.set_start = gui.add_button("Set start here", icon=viser.Icon.MAP_PIN)
            self.set_start.on_click(guard.wrap(self._on_set_start, "set start here"))
            start = ("start", "tool_in_workpiece")
            form.bind_preset(Vec3Field(gui, guard, "start xyz [mm]", (0, 0, 0)), (*start, "xyz_mm"))
            form.bind_preset(Vec3Field(gui, guard, "start rpy [°]", (0, 0, 0)), (*start, "rpy_deg"))

    def _on_jog(self, event: Any) -> None:
        if self.session.snapshot().state != "idle":
            raise ValueError("jog only while idle: Reset the run first")
        d, r = jog_step(event.target.value, self.step_mm.value, self.step_deg.value)
        self.session.jog(d, r, self.frame.value)

    def _on_set_start(self, event: Any) -> None:
        T = self.session.snapshot().T_workpiece_tool
        if T is None:
            raise ValueError("set the start while idle: Reset the run first")
        xyz = [round(float(v) * 1000.0, 3) for v in T[:3, 3]]
        rpy = [
            round(v, 3) for v in matrix_to_rpy_deg(tuple(tuple(map(float, r)) for r in T[:3, :3]))
        ]

        def change(d: dict[str, Any]) -> None:
            d["start"]["tool_in_workpiece"] = {"xyz_mm": xyz, "rpy_deg": rpy}

        self.editor.edit(
            change, what="set start here", client_id=getattr(event.client, "client_id", None)
        )
