"""Task-level overlays in the 3-D view: task frame, measured force, tool path, seam.

The task frame shows its axes with each translational axis labelled by its control mode
(force-controlled axes in magenta with their setpoint); each force-controlled axis also has an
arrow in the direction the tool pushes on the part (the setpoint's sign along its axis: setpoints
are the force the tool exerts on the part), labelled with the setpoint — so a sign that would pull
the tool off the surface shows as an arrow pointing out of it (the check before Run flags it
too). Both the push arrows and the measured force's arrow (the force the tool exerts on the part,
labelled with its size) end at the task origin and start outside the part, so that they are not
hidden inside it. The recent tool path is coloured by force error (green 0 N → red ≥ ERR_RED_N),
and the ground-truth seam of built-in workpieces is drawn (toggle; it is never an input to the
controller). "Follow the contact" keeps each browser's camera aimed at the task origin (its
distance and direction kept) while a run is live.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from scenes.workpiece import Workpiece
from server.session.views import Snapshot
from web_panels.burr_overlay import BURR_SCALE
from web_panels.picking import wxyz
from web_panels.scene_view import WORKPIECE_BODY, node

AXIS_LEN_M = 0.06
FORCE_SCALE_M_PER_N = 0.003
TRACE_MAX_POINTS = 300  # every update resends the whole trace: keep it short
ERR_RED_N = 5.0
FORCE_COLOR = (220, 0, 200)
AXES = ("x", "y", "z")
UNITS = {True: "N", False: "mm/s"}
PUSH_LEN_M = 0.045
PUSH_COLOR = (255, 140, 0)


def push_arrows(force_mask: np.ndarray, setpoint: np.ndarray) -> list[tuple[str, np.ndarray, str]]:
    """(axis, unit push direction in task axes, label) per force-controlled translation with a
    non-zero setpoint: the direction the tool pushes on the part."""
    out = []
    for k, a in enumerate(AXES):
        f = float(setpoint[k])
        if force_mask[k] and f != 0.0:
            out.append(
                (a, np.sign(f) * np.eye(3)[k], f"pushes {abs(f):g} N ({'+' if f > 0 else '−'}{a})")
            )
    return out


FORCE_LABEL_MIN_N = 0.5  # below this there is no contact force worth a label


def force_arrow(f_task: np.ndarray) -> np.ndarray:
    """(1, 2, 3) the measured force's arrow in task axes: the force the tool exerts on the part,
    drawn ending at the task origin (the contact) and starting outside the part."""
    return np.array([[-np.asarray(f_task, float) * FORCE_SCALE_M_PER_N, np.zeros(3)]])


def error_colors(err_n: np.ndarray) -> np.ndarray:
    """(n,) force error → (n, 3) uint8, green → red."""
    t = np.clip(np.abs(err_n) / ERR_RED_N, 0.0, 1.0)[:, None]
    green, red = np.array([40, 200, 60]), np.array([230, 30, 30])
    return ((1 - t) * green + t * red).astype(np.uint8)


class Overlays:
    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        scene, gui = server.scene, server.gui
        with gui.add_folder("View", expand_by_default=False) as self.view_folder:
            self.camera = gui.add_button_group("Camera", ("Fit part", "Reset view"))
            self.show_seam = gui.add_checkbox("Seam (ground truth)", True)
            self.show_trace = gui.add_checkbox("Tool path", True)
            self.show_force = gui.add_checkbox("Force arrow", True)
            self.follow = gui.add_checkbox(
                "Follow the contact", False, hint="while a run is live, aim the camera at it"
            )
            self.show_burr = gui.add_checkbox(f"Burr map (height ×{BURR_SCALE:g})", True)
            self.show_collision = gui.add_checkbox("Collision error map", False)
            self.collision_summary = gui.add_markdown("Collision error: no part")
        self.task = scene.add_frame(
            "/overlay/task", axes_length=AXIS_LEN_M, axes_radius=0.002, origin_radius=0.004
        )
        self.force = scene.add_arrows(
            "/overlay/task/force",
            np.zeros((1, 2, 3)),
            FORCE_COLOR,
            shaft_radius=0.002,
            head_radius=0.005,
            head_length=0.01,
        )
        self.force_axes = scene.add_line_segments(
            "/overlay/task/force_axes", np.zeros((1, 2, 3)), FORCE_COLOR, thickness=0.005
        )
        self.push = scene.add_arrows(
            "/overlay/task/push",
            np.zeros((1, 2, 3)),
            PUSH_COLOR,
            shaft_radius=0.0025,
            head_radius=0.006,
            head_length=0.012,
            visible=False,
        )
        self.force_label = scene.add_label(
            "/overlay/task/force_label", "", font_screen_scale=0.5, visible=False
        )
        self.push_labels = [
            scene.add_label(f"/overlay/task/push_{a}", "", font_screen_scale=0.5, visible=False)
            for a in AXES
        ]
        self.pushes: list[tuple[str, np.ndarray, str]] = []  # what the arrows show (tests)
        self.labels = [
            scene.add_label(
                f"/overlay/task/label_{a}",
                a,
                position=tuple(AXIS_LEN_M * 1.15 * np.eye(3)[k]),
                font_screen_scale=0.5,
            )
            for k, a in enumerate(AXES)
        ]
        self.trace = scene.add_line_segments(
            "/overlay/trace", np.zeros((1, 2, 3)), (40, 200, 60), thickness=0.002
        )
        self.seam: Any = None
        self._traced = False  # the tool path shows points
        self._mode_key: tuple = ()
        self._visible = True
        self._last_fast: np.ndarray | None = None
        self.show_seam.on_update(lambda _e: self._set_visible(self.seam, self.show_seam.value))
        self.show_trace.on_update(lambda _e: self._set_visible(self.trace, self.show_trace.value))
        self.show_force.on_update(lambda _e: self._set_visible(self.force, self.show_force.value))
        self._follow_offsets: dict[int, np.ndarray] = {}  # client → camera offset from the contact

    def set_visible(self, visible: bool) -> None:
        """Show or hide the task frame (force arrow and labels with it) and the tool path."""
        if visible == self._visible:
            return
        self._visible = visible
        self.task.visible = visible
        self.trace.visible = visible and self.show_trace.value

    @staticmethod
    def _set_visible(handle: Any, visible: bool) -> None:
        if handle is not None:
            handle.visible = visible

    def clear_workpiece(self) -> None:
        """Before the scene's bodies are rebuilt: the seam hangs under the workpiece frame, and
        the last task's tool path does not belong to the next one."""
        if self.seam is not None:
            self.seam.remove()
            self.seam = None
        self.clear_trace()

    def clear_trace(self) -> None:
        self.trace.points = np.zeros((1, 2, 3))
        self.trace.colors = np.zeros((1, 2, 3), np.uint8)  # as many as the points
        self._traced = False

    def rebuild(self, workpiece: Workpiece | None) -> None:
        self.clear_workpiece()
        if workpiece is None or workpiece.seam is None:
            return
        p = workpiece.seam.points_m
        q = np.roll(p, -1, axis=0) if workpiece.seam.closed else p[1:]
        segs = np.stack([p[: len(q)], q], axis=1)
        self.seam = self.server.scene.add_line_segments(
            f"{node(WORKPIECE_BODY)}/seam",
            segs,
            (30, 120, 255),
            thickness=0.0015,
            visible=self.show_seam.value,
        )

    def update_fast(self, snap: Snapshot) -> None:
        """Task frame and force arrow (inside `server.atomic()`, every pushed frame)."""
        T = snap.T_world_task
        f = np.asarray(snap.wrench_task[:3], float)
        state = np.concatenate([T[:3].ravel(), f])
        if self._last_fast is not None and np.max(np.abs(state - self._last_fast)) < 1e-7:
            return  # idle: nothing moved, send nothing
        self._last_fast = state
        self.task.position = T[:3, 3]
        self.task.wxyz = wxyz(T[:3, :3])
        self.force.points = force_arrow(f)

    def follow_contact(self, snap: Snapshot) -> None:
        """Aim every browser's camera at the task origin while a run is live, keeping the
        camera's offset from it as it was when following began (a few Hz: one camera message
        per browser)."""
        if not self.follow.value or snap.state not in ("running", "paused"):
            self._follow_offsets.clear()
            return
        target = np.asarray(snap.T_world_task[:3, 3], float)
        for cid, client in self.server.get_clients().items():
            cam = client.camera
            offset = self._follow_offsets.get(cid)
            if offset is None:
                offset = np.asarray(cam.position, float) - np.asarray(cam.look_at, float)
                if np.linalg.norm(offset) < 1e-6:
                    continue
                self._follow_offsets[cid] = offset
            with client.atomic():
                cam.position = tuple(target + offset)
                cam.look_at = tuple(target)  # after the position: viser moves look_at with it

    def update_slow(self, snap: Snapshot) -> None:
        """Axis labels (when the move changes) and the tool path (a few Hz)."""
        mask = tuple(bool(m) for m in snap.force_mask[:3])
        key = (mask, tuple(np.round(snap.setpoint[:3], 6)))
        if key != self._mode_key:
            self._mode_key = key
            for k, a in enumerate(AXES):
                sp = snap.setpoint[k] * (1.0 if mask[k] else 1000.0)
                kind = "F " if mask[k] else ""
                self.labels[k].text = f"{a} {kind}{sp:g} {UNITS[mask[k]]}"
            ends = [
                np.array([[0.0, 0.0, 0.0], AXIS_LEN_M * np.eye(3)[k]]) for k in range(3) if mask[k]
            ]
            self.force_axes.points = np.array(ends) if ends else np.zeros((1, 2, 3))
            self.pushes = push_arrows(snap.force_mask, snap.setpoint)
            if self.pushes:  # from outside the part to the contact
                self.push.points = np.array(
                    [[-PUSH_LEN_M * d, np.zeros(3)] for _, d, _ in self.pushes]
                )
            self.push.visible = bool(self.pushes)
            shown = {a: (d, text) for a, d, text in self.pushes}
            for a, label in zip(AXES, self.push_labels, strict=True):
                label.visible = a in shown
                if a in shown:
                    label.position = tuple(-PUSH_LEN_M * 1.25 * shown[a][0])
                    label.text = shown[a][1]
        f = np.asarray(snap.wrench_task[:3], float)
        size = float(np.linalg.norm(f))
        self.force_label.visible = size >= FORCE_LABEL_MIN_N and self.show_force.value
        if self.force_label.visible:
            self.force_label.position = tuple(force_arrow(f)[0, 0] * 1.15)
            self.force_label.text = f"measured {size:.1f} N"
        pts = snap.trace_world_m
        if len(pts) < 2:
            if self._traced:  # a reset or a new run: the path so far is gone
                self.clear_trace()
        elif self.show_trace.value:
            self._traced = True
            step = max(1, len(pts) // TRACE_MAX_POINTS)
            pts, err = pts[::step], snap.trace_force_error_n[::step]
            self.trace.points = np.stack([pts[:-1], pts[1:]], axis=1)
            c = error_colors(err[1:])
            self.trace.colors = np.stack([c, c], axis=1)
