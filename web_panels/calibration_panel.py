"""Calibration panel: run a base calibration, watch its touches, accept or reject the result.

The routine runs on its own thread and its own simulated cell (`CalibrationPort`); this panel
only starts it and draws its views. While a calibration runs or waits for a decision, the 3-D
view shows the calibration cell (the part arm holding the sphere) instead of the live cell
(`routine_cell`), with every contact point (red) and fitted sphere centre (green). The result shows the transform, the residual per sphere
pose, its 1σ uncertainty, the 95 % bound (flagged when it exceeds a two-arm task's tolerance,
before Accept), the estimated compliance and payload, the error against the simulated truth, and
the bound carried into each two-arm preset's task frame and force.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from server.session.views import CalibrationView
from web_panels.guard import Guard
from web_panels.routine_cell import (
    SHOWN_STATES,
    STATE_COLOR,
    RoutineCellView,
    pause_live,
    settings_list,
)
from web_panels.session_port import CalibrationPort, SessionPort

__all__ = ["SHOWN_STATES", "CalibrationPanel", "result_markdown", "settings_list"]

CONTACT_RGB, CENTRE_RGB = (230, 30, 30), (30, 180, 60)


def _vec(v: Any, fmt: str = "{:.3f}") -> str:
    return "(" + ", ".join("–" if x is None else fmt.format(x) for x in v) + ")"


def result_markdown(s: dict[str, Any]) -> str:
    """The solved transform, its quality and the residual table, from `CalibrationResult.summary`."""
    u = s["uncertainty"]
    lines = [
        "**part-arm base in the tool-arm base frame**  ",
        f"xyz [mm] {_vec(s['xyz_mm'])} · rpy [°] {_vec(s['rpy_deg'], '{:.4f}')}  ",
        f"residual RMS **{s['residual_rms_mm']:.3f} mm** (max {s['residual_max_mm']:.3f} mm) · "
        f"{'acceptable' if s['acceptable'] else '**too large to accept**'}  ",
        f"1σ: translation {_vec(u['translation_std_mm'])} mm, "
        f"rotation {_vec(u['rotation_std_deg'], '{:.4f}')}°  ",
    ]
    b = s.get("bound_95")
    if b:
        lines.append(
            f"95 % bound: **{b['translation_mm']:.2f} mm**, **{b['rotation_deg']:.3f}°** "
            "(touch scatter and the sources the fit does not estimate)  "
        )
    if s.get("beyond_tolerance"):
        lines.append(f"⚠ **flagged before Accept:** {s['beyond_tolerance']}  ")
    e = s.get("estimated") or {}
    if isinstance(e.get("compliance_n_mm"), float):
        lines.append(
            f"estimated: compliance {e['compliance_n_mm']:.3f} N/mm, payload "
            f"{e['payload_kg']:.4f} kg  "
        )
    if "translation_error_mm" in s:
        lines.append(
            f"error vs truth: **{s['translation_error_mm']:.3f} mm**, "
            f"**{s['rotation_error_deg']:.4f}°** (true xyz [mm] {_vec(s['true_xyz_mm'])})"
        )
    lines += ["", "| pose | residual [mm] | sphere fit RMS [mm] |", "|---|---|---|"]
    lines += [
        f"| {p['pose_index'] + 1} | {p['residual_mm']:.4f} | {p['sphere_fit_rms_mm']:.4f} |"
        for p in s["points"]
    ]
    effects = s.get("task_effect") or []
    if effects:
        lines += [
            "",
            "**effect on the two-arm tasks** (95 % bound at the task frame)",
            "",
            "| preset | frame [mm] | frame [°] | v [mm/s] | v·sin δθ [mm/s] | force error [N] "
            "| setpoint [N] |",
            "|---|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {x['preset']} | {x['frame_translation_mm']:.2f} | {x['frame_rotation_deg']:.3f} "
            f"| {x['speed_mm_s']:g} | {x['normal_velocity_mm_s']:.3f} | {x['force_error_n']:.3f} "
            f"| {x['force_setpoint_n']:g} |"
            for x in effects
        ]
    return "\n".join(lines)


class CalibrationPanel:
    def __init__(
        self,
        server: viser.ViserServer,
        guard: Guard,
        session: SessionPort,
        calibration: CalibrationPort,
    ) -> None:
        self.guard, self.session, self.calibration = guard, session, calibration
        gui, scene = server.gui, server.scene
        with gui.add_folder("Calibration", expand_by_default=False):
            self.settings = gui.add_text(
                "cell settings", "", hint="key=value; … as `duet calibrate --set` takes them"
            )
            self.poses = gui.add_number("sphere poses", 6, min=3, max=30, step=1)
            self.touches = gui.add_number("touches per pose", 4, min=3, max=12, step=1)
            self.run_button = gui.add_button("Run calibration")
            self.status = gui.add_markdown("")
            self.result = gui.add_markdown("")
            self.accept_button = gui.add_button("Accept", color="green", disabled=True)
            self.reject_button = gui.add_button("Reject", color="red", disabled=True)
        self.run_button.on_click(guard.wrap(self._on_run, "calibration"))
        self.accept_button.on_click(guard.wrap(self._on_accept, "accept calibration"))
        self.reject_button.on_click(guard.wrap(self._on_reject, "reject calibration"))
        self.cell_view = RoutineCellView(server, "/calibration", calibration.geometry)
        self.scene = self.cell_view.scene
        self.contacts = scene.add_point_cloud(
            "/calibration_touches/contacts", np.zeros((1, 3)), CONTACT_RGB,
            point_size=0.006, precision="float32", visible=False,
        )  # fmt: skip
        self.centres = scene.add_point_cloud(
            "/calibration_touches/centres", np.zeros((1, 3)), CENTRE_RGB,
            point_size=0.014, precision="float32", visible=False,
        )  # fmt: skip
        self._last_seq = -1
        self._last_state = "idle"
        self._n_drawn = (0, 0)

    # --- callbacks (viser's thread pool) -----------------------------------------------------
    def _on_run(self, event: Any) -> None:
        pause_live(self.session)
        self.calibration.start(
            settings_list(self.settings.value), int(self.poses.value), int(self.touches.value)
        )

    def _on_accept(self, event: Any) -> None:
        self.calibration.accept()  # the notification follows from the view's new state

    def _on_reject(self, event: Any) -> None:
        self.calibration.reject()

    def view(self) -> Any:
        return self.calibration.view()

    # --- the pusher --------------------------------------------------------------------------
    def update_fast(self, view: CalibrationView) -> None:
        """The calibration cell's bodies (inside `server.atomic()`)."""
        self.cell_view.update(view)

    def update_slow(self, view: CalibrationView) -> None:
        """Status, touches, result and buttons when the view changed."""
        if view.seq == self._last_seq:
            return
        self._last_seq = view.seq
        shown = view.state in SHOWN_STATES
        n = (len(view.contacts_world_m), len(view.centres_world_m))
        if n != self._n_drawn and n[0]:
            self.contacts.points = np.asarray(view.contacts_world_m, np.float32)
            if n[1]:
                self.centres.points = np.asarray(view.centres_world_m, np.float32)
            self._n_drawn = n
        self.contacts.visible = shown and n[0] > 0
        self.centres.visible = shown and n[1] > 0
        self.status.content = (
            f"**{view.state}** · {view.poses_done}/{view.poses_total} poses · {view.message}"
        )
        self.result.content = result_markdown(view.summary) if view.summary else ""
        pending = view.state == "pending"
        self.accept_button.disabled = not (pending and view.summary and view.summary["acceptable"])
        self.reject_button.disabled = not pending
        self.run_button.disabled = view.state == "running"
        if view.state != self._last_state and view.state in STATE_COLOR:
            self.guard.notify(
                f"Calibration {view.state}", view.message, color=STATE_COLOR[view.state]
            )
        self._last_state = view.state
