"""Teach: place a task frame on the part by clicking, refine it, apply it to a move.

(The part itself is chosen in New task, which proposes a whole task for it.)

A click on the drawn workpiece gives a world ray; it is intersected with the true mesh in the
workpiece frame (`picking.pick_on_mesh`) so the frame sits on the surface with z along the
outward normal. A transform gizmo (a child of the workpiece frame) refines it. "Apply" writes
it into the selected move's task frame, attached to the workpiece (pose in the workpiece frame)
or to the tool (pose relative to the tool point where it is now).

For an open contour (New task's Contour: open) the click also shows the direction of travel: an
arrow at the click along the taught frame's x (`taught_frame`: the part's axis × the normal),
turned round by "Flip direction" or a click on the arrow's head (a ball); "Click the end point next" makes the next click the stretch's
end point (a marker there) instead of the start.

The axis the contour turns about is drawn at the click too: a blue arrow (distinct from the green
one) along the part's axis â that the click proposes (`scenes.axis.propose_axis`: an extrusion's
axis, the seam's plane or the face's direction of least curvature), so a part lying on its side
is taught like a standing one. "Contour axis" changes it (x / y / z of the part, along the
clicked edge, or back to the proposed one); a change re-proposes the task at the click
(`on_axis_change`, New task's proposal).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from scenes.arms import TOOLS
from scenes.axis import ProposedAxis, edge_axis, propose_axis
from scenes.workpiece import Workpiece
from server.session.views import Snapshot
from task_library.proposal import ProposalError, taught_frame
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
ARROW_NODE = f"{node(WORKPIECE_BODY)}/teach_direction"
END_NODE = f"{node(WORKPIECE_BODY)}/teach_end"
HEAD_NODE = f"{node(WORKPIECE_BODY)}/teach_direction_head"  # clicked: the direction flips
ARROW_LENGTH_M = 0.06
ARROW_LIFT_M = 0.012  # drawn this far out of the surface, clear of the part
ARROW_COLOR = (40, 160, 60)
END_COLOR = (200, 40, 40)
AXIS_NODE = f"{node(WORKPIECE_BODY)}/teach_axis"
AXIS_COLOR = (40, 90, 220)
AXIS_LENGTH_M = 0.08
AXIS_CHOICES = (
    "proposed",
    "x of the part",
    "y of the part",
    "z of the part",
    "along the clicked edge",
)
_Z = (0.0, 0.0, 1.0)


def travel_arrow(
    T_wp: np.ndarray, direction: int, axis_wp: np.ndarray | tuple = _Z
) -> np.ndarray | None:
    """(1, 2, 3) the direction-of-travel arrow at a clicked frame (workpiece frame): from just
    out of the surface along the taught frame's x (times `direction`), or None where no contour
    round the part's axis passes (a top or bottom face)."""
    try:
        C = taught_frame(T_wp[:3, 3], T_wp[:3, 2], axis_wp)
    except ProposalError:
        return None
    p0 = C[:3, 3] + ARROW_LIFT_M * C[:3, 2]
    return np.array([[p0, p0 + direction * ARROW_LENGTH_M * C[:3, 0]]])


def axis_arrow(T_wp: np.ndarray, axis_wp: np.ndarray) -> np.ndarray:
    """(1, 2, 3) the contour-axis arrow at a clicked frame: from just out of the surface along
    the axis (workpiece frame)."""
    p0 = T_wp[:3, 3] + 1.5 * ARROW_LIFT_M * T_wp[:3, 2]
    return np.array([[p0, p0 + AXIS_LENGTH_M * np.asarray(axis_wp, float)]])


def chosen_axis(wp: Workpiece, T_wp: np.ndarray, choice: str) -> ProposedAxis:
    """The contour axis for `choice` (one of AXIS_CHOICES) at the clicked frame."""
    if choice == "proposed":
        return propose_axis(wp, T_wp[:3, 3], T_wp[:3, 2])
    if choice == "along the clicked edge":
        e = edge_axis(wp, T_wp[:3, 3])
        if e is None:
            raise ProposalError("the part has no edge near the click: choose x, y or z")
        return ProposedAxis(e, "curvature")
    k = "xyz".index(choice[0])
    return ProposedAxis(np.eye(3)[k], "part z")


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
        self.direction = 1  # of travel along an open contour: +1 along the taught x, −1 against
        self.end_T_wp: np.ndarray | None = None  # the open stretch's end point (second click)
        self.next_click_end = False
        self.arrow: Any = None
        self.head: Any = None
        self.end_marker: Any = None
        self.axis_wp: np.ndarray | None = None  # the contour axis at the click (workpiece frame)
        self.axis_source = ""
        self.axis_node: Any = None
        self.on_axis_change: Callable[[Any], None] | None = None  # re-proposes (New task)
        # the editor a browser's Apply edits: its own view (its selected move, `move_views`);
        # the shared editor (the move selected last anywhere) where the browser has none
        self.editor_of: Callable[[Any], Any] = lambda _client: self.editor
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
            self.flip = gui.add_button(
                "Flip direction", hint="an open contour runs the way the green arrow points"
            )
            self.flip.on_click(guard.wrap(self._on_flip, "flip direction"))
            self.end_click = gui.add_button(
                "Click the end point next",
                hint="the next click on the part is where an open contour's tracking ends",
            )
            self.end_click.on_click(guard.wrap(self._on_end_click, "end point click"))
            self.axis_choice = gui.add_dropdown(
                "Contour axis", AXIS_CHOICES, initial_value="proposed",
                hint="the axis the contour turns about (the blue arrow at the click): proposed "
                "from the part, an axis of the part, or along the clicked edge",
            )  # fmt: skip
            self.axis_choice.on_update(guard.wrap(self._on_axis_choice, "contour axis"))
            self.axis_text = gui.add_markdown("")
            self.travel = gui.add_markdown("")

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
        if self.next_click_end:
            self.place_end(T)
            return
        self.place(T)

    def place_end(self, T_wp: np.ndarray) -> None:
        """The open stretch's end point (a marker on the part)."""
        with self._lock:
            self.end_T_wp, self.next_click_end = T_wp, False
            if self.end_marker is not None:
                self.end_marker.remove()
            self.end_marker = self.server.scene.add_icosphere(
                END_NODE, radius=0.006, color=END_COLOR, position=tuple(T_wp[:3, 3])
            )
        self._show()

    def _on_flip(self, _event: Any) -> None:
        self.direction = -self.direction
        self._draw_arrow()
        self._show()

    def _on_end_click(self, _event: Any) -> None:
        self.next_click_end = True
        self.travel.content = "Click on the part where the tracking should end."

    def _on_axis_choice(self, event: Any) -> None:
        if self.placed_T_wp is None:
            return
        self._choose_axis()
        self._draw_arrow()
        self._show()
        if self.on_axis_change is not None:
            self.on_axis_change(event)

    def _choose_axis(self) -> None:
        wp, T = self._workpiece(), self.placed_T_wp
        if wp is None or T is None:
            return
        got = chosen_axis(wp, T, self.axis_choice.value)
        self.axis_wp, self.axis_source = got.axis, got.source

    def _draw_axis(self) -> None:
        T, a = self.placed_T_wp, self.axis_wp
        with self._lock:
            if T is None or a is None:
                if self.axis_node is not None:
                    self.axis_node.visible = False
                return
            pts = axis_arrow(T, a)
            if self.axis_node is None:
                self.axis_node = self.server.scene.add_arrows(
                    AXIS_NODE, pts, AXIS_COLOR, shaft_radius=0.003, head_radius=0.007,
                    head_length=0.015,
                )  # fmt: skip
            else:
                self.axis_node.points = pts
                self.axis_node.visible = True

    def _draw_arrow(self) -> None:
        self._draw_axis()
        T = self.placed_T_wp
        a = _Z if self.axis_wp is None else self.axis_wp
        pts = None if T is None else travel_arrow(T, self.direction, a)
        with self._lock:
            if pts is None:
                for n in (self.arrow, self.head):
                    if n is not None:
                        n.visible = False
                return
            if self.arrow is None:
                self.arrow = self.server.scene.add_arrows(
                    ARROW_NODE, pts, ARROW_COLOR, shaft_radius=0.003, head_radius=0.007,
                    head_length=0.015,
                )  # fmt: skip
                self.head = self.server.scene.add_icosphere(
                    HEAD_NODE, radius=0.008, color=ARROW_COLOR, position=tuple(pts[0, 1])
                )
                self.head.on_click(self.guard.wrap(self._on_flip, "flip direction"))
            else:
                self.arrow.points = pts
                self.head.position = tuple(pts[0, 1])
                self.arrow.visible = self.head.visible = True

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
        self._choose_axis()
        self._draw_arrow()
        self._show()

    def _on_gizmo(self, _event: Any) -> None:
        with self._lock:
            g = self.gizmo
            self.placed_T_wp = pose_matrix(np.concatenate([g.position, g.wxyz]))
        self._draw_arrow()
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
        a = self.axis_wp
        if a is not None:
            self.axis_text.content = (
                f"Contour axis (blue arrow): ({a[0]:.2f}, {a[1]:.2f}, {a[2]:.2f}) of the part"
                + (
                    f", proposed from its {self.axis_source}"
                    if self.axis_choice.value == "proposed"
                    else ""
                )
            )
        way = "along" if self.direction == 1 else "against"
        end = self.end_T_wp
        where = "" if end is None else ", ".join(f"{v:.1f}" for v in (1000.0 * end[:3, 3]).tolist())
        self.travel.content = (
            f"Open contour: travel where the green arrow points ({way} the taught x)"
            + (f"; end point at {where} mm" if end is not None else "")
        )

    def click_state(self) -> tuple[np.ndarray, np.ndarray | None, int] | None:
        """The click (start frame, end point, direction), to be placed again by `restore` on
        the same part drawn anew (a proposal that turned the part in its holder)."""
        T = self.placed_T_wp
        return None if T is None else (T.copy(), self.end_T_wp, self.direction)

    def restore(self, state: tuple[np.ndarray, np.ndarray | None, int]) -> None:
        T, end, self.direction = state
        if end is not None:
            self.place_end(end)
        self.place(T)

    def clear(self) -> None:
        """Before the scene is rebuilt: the gizmo, arrow and end marker hang under the workpiece
        frame."""
        with self._lock:
            for n in (self.gizmo, self.arrow, self.head, self.end_marker, self.axis_node):
                if n is not None:
                    n.remove()
            self.gizmo, self.placed_T_wp, self.arrow, self.head = None, None, None, None
            self.axis_node, self.axis_wp = None, None
            self.end_marker, self.end_T_wp, self.next_click_end = None, None, False
        self.placed.content = "Click the workpiece to place a task frame."
        self.travel.content = self.axis_text.content = ""
        self.apply.disabled = True

    def _on_apply(self, event: Any) -> None:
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

        # the move the clicking browser has selected, not the one selected last elsewhere
        self.editor_of(getattr(event, "client", None)).edit_move(change)
