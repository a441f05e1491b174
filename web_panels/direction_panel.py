"""The direction table of the selected move: per axis, velocity or force control + setpoint, and
its task frame (what it is attached to, its pose), typed.

Switching an axis' mode starts its setpoint at 0 (a velocity in mm/s silently becoming a force in
N would surprise); the number's label carries the unit of the current mode.
"""

from __future__ import annotations

from typing import Any

import viser

from task_library.schema import AXES, TRANSLATIONS, Preset
from web_panels.form import Form
from web_panels.number_field import NumberField, Vec3Field

MODES = ("velocity", "force")


def keys(axis: str) -> dict[str, tuple[str, str]]:
    """mode → (schema key, unit label)."""
    if axis in TRANSLATIONS:
        return {"velocity": ("velocity_mm_s", "mm/s"), "force": ("force_n", "N")}
    return {"velocity": ("velocity_deg_s", "deg/s"), "force": ("torque_nm", "N·m")}


def mode_of(p: Preset, i: int, axis: str) -> str:
    return "force" if getattr(p.moves[i].directions, axis).is_force else "velocity"


def value_of(p: Preset, i: int, axis: str) -> float:
    key = keys(axis)[mode_of(p, i, axis)][0]
    return float(getattr(getattr(p.moves[i].directions, axis), key))


class DirectionPanel:
    def __init__(
        self,
        server: viser.ViserServer | viser.ClientHandle,
        form: Form,
        order: float | None = None,
    ) -> None:
        gui = server.gui
        self.modes: dict[str, Any] = {}
        self.values: dict[str, Any] = {}
        with gui.add_folder("Directions (task frame)", order=order):
            for axis in AXES:
                self._row(gui, form, axis)
            # the task frame itself, typed (xyz in mm, rpy in degrees, R = Rz·Ry·Rx): in the
            # browser's own move panels, so it is the move this browser has selected
            form.bind_move(
                gui.add_dropdown("move frame on", ("tool", "workpiece")),
                ("task_frame", "attached_to"),
            )
            form.bind_move(
                Vec3Field(gui, form.guard, "move frame xyz [mm]", (0, 0, 0)),
                ("task_frame", "pose", "xyz_mm"),
            )
            form.bind_move(
                Vec3Field(gui, form.guard, "move frame rpy [°]", (0, 0, 0)),
                ("task_frame", "pose", "rpy_deg"),
            )

    def _row(self, gui: Any, form: Form, axis: str) -> None:
        ks = keys(axis)
        mode = gui.add_dropdown(f"{axis} mode", MODES, hint=f"{axis}: velocity or force control")
        value = NumberField(gui, form.guard, f"{axis} [{ks['velocity'][1]}]", 0.0)

        def write_mode(d: dict[str, Any], i: int, v: str) -> None:
            current = d["moves"][i]["directions"][axis]
            if current.get(ks[v][0]) is None:  # the mode really changes
                d["moves"][i]["directions"][axis] = {ks[v][0]: 0.0}

        def write_value(d: dict[str, Any], i: int, v: float) -> None:
            current = d["moves"][i]["directions"][axis]
            key = ks["force"][0] if current.get(ks["force"][0]) is not None else ks["velocity"][0]
            d["moves"][i]["directions"][axis] = {key: float(v)}

        def label(h: Any, p: Preset, i: int) -> None:
            h.label = f"{axis} [{ks[mode_of(p, i, axis)][1]}]"

        form.bind(mode, lambda p, i: mode_of(p, i, axis), write_mode, f"{axis} mode", per_move=True)
        form.bind(
            value,
            lambda p, i: value_of(p, i, axis),
            write_value,
            f"{axis} setpoint",
            label,
            per_move=True,
            path=f"moves.directions.{axis}",
        )
        self.modes[axis], self.values[axis] = mode, value
