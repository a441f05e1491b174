"""Per-move settings of the selected move: tracking, stop conditions, gains and limits.

Optional stop thresholds show 0 for "not set" (every one of them must be > 0 when set).
"""

from __future__ import annotations

from typing import Any

import viser

from task_library.schema import ROTATIONS, Preset
from web_panels.form import Form, none_as_zero, zero_as_none
from web_panels.number_field import NumberField

# (path in the move, label)
GAINS = (
    (("gains", "force_gain_per_s"), "force gain k_f [1/s]"),
    (("gains", "compliance_n_mm"), "compliance model [N/mm]"),
    (("gains", "torque_gain_per_s"), "torque gain [1/s]"),
    (("gains", "rotational_compliance_nm_deg"), "rot. compliance [N·m/°]"),
    (("limits", "max_force_n"), "max force [N]"),
    (("limits", "max_speed_mm_s"), "max speed [mm/s]"),
    (("limits", "max_angular_speed_deg_s"), "max ang. speed [°/s]"),
    (("limits", "joint_margin_stop"), "joint margin stop [frac]"),
)
STOPS = (
    ("force_above_n", "force above [N]"),
    ("force_below_n", "force below [N]"),
    ("distance_mm", "distance [mm]"),
    ("angle_deg", "angle [°]"),
    ("time_s", "time [s]"),
)


def _axis_on(p: Preset, i: int, axis: str) -> bool:
    return axis in p.moves[i].tracking.axes


class MoveSettingsPanel:
    def __init__(
        self,
        server: viser.ViserServer | viser.ClientHandle,
        form: Form,
        order: float | None = None,
    ) -> None:
        gui = server.gui
        at = (lambda k: None) if order is None else (lambda k: order + 0.01 * k)
        p = form.editor.preset

        def num(label: str, value: float) -> NumberField:
            return NumberField(gui, form.guard, label, value)

        with gui.add_folder("Tracking", order=at(0)):
            form.bind_move(
                gui.add_dropdown("tracking", ("off", "velocity", "force", "both")),
                ("tracking", "mode"),
            )
            form.bind_move(num("gain [1/s]", 5.0), ("tracking", "gain_per_s"))
            form.bind_move(num("chord [mm]", 1.5), ("tracking", "chord_mm"))
            form.bind_move(
                gui.add_checkbox("curvature feed-forward", True), ("tracking", "feedforward")
            )
            for axis in ROTATIONS:
                self._tracking_axis(gui, form, axis)
        with gui.add_folder("Stop conditions", expand_by_default=False, order=at(1)):
            form.bind_move(gui.add_dropdown("combine", ("any", "all")), ("stop", "combine"))
            for key, label in STOPS:
                form.bind_move(
                    num(f"{label} (0 = off)", 0.0),
                    ("stop", key),
                    to_widget=none_as_zero,
                    from_widget=zero_as_none,
                )
            form.bind_move(gui.add_checkbox("closed loop", False), ("stop", "closed_loop"))
            form.bind_move(gui.add_checkbox("contact lost", False), ("stop", "contact_lost"))
            form.bind_move(num("max duration [s]", 60.0), ("max_duration_s",))
            form.bind_move(gui.add_checkbox("require contact", False), ("require_contact",))
            form.bind_move(
                num("contact threshold [N]", 2.0),
                ("contact_threshold_n",),
            )
        with gui.add_folder("Gains & limits", expand_by_default=False, order=at(2)):
            for path, label in GAINS:
                value = float(p.moves[0].model_dump()[path[0]][path[1]])
                form.bind_move(num(label, value), path)

    @staticmethod
    def _tracking_axis(gui: Any, form: Form, axis: str) -> None:
        def write(d: dict[str, Any], i: int, on: bool) -> None:
            axes = [a for a in d["moves"][i]["tracking"]["axes"] if a != axis]
            d["moves"][i]["tracking"]["axes"] = sorted(axes + [axis] if on else axes)

        form.bind(
            gui.add_checkbox(f"track about {axis}", axis == "rz"),
            lambda p, i: _axis_on(p, i, axis),
            write,
            f"tracking axis {axis}",
        )
