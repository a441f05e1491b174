"""Run controls and run results: Run / Pause / Stop / Reset / Step, the status line, a
notification when a run ends (with its outcome), the run's key metrics and its report.

Run and Reset first load the editor's preset into the session when it differs from the loaded
one (only while no run is in progress: a preset never changes under a running loop).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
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


def coverage_label(preset: Any, m: dict[str, Any] | None = None) -> str:
    """What the coverage shown is of, said for the task: the taught stretch for an open pass
    whose metrics carry it (`tracking.stretch`: a pass to an end point, a distance or the
    contour's end), the closed contour for a loop, else the whole contour (seam), which an open
    pass (e.g. one that ends on an angle) covers only a stretch of."""
    tracking = [mv for mv in getattr(preset, "moves", ()) if mv.tracking.mode != "off"]
    if m is not None and (m.get("tracking") or {}).get("stretch") is not None:
        return "coverage of the taught stretch"
    if not tracking:
        return "coverage"
    if any(mv.stop.closed_loop for mv in tracking):
        return "coverage of the closed contour"
    return "coverage of the whole contour (open pass)"


def coverage_figure(m: dict[str, Any]) -> float | None:
    """The coverage `coverage_label` names: the taught stretch's, else the seam's."""
    tr = m.get("tracking") or {}
    stretch = tr.get("stretch")
    return tr.get("coverage") if stretch is None else stretch.get("coverage")


def key_numbers(m: dict[str, Any], preset: Any = None) -> list[tuple[str, str]]:
    """The few numbers of metrics.json an operator looks at first, formatted for display."""
    tr, arms = m.get("tracking", {}), m.get("arms", {})
    rows = [("outcome", str(m["outcome"])), ("sim time", f"{m['sim_time_s']:.2f} s")]
    if (cov := coverage_figure(m)) is not None:
        rows.append((coverage_label(preset, m), f"{cov:.3f}"))
    for key, label, fmt in (
        ("force_error_rms_n", "force error RMS", "{:.2f} N"),
        ("force_error_max_n", "force error max", "{:.2f} N"),
        ("orientation_error_rms_deg", "orientation error RMS", "{:.2f}°"),
        ("orientation_error_max_deg", "orientation error max", "{:.2f}°"),
        ("speed_mean_m_s", "mean speed", "{:.1f} mm/s"),
    ):
        if tr.get(key) is not None:
            scale = 1000.0 if key.endswith("_m_s") else 1.0  # the operator reads mm/s
            rows.append((label, fmt.format(tr[key] * scale)))
    db = m.get("deburring") or {}
    for key, label, fmt in (
        ("residual_burr_passed_max_mm", "residual burr where cut, max", "{:.3f} mm"),
        ("residual_burr_passed_rms_mm", "residual burr where cut, RMS", "{:.3f} mm"),
        ("cutting_force_rms_error_n", "cutting-force error RMS", "{:.2f} N"),
        ("cutting_force_max_error_n", "cutting-force error max", "{:.2f} N"),
    ):
        if db.get(key) is not None:
            rows.append((label, fmt.format(db[key])))
    for arm in ("tool_arm", "part_arm"):
        if arm in arms:
            a = arms[arm]
            rows.append((f"{arm} min margin", f"{a['min_joint_margin']:.3f}"))
            rows.append((f"{arm} motion share", f"{a['motion_share']:.3f}"))
    return rows


def tracking_move(m: dict[str, Any], preset: Any) -> dict[str, Any] | None:
    """The run's entry in metrics.json `moves` for the task's tracking move (the first move
    that tracks; the longest one when none does): what the task is about, not its retract."""
    moves = m.get("moves") or []
    if not moves:
        return None
    tracking = [mv.name for mv in getattr(preset, "moves", ()) if mv.tracking.mode != "off"]
    for mv in moves:
        if mv["name"] in tracking:
            return mv
    return max(moves, key=lambda mv: float(mv.get("duration_s") or 0.0))


def run_summary(m: dict[str, Any], preset: Any) -> str:
    """The toast when a run ends: its outcome, the tracking move's and the task's figures."""
    outcome = str(m.get("outcome"))
    parts = [f"{m.get('preset', '')}: {outcome}"]
    mv = tracking_move(m, preset)
    if mv is not None:
        parts.append(f"{mv['name']} {mv['outcome']} ({mv.get('reason') or 'no reason given'})")
    if outcome != "completed" and m.get("reason"):
        parts.append(f"stopped: {m['reason']}")
    tr, db = m.get("tracking", {}), m.get("deburring") or {}
    figures = []
    if (cov := coverage_figure(m)) is not None:
        figures.append(f"{coverage_label(preset, m)} {cov:.3f}")
    if tr.get("force_error_rms_n") is not None:
        figures.append(f"force error RMS {tr['force_error_rms_n']:.2f} N")
    if tr.get("orientation_error_rms_deg") is not None:
        figures.append(
            f"orientation error RMS {tr['orientation_error_rms_deg']:.2f}° / max "
            f"{tr['orientation_error_max_deg']:.2f}°"
        )
    if db.get("residual_burr_passed_max_mm") is not None:
        figures.append(f"residual burr where cut ≤ {db['residual_burr_passed_max_mm']:.3f} mm")
    if db.get("cutting_force_rms_error_n") is not None:
        figures.append(f"cutting-force error RMS {db['cutting_force_rms_error_n']:.2f} N")
    return " — ".join(parts) + (". " + ", ".join(figures) if figures else "")


DRY_RUN_MARK = "the dry run of move"  # a problem line of the dry run along the part


def failure_label(line: str) -> str:
    """The scene marker's words for a dry-run problem line: what fails there (the check and
    its number), without the field and the fixes."""
    what = line.split(" on the part: ", 1)[-1]
    return "✗ " + what.split("; ", 1)[0]


class LiveFigures:
    """RMS and max of the live figures over the snapshots the panel sees during one run, and
    the burr left where the cutter has passed (from the live burr map)."""

    def __init__(self) -> None:
        self.orientation: list[float] = []
        self.cutting: list[float] = []
        self.burr_left_mm: float | None = None

    def add(self, snap: Snapshot) -> None:
        if snap.orientation_error_deg is not None:
            self.orientation.append(float(snap.orientation_error_deg))
        if snap.cutting_force_error_n is not None:
            self.cutting.append(float(snap.cutting_force_error_n))
        b = snap.burr
        if b is not None and len(b.height_m):
            cut = (b.initial_m > 0.0) & (b.height_m < b.initial_m - 1e-6)
            if cut.any():
                self.burr_left_mm = float(b.height_m[cut].max() * 1000.0)

    def markdown(self) -> str:
        def rms_max(v: list[float]) -> tuple[float, float]:
            a = np.abs(np.asarray(v))
            return float(np.sqrt(np.mean(a**2))), float(a.max())

        rows = []
        if self.orientation:
            rms, mx = rms_max(self.orientation)
            rows.append(f"orientation error RMS **{rms:.2f}°** · max **{mx:.2f}°**")
        if self.burr_left_mm is not None:
            rows.append(f"residual burr where cut, max **{self.burr_left_mm:.3f} mm**")
        if self.cutting:
            rms, mx = rms_max(self.cutting)
            rows.append(f"cutting-force error RMS **{rms:.2f} N** · max **{mx:.2f} N**")
        return ("live: " + " · ".join(rows)) if rows else ""


def metrics_markdown(m: dict[str, Any], report: str | None, preset: Any = None) -> str:
    lines = [f"{label}: **{value}**  " for label, value in key_numbers(m, preset)]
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
            # the fixes the check offers for a task its dry run along the part fails
            self.fix_choice = gui.add_dropdown("Fix", ("",), visible=False)
            self.apply_fix = gui.add_button("Apply fix", visible=False)
            self.apply_fix.on_click(guard.wrap(self._on_apply_fix, "apply fix"))
            self.fixes: tuple[tuple[str, tuple[str, ...]], ...] = ()  # what the dropdown offers
            self.live = gui.add_markdown("")  # the live figures of the run going on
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
        self._problems_shown: tuple[tuple[str, ...], int] | None = None  # (problems, move)
        # (workpiece-frame point [m], label) where the check's dry run fails (None: nowhere)
        self.failure: tuple[tuple[float, float, float], str] | None = None
        self.live_figures = LiveFigures()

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

    def _on_apply_fix(self, event: Any) -> None:
        """The chosen fix into the editor's task (its overrides, as `duet run --set` takes
        them); the edited task is then checked like any edit."""
        from task_library.overrides import apply_to_data

        fix = next((f for f in self.fixes if f[0] == self.fix_choice.value), None)
        if fix is None:
            raise ValueError("no fix is offered for this task now")
        label, overrides = fix

        def change(d: dict[str, Any]) -> None:
            new = apply_to_data(d, list(overrides))
            d.clear()
            d.update(new)

        self.editor.edit(
            change, what=f"fix: {label}", client_id=getattr(event.client, "client_id", None)
        )

    def _show_fixes(self, snap: Snapshot, found: tuple[str, ...] | None) -> None:
        preset = self.editor.preset
        offered: tuple[tuple[str, tuple[str, ...]], ...] = ()
        if found and snap.fixes is not None and snap.fixes[0] == preset:
            offered = snap.fixes[1]
        if offered != self.fixes:
            self.fixes = offered
            if offered:
                self.fix_choice.options = tuple(label for label, _ in offered)
                self.fix_choice.value = offered[0][0]
        show = bool(offered)
        for h in (self.fix_choice, self.apply_fix):
            if h.visible != show:
                h.visible = show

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

    def _show_live(self, snap: Snapshot) -> None:
        """The live figures while a run goes (kept after it ends, until the next one)."""
        if snap.state in ("running", "paused"):
            if self._last_state not in ("running", "paused"):
                self.live_figures = LiveFigures()  # a new run
            self.live_figures.add(snap)
            text = self.live_figures.markdown()
            if text != self.live.content:
                self.live.content = text

    def clear(self) -> None:
        """A new task was loaded: the last run's figures and report are not this task's."""
        self._last_report, self.last_metrics = None, None
        self.metrics.content = ""
        self.live_figures = LiveFigures()
        self.live.content = ""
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
        place = None
        if preset == self.session.preset:
            found: tuple[str, ...] | None = snap.problems
            place = snap.problem_place_wp_m
        elif snap.checked is not None and snap.checked[0] == preset:
            found = snap.checked[1]
            if snap.checked_place is not None and snap.checked_place[0] == preset:
                place = snap.checked_place[1]
        else:
            found = None
        # where the dry run along the part fails, and what (the scene's marker draws it)
        dry = [p for p in (found or ()) if DRY_RUN_MARK in p]
        self.failure = (place, failure_label(dry[0])) if place is not None and dry else None
        # each under its field too (a move's field shows the selected move's: placed again
        # when another move is selected)
        shown = (found, self.editor.selected)
        if found is not None and shown != self._problems_shown and self.form is not None:
            self._problems_shown = shown
            self.form.show_problems(found)
        if found is None:
            text = "checking the edited task…"
        elif found:
            text = "**Before Run, change:**\n" + "\n".join(f"- {self._words(p)}" for p in found)
        elif self.refused is not None and self.refused[0] == preset:
            # never ✓ while Run refuses this very task: the refusal above says why
            text = "**✗ not ready:** Run refused this task (the reason above)"
        else:
            walked = any(mv.tracking.mode != "off" for mv in preset.moves)
            text = (
                "✓ checked: start reachable and clear of the part; "
                + (
                    "a dry run along the part within reach, joint limits and singularity, clear of "
                    "the other arm and the part, on an exact enough collision model; "
                    if walked
                    else "no move tracks a contour (nothing to walk along the part); "
                )
                + "forces and gains within limits"
            )
        if text != self.check.content:
            self.check.content = text
        self._show_fixes(snap, found)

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
        self._show_live(snap)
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
            self.metrics.content = metrics_markdown(
                snap.metrics, snap.report_path, self.session.preset
            )
            self.report.disabled = snap.report_path is None
            outcome = str(snap.metrics.get("outcome"))
            self.guard.notify(
                f"Run {outcome}",
                run_summary(snap.metrics, self.session.preset),
                color=OUTCOME_COLOR.get(outcome, "red"),
                seconds=30.0,  # the outcome stays in the Run panel; the toast need not
            )
        elif snap.state != "done" and self._last_state == "done":
            self.metrics.content = ""
        self._last_state = snap.state
