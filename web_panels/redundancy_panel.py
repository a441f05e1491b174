"""Redundancy: how the two arms share the relative motion.

A weight is a cost (the heavier arm moves less), so for the damped weighted pseudo-inverse the
tool arm's share of the motion is about w_part / (w_tool + w_part). The slider shows that share
and writes both weights keeping their sum, so a preset's scale is kept; moving it during a run
also sends `SetWeights` to the loop at once.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from task_library.schema import ObjectivesSpec, Preset
from web_panels.form import Form
from web_panels.guard import Guard
from web_panels.number_field import NumberField
from web_panels.session_port import SessionPort

OBJECTIVES = tuple(ObjectivesSpec.model_fields)  # one source of truth: the schema
SHARE_MIN, SHARE_MAX = 0.02, 0.98


def tool_share(p: Preset) -> float:
    r = p.redundancy
    return round(r.part_arm_weight / (r.tool_arm_weight + r.part_arm_weight), 4)


def weights_for_share(share: float, total: float) -> tuple[float, float]:
    s = min(max(float(share), SHARE_MIN), SHARE_MAX)
    return round((1.0 - s) * total, 6), round(s * total, 6)


NEAR_LIMIT = 0.05  # margin (fraction of the joint's range) under which a shift is warned about


def limit_warning(margins: np.ndarray, share: float, last_share: float) -> str | None:
    """A warning when the slider gives more of the motion to an arm with a joint this close to
    a limit (margins: (12,) tool arm A1–A6, part arm A1–A6)."""
    if share == last_share:
        return None
    k, arm = (0, "tool arm") if share > last_share else (6, "part arm")
    m = np.asarray(margins[k : k + 6], float)
    j = int(np.argmin(m))
    if m[j] >= NEAR_LIMIT:
        return None
    return (
        f"the {arm}'s A{j + 1} is {100 * m[j]:.1f} % of its range from a limit: giving the {arm} "
        "more of the motion drives it further (a joint_limit stop ends the run)"
    )


class RedundancyPanel:
    def __init__(
        self, server: viser.ViserServer, guard: Guard, form: Form, session: SessionPort
    ) -> None:
        self.session, self.editor = session, form.editor
        self._last_gain = dict.fromkeys(OBJECTIVES, 1.0)  # restored when an objective is re-enabled
        self._last_share = tool_share(form.editor.preset)
        gui = server.gui
        with gui.add_folder("Redundancy", expand_by_default=False):
            form.bind_preset(
                gui.add_dropdown("mode", ("single", "relative", "feedforward")),
                ("redundancy", "mode"),
            )
            self.share = gui.add_slider(
                "tool-arm share", SHARE_MIN, SHARE_MAX, 0.01, 0.5, hint="0 = part arm does all"
            )
            form.bind(self.share, lambda p, _i: tool_share(p), None, "motion share")
            self.share.on_update(guard.wrap(self._on_share, "motion share"))
            form.bind_preset(
                NumberField(gui, guard, "min manipulability (0 = off)", 0.0),
                ("redundancy", "min_manipulability"),
            )
            for name in OBJECTIVES:
                self._objective(gui, form, name)

    def _on_share(self, _event: Any) -> None:
        """One callback for the edit and the live command: viser may run separate callbacks of
        one widget concurrently, so their order could not be relied on."""

        def change(d: dict[str, Any]) -> None:
            r = d["redundancy"]
            total = r["tool_arm_weight"] + r["part_arm_weight"]
            r["tool_arm_weight"], r["part_arm_weight"] = weights_for_share(self.share.value, total)

        with self.editor.lock:
            try:
                r = self.editor.edit(change).redundancy
            except Exception:
                self.editor.refresh()
                raise
        snap = self.session.snapshot()
        if snap.state in ("running", "paused"):
            self.session.set_weights(r.tool_arm_weight, r.part_arm_weight)
            warning = limit_warning(snap.joint_margins, self.share.value, self._last_share)
            if warning:
                self.guard.notify("Motion share", warning, client=_event.client, color="yellow")
        self._last_share = self.share.value

    def _objective(self, gui: Any, form: Form, name: str) -> None:
        on = gui.add_checkbox(f"{name} objective", False)
        gain = NumberField(gui, form.guard, f"{name} gain", 0.0)

        def write_on(d: dict[str, Any], _i: int, v: bool) -> None:
            obj = d["redundancy"]["objectives"]
            if v and obj[name] == 0.0:
                obj[name] = self._last_gain[name]
            elif not v and obj[name] > 0.0:
                self._last_gain[name] = obj[name]
                obj[name] = 0.0

        form.bind(on, lambda p, _i: getattr(p.redundancy.objectives, name) > 0, write_on, name)
        form.bind_preset(gain, ("redundancy", "objectives", name))
