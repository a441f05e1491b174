"""Teach: place a task frame on the part by clicking, refine it, apply it to a move.

(The part itself is chosen in New task, which proposes a whole task for it.)

A click on the drawn workpiece gives a world ray; it is intersected with the true mesh in the
workpiece frame (`picking.pick_on_mesh`) so the frame sits on the surface with z along the
outward normal. A transform gizmo (a child of the workpiece frame) refines it. "Apply" writes
it into the selected move's task frame, attached to the workpiece (pose in the workpiece frame)
or to the tool (pose relative to the tool point where it is now).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from scenes.arms import TOOLS
from scenes.workpiece import Workpiece
from server.session.views import Snapshot
from web_panels.editor import PresetEditor
from web_panels.guard import Guard
from web_panels.number_field import Vec3Field
from web_panels.picking import (
    matrix_to_pose_mm_deg,
    pick_on_mesh,
    pose_matrix,
    pose_mm_deg_to_matrix,
    wxyz,
)
from web_panels.scene_view import WORKPIECE_BODY, node

TOOL_BODY = "tool_arm/tool"  # the tool point is tool_length along this body's z


class TeachPanel:
    def __init__(
        self,
        server: viser.ViserServer,
        guard: Guard,
        editor: PresetEditor,
        snapshot: Callable[[], Snapshot],
        workpiece: Callable[[], Workpiece | None],
    ) -> None:
        self.server, self.guard, self.editor = server, guard, editor
        self._snapshot, self._workpiece = snapshot, workpiece
        self._lock = threading.Lock()
        self.placed_T_wp: np.ndarray | None = None  # task frame in the workpiece frame (tests)
        self.gizmo: Any = None
        gui = server.gui
        with gui.add_folder("Teach"):
            self.placed = gui.add_markdown("Click the workpiece to place a task frame.")
            # typed, next to the gizmo: the placed frame in the workpiece frame
            self.typed_xyz = Vec3Field(gui, guard, "frame xyz [mm]", (0.0, 0.0, 0.0))
            self.typed_rpy = Vec3Field(gui, guard, "frame rpy [°]", (0.0, 0.0, 0.0))
            for field in (self.typed_xyz, self.typed_rpy):
                field.on_update(guard.wrap(self._on_typed, "typed task frame"))
            self.attach = gui.add_dropdown("Attach to", ("workpiece", "tool"))
            self.apply = gui.add_button("Apply to selected move", disabled=True)
            self.apply.on_click(guard.wrap(self._on_apply, "apply task frame"))

    # --- picking ---------------------------------------------------------------------------
    def on_workpiece_click(self, event: Any) -> None:
        """Per-mesh click callback of the drawn workpiece (wrapped by the caller)."""
        wp = self._workpiece()
        if wp is None:
            return
        snap = self._snapshot()
        T_world_wp = pose_matrix(snap.body_poses[snap.body_names.index(WORKPIECE_BODY)])
        T = pick_on_mesh(wp.mesh, T_world_wp, event.ray_origin, event.ray_direction)
        if T is None:
            self.guard.notify("Teach", "The click ray misses the workpiece.", client=event.client)
            return
        self.place(T)

    def place(self, T_wp: np.ndarray) -> None:
        with self._lock:
            self.placed_T_wp = T_wp
            if self.gizmo is None:
                self.gizmo = self.server.scene.add_transform_controls(
                    f"{node(WORKPIECE_BODY)}/teach", scale=0.08, line_width=2.0
                )
                self.gizmo.on_update(self.guard.wrap(self._on_gizmo, "task frame gizmo"))
            self.gizmo.position = T_wp[:3, 3]
            self.gizmo.wxyz = wxyz(T_wp[:3, :3])
        self._show()

    def _on_gizmo(self, _event: Any) -> None:
        with self._lock:
            g = self.gizmo
            self.placed_T_wp = pose_matrix(np.concatenate([g.position, g.wxyz]))
        self._show()

    def _on_typed(self, _event: Any) -> None:
        self.place(pose_mm_deg_to_matrix(self.typed_xyz.value, self.typed_rpy.value))

    def _show(self) -> None:
        T = self.placed_T_wp
        if T is None:
            return
        xyz, rpy = matrix_to_pose_mm_deg(T)
        self.typed_xyz.value, self.typed_rpy.value = xyz, rpy
        self.placed.content = (
            f"Task frame in workpiece: xyz {', '.join(f'{v:.1f}' for v in xyz)} mm, "
            f"rpy {', '.join(f'{v:.1f}' for v in rpy)}°"
        )
        self.apply.disabled = False

    def clear(self) -> None:
        """Before the scene is rebuilt: the gizmo hangs under the workpiece frame."""
        with self._lock:
            if self.gizmo is not None:
                self.gizmo.remove()
            self.gizmo, self.placed_T_wp = None, None
        self.placed.content = "Click the workpiece to place a task frame."
        self.apply.disabled = True

    def _on_apply(self, _event: Any) -> None:
        T = self.placed_T_wp
        if T is None:
            raise ValueError("place a task frame first (click the workpiece)")
        attach = self.attach.value
        if attach == "tool":
            snap = self._snapshot()
            T_world_wp = pose_matrix(snap.body_poses[snap.body_names.index(WORKPIECE_BODY)])
            T_world_tp = pose_matrix(snap.body_poses[snap.body_names.index(TOOL_BODY)])
            T_world_tp[:3, 3] += (
                T_world_tp[:3, 2] * TOOLS[self.editor.preset.cell.tool].tool_length_m
            )
            T = np.linalg.inv(T_world_tp) @ T_world_wp @ T
        xyz, rpy = matrix_to_pose_mm_deg(T)

        def change(m: dict[str, Any]) -> None:
            m["task_frame"] = {"attached_to": attach, "pose": {"xyz_mm": xyz, "rpy_deg": rpy}}

        self.editor.edit_move(change)
