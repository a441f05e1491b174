"""The operator workbench: one viser server, its panels, and the pusher that animates them.

All GUI handles live on `server.gui` (shared), so every browser sees the same editor state and
an edit in one shows in the others at once — except the move panels, which each browser has of
its own (`move_views`: its own selected move). The pusher thread is the only reader of session
snapshots for display: at PUSH_HZ it moves the body frames and the task frame inside
`server.atomic()` (a frame lands in one piece; an unpaced loop would starve viser), and at
SLOW_HZ it refreshes plots, status and arm bars (each uPlot update resends its buffer).
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import viser

from scenes.workpiece import Workpiece
from task_library.storage import user_dir
from web_panels import http_gate
from web_panels.arms_panel import ArmsPanel
from web_panels.burr_overlay import BurrOverlay
from web_panels.calibration_panel import CalibrationPanel
from web_panels.check_marker import CheckMarker
from web_panels.collision_overlay import CollisionErrorOverlay
from web_panels.editor import PresetEditor
from web_panels.form import Form
from web_panels.guard import Guard
from web_panels.identification_panel import IdentificationPanel
from web_panels.jog_panel import JogPanel
from web_panels.move_views import MoveViews
from web_panels.new_task_panel import NewTaskPanel
from web_panels.overlays import Overlays
from web_panels.picking import pose_matrix
from web_panels.plots_panel import PlotsPanel
from web_panels.presets_panel import PresetsPanel
from web_panels.redundancy_panel import RedundancyPanel
from web_panels.robustness_panel import RobustnessPanel, SweepPort
from web_panels.run_panel import RunPanel
from web_panels.scene_view import WORKPIECE_BODY, SceneView
from web_panels.session_port import CalibrationPort, IdentificationPort, SessionPort
from web_panels.teach_panel import TeachPanel
from web_panels.workpiece_source import resolve

log = logging.getLogger("duet.web")

PUSH_HZ = 30.0  # ≤ the snapshot rate; viser delivers at most ~57 scene batches/s
SLOW_HZ = 5.0
# Initial view: from the front, aimed between the part and the arms so both arms are in view.
CAMERA_LOOK_OFFSET = np.array([0.0, 0.45, 0.25])
CAMERA_OFFSET = np.array([-0.4, -3.2, 1.5])


def fit_direction(snap: Any, T_w_wp: np.ndarray) -> np.ndarray:
    """From where Fit part looks (unit vector, part → camera): from the front; on a part with a
    burr map, from above the side its burred edge faces (its mean outward normal, raised 60°: the
    bars stand out from the edge across the view), so they read from the fitted view."""
    front = CAMERA_OFFSET / np.linalg.norm(CAMERA_OFFSET)
    burr = getattr(snap, "burr", None)
    if burr is None or not len(burr.normals):
        return front
    R = pose_matrix(T_w_wp)[:3, :3]
    n = R @ np.mean(burr.normals[burr.initial_m > 0.0], axis=0)
    n[2] = 0.0
    if np.linalg.norm(n) < 0.3:  # an edge all round the part: no one side faces the burr
        return front
    n /= np.linalg.norm(n)
    d = np.cos(np.radians(60.0)) * n + np.array([0.0, 0.0, np.sin(np.radians(60.0))])
    return d / np.linalg.norm(d)


class Workbench:
    def __init__(
        self,
        session: SessionPort,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        user_folder: Path | None = None,
        verbose: bool = False,
        calibration: CalibrationPort | None = None,
        token: str | None = None,
        sweeps: SweepPort | None = None,
        identification: IdentificationPort | None = None,
    ) -> None:
        """`user_folder`: the user preset folder, whose `uploads/` keeps uploaded meshes
        (default `task_library.storage.user_dir()`). `token`: every page and websocket request must carry it (see `http_gate`); without
        one only this server's loopback names and same-origin websockets are answered."""
        self.session = session
        http_gate.register(port, http_gate.GatePolicy.for_bind(host, token))
        self.server = viser.ViserServer(host=host, port=port, label="Duet", verbose=verbose)
        server = self.server
        server.gui.configure_theme(control_width="medium", show_share_button=False)
        self.guard = Guard(server)
        self.editor = PresetEditor(session.preset, session.base_dir)
        self.form = Form(self.editor, self.guard)
        self._workpiece: Workpiece | None = None
        self._drawn_version = -1
        # slow refreshes (panels, plots, overlays) done so far: what has been drawn since a
        # change is known by this count, not by a time (a loaded machine refreshes later)
        self.slow_refreshes = 0
        self._drawn_preset: Any = None  # the task the 3-D view was last built for
        self._requested_cell = (session.preset.cell, session.base_dir)

        self.scene = SceneView(server)
        self.new_task = NewTaskPanel(  # first: the entry point, at the top of the panel
            server,
            self.guard,
            self.editor,
            session,
            user_folder if user_folder is not None else user_dir(),
            lambda: self.teach,
        )
        self.run = RunPanel(server, self.guard, self.editor, session, self.form)
        self.plots = PlotsPanel(server)
        self.presets = PresetsPanel(server, self.guard, self.editor, self.form, session)
        # each browser its own move (issue 28 item 6): its move panels are its own
        self.move_views = MoveViews(server, self.guard, self.editor, self.form)
        self.redundancy = RedundancyPanel(server, self.guard, self.form, session)
        self.teach = TeachPanel(
            server,
            self.guard,
            self.editor,
            session.snapshot,
            lambda: self._workpiece,
        )
        self.teach.on_axis_change = self.new_task.repropose_at_click
        self.teach.editor_of = self._editor_of
        self.jog = JogPanel(server, self.guard, self.form, session)
        self.arms = ArmsPanel(server)
        self.overlays = Overlays(server)
        self.check_marker = CheckMarker(server)  # where the check before Run fails
        self.burr = BurrOverlay(server, self.overlays.show_burr)
        self.collision = CollisionErrorOverlay(
            server,
            self.overlays.show_collision,
            self.overlays.collision_summary,
            wrap=self.guard.wrap,
        )
        self.calibration = (
            CalibrationPanel(server, self.guard, session, calibration) if calibration else None
        )
        self.identification = (
            IdentificationPanel(server, self.guard, session, identification)
            if identification
            else None
        )
        # panels whose routine runs on a cell of its own, shown instead of the live one
        self._routines: list[Any] = [
            p for p in (self.calibration, self.identification) if p is not None
        ]
        self.robustness = (
            RobustnessPanel(server, self.guard, self.editor, sweeps) if sweeps else None
        )
        self.overlays.camera.on_click(self.guard.wrap(self._on_camera, "camera"))
        self.editor.subscribe(self._follow_cell)

        self._stop = threading.Event()
        self._pusher = threading.Thread(target=self._push_loop, name="duet-web-pusher", daemon=True)
        self._pusher.start()

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    @property
    def moves(self) -> Any:
        """The newest browser's Moves panel (each browser has its own: `move_views`)."""
        return self.move_views.of().moves

    @property
    def directions(self) -> Any:
        return self.move_views.of().directions

    @property
    def move_settings(self) -> Any:
        return self.move_views.of().move_settings

    @property
    def workpiece(self) -> Workpiece | None:
        """The workpiece drawn now (true surface, used for picking), None if it could not be."""
        return self._workpiece

    def _editor_of(self, client: Any) -> Any:
        """The editor a browser's shared-panel action on "the selected move" edits: that
        browser's own view (its selected move); the shared editor for a browser without one."""
        try:
            return self.move_views.of(client.client_id).view
        except (AttributeError, KeyError, LookupError):
            return self.editor

    @property
    def drawn_version(self) -> int:
        """Geometry version of the session that the 3-D view shows."""
        return self._drawn_version

    def close(self) -> None:
        self._stop.set()
        self._pusher.join(timeout=5)
        if self.calibration is not None:
            self.calibration.calibration.close()
        if self.identification is not None:
            self.identification.identification.close()
        if self.robustness is not None:
            self.robustness.sweeps.close()
        self.server.stop()

    # --- camera ---------------------------------------------------------------------------
    def _on_camera(self, event: Any) -> None:
        """Fit: look at the part from the front, far enough that its bounding sphere fills
        about half the view; Reset: the initial view of the cell."""
        client = event.client
        snap = self.session.snapshot()
        if WORKPIECE_BODY not in snap.body_names:
            raise ValueError("no part in the cell to look at")
        T_w_wp = snap.body_poses[snap.body_names.index(WORKPIECE_BODY)]
        if event.target.value == "Fit part" and self._workpiece is not None:
            lo, hi = self._workpiece.mesh.bounds
            centre = T_w_wp[:3] + 0.5 * (lo + hi)  # the part's axes are near the world's
            radius = 0.5 * float(np.linalg.norm(hi - lo))
            direction = fit_direction(snap, T_w_wp)
            position = centre + direction * max(0.3, 4.0 * radius)
        else:
            centre = T_w_wp[:3] + CAMERA_LOOK_OFFSET
            position = centre + CAMERA_OFFSET
        with client.atomic():
            client.camera.position = tuple(position)
            client.camera.look_at = tuple(centre)  # after the position: viser moves look_at

    # --- the session follows the editor's cell while idle ----------------------------------
    def _follow_cell(self, editor: PresetEditor) -> None:
        """A new workpiece/tool/holder must show in the 3-D view before Run: reload the
        session when the cell changed and no run is in progress."""
        wanted = (editor.preset.cell, editor.base_dir)
        if wanted == self._requested_cell:
            return
        if self.session.snapshot().state in ("idle", "done"):
            self._requested_cell = wanted
            self.session.load(editor.preset, editor.base_dir)

    # --- pusher ----------------------------------------------------------------------------
    def _rebuild(self, snap: Any) -> None:
        version, geoms = self.session.geometry()
        try:
            wp: Workpiece | None = resolve(self.session.preset, self.session.base_dir)
        except Exception as e:  # draw MuJoCo's pieces instead, and say why
            log.warning("workpiece for display: %s", e)
            wp = None
        # another task: nothing of the last one stays (figures, report, plots); the same task
        # reloaded for its next run keeps its last report until that run ends. Either way the
        # scene is rebuilt: the click, the tool path and the overlays on the part go
        if self.session.preset != self._drawn_preset:
            self.run.clear()
            self.plots.clear()
        self._drawn_preset = self.session.preset
        # a task proposed at the click that turned the part in its holder: the click stays
        old, taught = self._workpiece, self.new_task.proposed_T_wp
        kept = self.teach.click_state()
        if not (
            kept is not None and taught is not None and wp is not None and old is not None
            and (wp.name, wp.params) == (old.name, old.params)
            and np.allclose(taught[:3, 3], kept[0][:3, 3])
        ):  # fmt: skip
            kept = None
        self.teach.clear()
        self.overlays.clear_workpiece()
        self.check_marker.clear()
        self.burr.clear()
        self.collision.clear()
        self.scene.rebuild(
            geoms,
            snap.body_names,
            wp,
            self.guard.wrap(self.teach.on_workpiece_click, "place task frame"),
        )
        self.overlays.rebuild(wp)
        self.collision.rebuild(wp)
        self._workpiece = wp
        if kept is not None:
            self.teach.restore(kept)
        self._drawn_version = version
        self._requested_cell = (self.session.preset.cell, self.session.base_dir)
        if WORKPIECE_BODY in snap.body_names:  # new browsers look at the part, arms in view
            look_at = (
                snap.body_poses[snap.body_names.index(WORKPIECE_BODY)][:3] + CAMERA_LOOK_OFFSET
            )
            self.server.initial_camera.look_at = tuple(look_at)
            self.server.initial_camera.position = tuple(look_at + CAMERA_OFFSET)

    def _push_loop(self) -> None:
        period, slow_period = 1.0 / PUSH_HZ, 1.0 / SLOW_HZ
        last_seq, last_slow, next_t = -1, 0.0, time.perf_counter()
        while not self._stop.is_set():
            try:
                snap = self.session.snapshot()
                if snap.geometry_version != self._drawn_version:
                    self._rebuild(snap)
                    last_seq = -1
                views = [(p, p.view()) for p in self._routines]
                in_routine = any(p.cell_view.shown(v) for p, v in views)
                with self.server.atomic():
                    self.scene.set_visible(not in_routine)  # one cell at a time in 3-D
                    self.overlays.set_visible(not in_routine)
                    for p, v in views:
                        p.update_fast(v)
                    if snap.seq != last_seq:
                        last_seq = snap.seq
                        self.scene.update(snap)
                        self.overlays.update_fast(snap)
                now = time.perf_counter()
                if now - last_slow >= slow_period:
                    last_slow = now
                    self.run.update(snap)
                    self.check_marker.update(self.run.failure)
                    self.plots.update(snap)
                    self.arms.update(snap)
                    self.overlays.update_slow(snap)
                    self.overlays.follow_contact(snap)
                    live = snap.state in ("running", "paused")
                    held = self.session.preset.cell.holder == "part_arm"
                    with self.server.atomic():
                        self.scene.set_see_through(live and held)
                    self.burr.update(snap)
                    for p, v in views:
                        p.update_slow(v)
                    if self.robustness is not None:
                        self.robustness.update()
                    self.slow_refreshes += 1
            except Exception:  # the display may glitch; it must not stop
                log.exception("pushing a frame failed")
                self._stop.wait(1.0)
            next_t = max(next_t + period, time.perf_counter())
            self._stop.wait(max(0.0, next_t - time.perf_counter()))
