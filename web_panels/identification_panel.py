"""Identification panel: fit the tool's payload and the sensor's offsets, accept or reject it.

`duet identify` in the workbench: the routine runs on its own thread and its own simulated cell
(`IdentificationPort`), built from the loaded preset's cell plus the settings typed here. While
it runs or waits for a decision the 3-D view shows its cell (`routine_cell`): the tool arm takes
its static poses in free air, each listed with its raw F/T reading as it is measured. The result
shows mass, centre of mass and sensor offsets with their 1σ, the residuals per pose and, as the
calibration panel shows the error against the simulated truth, the plant's payload beside it.
Accepted, it is stored for the cell and tool; the next run of that cell compensates it (the line
"the live cell's controller" shows what the loaded run uses, and where it came from).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from server.session.views import IdentificationView, Snapshot
from web_panels.guard import Guard
from web_panels.routine_cell import STATE_COLOR, RoutineCellView, pause_live, settings_list
from web_panels.session_port import IdentificationPort, SessionPort


def _vec(v: Any, fmt: str = "{:.3f}") -> str:
    return "(" + ", ".join(fmt.format(x) for x in v) + ")"


def progress_markdown(view: IdentificationView) -> str:
    """The static poses measured so far: wrist offsets and the raw force's magnitude."""
    if not view.poses_deg:
        return ""
    lines = ["| pose | A4, A5, A6 [°] | raw force [N] |", "|---|---|---|"]
    for k, (p, w) in enumerate(zip(view.poses_deg, view.wrenches, strict=True)):
        lines.append(f"| {k + 1} | {_vec(p, '{:.0f}')} | {_vec(w[:3], '{:.2f}')} |")
    return "\n".join(lines)


def result_markdown(s: dict[str, Any]) -> str:
    """The fit, its quality and the residual table, from `IdentificationResult.summary`."""
    off, off_s = s["sensor_offset"], s["sensor_offset_sigma"]
    lines = [
        f"**payload on cell {s['cell']}**  ",
        f"mass **{s['mass_kg']:.4f} ± {s['mass_sigma_kg']:.4f} kg** (1σ)  ",
        f"centre of mass [mm] {_vec(s['com_in_sensor_mm'], '{:.2f}')} ± "
        f"{_vec(s['com_sigma_mm'], '{:.2f}')} (sensor frame)  ",
        f"sensor offset: force [N] {_vec(off[:3])} ± {_vec(off_s[:3])}, "
        f"torque [N·m] {_vec(off[3:], '{:.4f}')} ± {_vec(off_s[3:], '{:.4f}')}  ",
        f"residual RMS **{s['residual_rms_n']:.4f} N**, {s['residual_rms_nm']:.5f} N·m · "
        f"condition {s['condition']:.1f} · "
        f"{'acceptable' if s['acceptable'] else '**too uncertain to accept**'}  ",
    ]
    if "catalogue" in s:
        c = s["catalogue"]
        lines.append(
            f"tool catalogue (without identification): {c['mass_kg']:.4f} kg, "
            f"{_vec(c['com_in_sensor_mm'], '{:.2f}')} mm  "
        )
    if s.get("truth") is not None:  # a simulated cell's (a robot has none)
        t = s["truth"]
        lines.append(
            f"error vs truth: mass **{t['mass_error_fraction']:+.2%}**, centre of mass "
            f"**{t['com_error_mm']:.2f} mm** (true {t['mass_kg']:.4f} kg, "
            f"{_vec(t['com_in_sensor_mm'], '{:.2f}')} mm)"
        )
    lines += ["", "| pose | force residual [N] | torque residual [N·m] |", "|---|---|---|"]
    for k, r in enumerate(s["residuals_per_pose"]):
        r = np.asarray(r)
        lines.append(f"| {k + 1} | {np.linalg.norm(r[:3]):.4f} | {np.linalg.norm(r[3:]):.5f} |")
    return "\n".join(lines)


def controller_markdown(snap: Snapshot) -> str:
    if not snap.payload_source:
        return ""
    return (
        f"the live cell's controller: **{snap.payload_mass_kg:.4f} kg**, centre of mass "
        f"{_vec(snap.payload_com_mm, '{:.2f}')} mm — {snap.payload_source}"
    )


class IdentificationPanel:
    def __init__(
        self,
        server: viser.ViserServer,
        guard: Guard,
        session: SessionPort,
        identification: IdentificationPort,
    ) -> None:
        self.guard, self.session, self.identification = guard, session, identification
        gui = server.gui
        with gui.add_folder("Payload identification", expand_by_default=False):
            self.settings = gui.add_text(
                "identify settings", "", hint="key=value; … as `duet identify --set` takes them"
            )
            self.run_button = gui.add_button("Run identification")
            self.status = gui.add_markdown("")
            self.progress = gui.add_markdown("")
            self.result = gui.add_markdown("")
            self.accept_button = gui.add_button("Accept payload", color="green", disabled=True)
            self.reject_button = gui.add_button("Reject payload", color="red", disabled=True)
            self.controller = gui.add_markdown("")
        self.run_button.on_click(guard.wrap(self._on_run, "identification"))
        self.accept_button.on_click(guard.wrap(self._on_accept, "accept identification"))
        self.reject_button.on_click(guard.wrap(self._on_reject, "reject identification"))
        self.cell_view = RoutineCellView(server, "/identification", identification.geometry)
        self._last_seq = -1
        self._last_state = "idle"

    # --- callbacks (viser's thread pool) -----------------------------------------------------
    def _on_run(self, event: Any) -> None:
        pause_live(self.session)
        self.identification.start(
            self.session.preset, self.session.base_dir, settings_list(self.settings.value)
        )

    def _on_accept(self, event: Any) -> None:
        self.identification.accept()

    def _on_reject(self, event: Any) -> None:
        self.identification.reject()

    def view(self) -> Any:
        return self.identification.view()

    # --- the pusher --------------------------------------------------------------------------
    def update_fast(self, view: IdentificationView) -> None:
        self.cell_view.update(view)

    def update_slow(self, view: IdentificationView) -> None:
        """Status, poses, result, buttons when the view changed; what the live run uses."""
        text = controller_markdown(self.session.snapshot())
        if text != self.controller.content:  # each assignment is a message to every browser
            self.controller.content = text
        if view.seq == self._last_seq:
            return
        self._last_seq = view.seq
        self.status.content = (
            f"**{view.state}** · {view.poses_done}/{view.poses_total} poses · {view.message}"
        )
        self.progress.content = progress_markdown(view)
        self.result.content = result_markdown(view.summary) if view.summary else ""
        pending = view.state == "pending"
        self.accept_button.disabled = not (pending and view.summary and view.summary["acceptable"])
        self.reject_button.disabled = not pending
        self.run_button.disabled = view.state == "running"
        if view.state != self._last_state and view.state in STATE_COLOR:
            self.guard.notify(
                f"Identification {view.state}", view.message, color=STATE_COLOR[view.state]
            )
        self._last_state = view.state
