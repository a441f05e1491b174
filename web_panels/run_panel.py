"""Run controls and run results: Run / Pause / Stop / Reset / Step, the status line, a
notification when a run ends (with its outcome), the run's key metrics and its report.

Run and Reset first load the editor's preset into the session when it differs from the loaded
one (only while no run is in progress: a preset never changes under a running loop).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import viser

from server.session.views import Snapshot
from web_panels.editor import PresetEditor
from web_panels.form import Form
from web_panels.guard import Guard
from web_panels.number_field import NumberField
from web_panels.session_port import SessionPort

BUTTONS = ("Run", "Pause", "Stop", "Reset", "Step")
CHECK_AFTER_S = 0.5
OUTCOME_COLOR = {"completed": "green", "aborted": "yellow"}
# commands whose refusal is a refusal to move: it stays in the panel until its cause changes
REFUSED_COMMANDS = ("Run: ", "StepOnce: ", "MoveToStart: ")


def key_numbers(m: dict[str, Any]) -> list[tuple[str, str]]:
    """The few numbers of metrics.json an operator looks at first, formatted for display."""
    tr, arms = m.get("tracking", {}), m.get("arms", {})
    rows = [("outcome", str(m["outcome"])), ("sim time", f"{m['sim_time_s']:.2f} s")]
    for key, label, fmt in (
        ("coverage", "coverage", "{:.3f}"),
        ("force_error_rms_n", "force error RMS", "{:.2f} N"),
        ("force_error_max_n", "force error max", "{:.2f} N"),
        ("orientation_error_rms_deg", "orientation error RMS", "{:.2f}°"),
        ("speed_mean_m_s", "mean speed", "{:.1f} mm/s"),
    ):
        if tr.get(key) is not None:
            scale = 1000.0 if key.endswith("_m_s") else 1.0  # the operator reads mm/s
            rows.append((label, fmt.format(tr[key] * scale)))
    for arm in ("tool_arm", "part_arm"):
        if arm in arms:
            a = arms[arm]
            rows.append((f"{arm} min margin", f"{a['min_joint_margin']:.3f}"))
            rows.append((f"{arm} motion share", f"{a['motion_share']:.3f}"))
    return rows


def metrics_markdown(m: dict[str, Any], report: str | None) -> str:
    lines = [f"{label}: **{value}**  " for label, value in key_numbers(m)]
    moves = ", ".join(f"{mv['name']} → {mv['outcome']}" for mv in m.get("moves", []))
    if moves:
        lines.append(f"moves: {moves}  ")
    if report:
        lines.append(f"report: `{report}`")
    return "\n".join(lines)


class RunPanel:
    def __init__(
        self,
        server: viser.ViserServer,
        guard: Guard,
        editor: PresetEditor,
        session: SessionPort,
        form: Form | None = None,
    ) -> None:
        """`form`: names the fields in problems by their labels and puts each problem under
        its field (without one, problems keep their schema paths)."""
        self.guard, self.editor, self.session, self.form = guard, editor, session, form
        gui = server.gui
        with gui.add_folder("Run"):
            self.buttons = gui.add_button_group("Control", BUTTONS)
            self.buttons.on_click(guard.wrap(self._on_button, "run control"))
            # why Run was refused, next to it, until the task changes or a run starts
            self.refusal = gui.add_markdown("")
            self.step_ticks = NumberField(
                gui, guard, "step ticks", 1, lo=1, hi=10_000, integer=True
            )
            # a robot's cell only: the joint move to the task's start that Run asks for
            self.move_to_start = gui.add_button("Move to start", visible=False)
            self.move_to_start.on_click(
                guard.wrap(lambda _: self.session.move_to_start(), "move to start")
            )
            self.robot = gui.add_markdown("")
            self.status = gui.add_markdown("idle")
            self.check = gui.add_markdown("")  # the check before Run (the session's)
            self.metrics = gui.add_markdown("")
            self.report = gui.add_button("Download report", disabled=True, icon=viser.Icon.DOWNLOAD)
            self.report.on_click(guard.wrap(self._on_report, "report download"))
        self._last_state: str | None = None
        self._last_report: str | None = None
        self._last_error: str | None = None
        self.last_metrics: dict[str, Any] | None = None  # what is shown (tests compare)
        self._check_requested: Any = None
        self._edited_at: float | None = None
        self._edited_preset: Any = None
        self.refused: tuple[Any, str] | None = None  # (the task refused, why) while it stands
        self._problems_shown: tuple[str, ...] | None = None

    def _sync_preset(self) -> None:
        if (
            self.editor.preset != self.session.preset
            or self.editor.base_dir != self.session.base_dir
        ):
            self.session.load(self.editor.preset, self.editor.base_dir)

    def _on_button(self, event: Any) -> None:
        action = event.target.value
        state = self.session.snapshot().state
        idle = state in ("idle", "done")
        if action == "Run":
            if idle:
                self._sync_preset()
            self.session.run()
        elif action == "Pause":
            self.session.pause()
        elif action == "Stop":
            self.session.stop()
        elif action == "Reset":
            if self.editor.preset != self.session.preset:
                self._sync_preset()
            else:
                self.session.reset()
        elif action == "Step":
            if idle:
                self._sync_preset()
            self.session.step(int(self.step_ticks.value))

    def _on_report(self, event: Any) -> None:
        if not self._last_report:
            raise ValueError("no report yet: finish a run first")
        path = Path(self._last_report)
        # the operator asked for the file: save it at once, not behind a second click
        event.client.send_file_download(
            f"{path.parent.name}-{path.name}", path.read_bytes(), save_immediately=True
        )

    def _words(self, text: str) -> str:
        return self.form.in_words(text) if self.form is not None else text

    def _follow_refusal(self, snap: Snapshot) -> None:
        """A refusal to move stays until its cause changes: another task loaded, or a run
        starting (an edit in the editor is checked below, and Run loads it first)."""
        if snap.last_error and snap.last_error != self._last_error:
            for prefix in REFUSED_COMMANDS:
                if snap.last_error.startswith(prefix):
                    why = snap.last_error.removeprefix(prefix).removeprefix("not started — ")
                    self.refused = (self.session.preset, why)
        if self.refused is not None and (
            self.refused[0] != self.session.preset or snap.state in ("running", "paused")
        ):
            self.refused = None
        if self.refused is None:
            text = ""
        else:
            text = f"**✗ Run refused:** {self._words(self.refused[1])}"
            if self.editor.preset != self.refused[0]:
                text += " *(the task as it was loaded; the edits since are checked below)*"
        if self.refusal.content != text:
            self.refusal.content = text

    def clear(self) -> None:
        """A new task was loaded: the last run's figures and report are not this task's."""
        self._last_report, self.last_metrics = None, None
        self.metrics.content = ""
        self.report.disabled = True

    def _request_check(self) -> None:
        """Check the editor's preset once it has stood for CHECK_AFTER_S unloaded (a load or a
        proposal loads it at once and is checked then; the check's IK shares the CPU and the
        interpreter with the loop, so it is not run for nothing)."""
        preset = self.editor.preset
        if preset == self.session.preset or preset == self._check_requested:
            self._edited_at = None
            return
        now = time.monotonic()
        if self._edited_at is None or self._edited_preset != preset:
            self._edited_at, self._edited_preset = now, preset
        elif now - self._edited_at >= CHECK_AFTER_S:
            self._check_requested = preset
            self.session.check(preset, self.editor.base_dir)

    def _show_check(self, snap: Snapshot) -> None:
        preset = self.editor.preset
        if preset == self.session.preset:
            found: tuple[str, ...] | None = snap.problems
        elif snap.checked is not None and snap.checked[0] == preset:
            found = snap.checked[1]
        else:
            found = None
        if found is not None and found != self._problems_shown and self.form is not None:
            self._problems_shown = found
            self.form.show_problems(found)  # each under its field too
        if found is None:
            text = "checking the edited task…"
        elif found:
            text = "**Before Run, change:**\n" + "\n".join(f"- {self._words(p)}" for p in found)
        elif self.refused is not None and self.refused[0] == preset:
            # never ✓ while Run refuses this very task: the refusal above says why
            text = "**✗ not ready:** Run refused this task (the reason above)"
        else:
            text = "✓ checked: start reachable, clear of the part, forces within limits"
        if text != self.check.content:
            self.check.content = text

    def _show_robot(self, snap: Snapshot) -> None:
        """A robot's cell: its link and the Move to start button (hidden on the simulator)."""
        if not snap.robot:
            if self.move_to_start.visible:
                self.move_to_start.visible = False
                self.robot.content = ""
            return
        self.move_to_start.visible = True
        disabled = snap.state not in ("idle", "done") or snap.robot_moving
        if self.move_to_start.disabled != disabled:
            self.move_to_start.disabled = disabled
        link = (
            "**link:** " + "; ".join(snap.robot_problems)
            if snap.robot_problems
            else "link ✓ (joint states and wrench fresh)"
        )
        text = f"robot **{snap.robot}** · {link}" + (
            " · moving to the start…" if snap.robot_moving else ""
        )
        if self.robot.content != text:
            self.robot.content = text

    def update(self, snap: Snapshot) -> None:
        """Status line every call; a notification and the metrics when a run ends."""
        n = len(self.session.preset.moves)
        self.status.content = (
            f"**{snap.state}** · move {snap.move_index + 1}/{n} `{snap.move_name}` · "
            f"t = {snap.sim_time_s:.1f} s · RTF {snap.realtime_factor:.2f}"
            + (f" · outcome **{snap.outcome}**" if snap.outcome and snap.state == "done" else "")
            + (" · writing results…" if snap.writing_results else "")
            + (
                " · *edits apply at the next Run* (the motion share applies now)"
                if snap.state in ("running", "paused") and self.editor.preset != self.session.preset
                else ""
            )
        )
        self._show_robot(snap)
        self._follow_refusal(snap)
        self._request_check()
        self._show_check(snap)
        if snap.last_error and snap.last_error != self._last_error:
            self.guard.notify("Session", snap.last_error, color="red", seconds=15.0)
        self._last_error = snap.last_error
        if (
            snap.state == "done"
            and snap.metrics is not None
            and snap.report_path != self._last_report
        ):
            self._last_report = snap.report_path
            self.last_metrics = snap.metrics
            self.metrics.content = metrics_markdown(snap.metrics, snap.report_path)
            self.report.disabled = snap.report_path is None
            outcome = str(snap.metrics.get("outcome"))
            self.guard.notify(
                f"Run {outcome}",
                f"{snap.preset_name}: {outcome} — {snap.metrics.get('reason', '')}",
                color=OUTCOME_COLOR.get(outcome, "red"),
                seconds=30.0,  # the outcome stays in the Run panel; the toast need not
            )
        elif snap.state != "done" and self._last_state == "done":
            self.metrics.content = ""
        self._last_state = snap.state
