"""New task: pick a part and its holder, click where the tool should touch, get a task that runs.

The one entry point for teaching a new task, at the top of the panel. Picking a part (built-in,
or an uploaded mesh in the chosen units) or a holder proposes a whole task at once, touching the
part's side that faces the tool arm at mid-height, so the cell, start pose and moves always belong
together (a part swapped under an old preset's start pose and moves ran into an approach timeout).
A click on the part places the taught frame (Teach); "Propose task at the click" re-proposes
the task there (`task_library.proposal`). Every piece of the proposal stays editable in the
other panels.

Contour `closed` goes round the part and stops where it began; `open` (a wall) runs from the
click the way Teach's green arrow points (Flip direction turns it round) and ends at the end
point clicked in Teach ("second click"), after a distance, or where the contour ends ("contour
end": the wall ends or turns away; `completed`, with the reason). Choosing a built-in part sets
Contour to what its seam is (open for a wall); the proposal made when a part or holder is chosen,
before any click, is the closed loop from the side facing the tool arm.

The contour turns about the axis Teach shows at the click (proposed from the part,
`scenes.axis.propose_axis`, or the operator's choice). A part whose axis is not its z (lying on
its side) is placed upright in its holder by the proposal (`upright_in_holder`: on the table
turned so the clicked side faces the tool arm; in the part arm hung by its end face, A6 turning
the clicked side to the tool arm); the click stays where it was on the part.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from scenes.arms import TOOLS
from scenes.axis import propose_axis
from scenes.mesh_import import MeshImportError, load_mesh_workpiece
from scenes.workpiece import Workpiece
from scenes.workpieces import build_workpiece
from task_library.proposal import (
    OpenEnd,
    ProposalError,
    axis_is_z,
    propose_contour_task,
    taught_frame,
    upright_in_holder,
)
from task_library.schema import MESH_UNIT_M
from task_library.storage import UPLOADS
from web_panels.editor import PresetEditor
from web_panels.guard import Guard
from web_panels.number_field import NumberField
from web_panels.picking import pick_on_mesh
from web_panels.session_port import SessionPort
from web_panels.workpiece_source import (
    MAX_FILE_BYTES,
    SUPPORTED_SUFFIXES,
    WORKPIECES,
    mesh_path,
)

if TYPE_CHECKING:
    from web_panels.teach_panel import TeachPanel

UPLOADED = "(uploaded mesh)"
HOLDERS = ("table", "part_arm")
UNITS = tuple(MESH_UNIT_M)
CONTOURS = ("closed", "open")
ENDS = {"second click": "point", "distance": "distance", "contour end": "contour_end"}
# The side of the part that faces the tool arm in duet_cell, in the workpiece frame: on the table
# the part stands at +x of the tool arm (disc_single starts at −x of the part); held by the part
# arm it hangs with its +y towards the tool arm (ring_3d_dual starts at +y).
FACING_TOOL_ARM_WP = {"table": np.array([-1.0, 0.0, 0.0]), "part_arm": np.array([0.0, 1.0, 0.0])}


def side_touch(wp: Workpiece, holder: str, facing: np.ndarray | None = None) -> np.ndarray | None:
    """The point and normal (a frame, z along the normal) where a level ray from the tool arm's
    side (or from `facing`, workpiece frame) meets the part at half its height, or None when it
    misses."""
    lo, hi = wp.mesh.bounds
    centre = 0.5 * (lo + hi)
    facing = FACING_TOOL_ARM_WP[holder] if facing is None else facing
    origin = centre + facing * (float(np.linalg.norm(hi - lo)) + 0.1)
    return pick_on_mesh(wp.mesh, np.eye(4), origin, -facing)


def default_touch(wp: Workpiece, holder: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """`taught_at` the side touch (`side_touch`); for a part on its side whose side facing the
    tool arm is an end face (no contour round its axis there), the side touch from another
    horizontal direction of the part (the proposal turns it to face the tool arm)."""
    facing = FACING_TOOL_ARM_WP[holder]
    ways = [facing, -facing, *(np.roll(facing, k) * s for k in (1, 2) for s in (1.0, -1.0))]
    for way in ways:
        T = side_touch(wp, holder, way)
        if T is None:
            continue
        try:
            return taught_at(wp, T, holder)
        except ProposalError:
            continue
    raise ProposalError(f"no side of {wp.name!r} faces the tool arm: click on it")


def taught_at(
    wp: Workpiece, T_click: np.ndarray, holder: str, axis_wp: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(C, â, T_holder_wp or None): the taught frame at a click on `wp` round the axis `axis_wp`
    (proposed from the part when None, `scenes.axis.propose_axis`) and, for a part whose axis is
    not its z (lying on its side), its placement upright in the holder (`upright_in_holder`; on
    the table turned so the clicked side faces the tool arm)."""
    p, n = T_click[:3, 3], T_click[:3, 2]
    a = propose_axis(wp, p, n).axis if axis_wp is None else np.asarray(axis_wp, float)
    C = taught_frame(p, n, a)
    if axis_is_z(a):
        return C, a, None
    facing = FACING_TOOL_ARM_WP["table"] if holder == "table" else None
    return C, a, upright_in_holder(a, wp.mesh.vertices, normal_wp=C[:3, 2], facing_holder=facing)


def task_name(part: str) -> str:
    """The proposed task's preset name (what Save as offers): `taught_<part>` in the characters
    a preset name allows (an uploaded file's name without its extension)."""
    stem = re.sub(r"[^A-Za-z0-9_-]", "_", Path(part).stem)[:50].strip("_-") or "part"
    return f"taught_{stem}"


class NewTaskPanel:
    def __init__(
        self,
        server: viser.ViserServer,
        guard: Guard,
        editor: PresetEditor,
        session: SessionPort,
        user_folder: Path,
        teach: Callable[[], TeachPanel],
    ) -> None:
        """`user_folder`: the user preset folder; uploads are kept in its `uploads/` and the
        proposed task names one as `uploads/<file>` relative to it (its base folder), so the
        task saved as a user preset finds its mesh wherever that folder is."""
        self.guard, self.editor, self.session = guard, editor, session
        self.user_folder = Path(user_folder)
        self.upload_dir = self.user_folder / UPLOADS
        self._teach = teach
        self._mesh_path: Path | None = None
        self._display_names: dict[str, str] = {}  # stored path → the operator's file name
        self.proposed_T_wp: np.ndarray | None = None  # the taught frame of the last proposal
        self._proposed: Any = None  # the preset of the last proposal (its text describes it)
        gui = server.gui
        with gui.add_folder("New task"):
            self.intro = gui.add_markdown(
                "Pick the part and its holder, click on the part where the tool should touch, "
                "then **Propose task at the click** and Run."
            )
            cell = editor.preset.cell
            shown = cell.workpiece if cell.workpiece in WORKPIECES else UPLOADED
            self.part = gui.add_dropdown("Part", (*WORKPIECES, UPLOADED), initial_value=shown)
            self.part.on_update(guard.wrap(self._on_part, "choose part"))
            self.units = gui.add_dropdown(
                "Mesh units", UNITS, initial_value="mm", hint="the length unit of the mesh file"
            )
            self.upload = gui.add_upload_button(
                "Upload part (STL/OBJ/GLB)",
                icon=viser.Icon.UPLOAD,
                mime_type=".stl,.obj,.glb",
                hint=f"watertight, ≤ {MAX_FILE_BYTES // 2**20} MB, standing on its base (+z up)",
            )
            self.upload.on_upload(guard.wrap(self._on_upload, "mesh upload"))
            self.holder = gui.add_dropdown("Holder", HOLDERS, initial_value=cell.holder)
            self.holder.on_update(guard.wrap(self._on_holder, "choose holder"))
            self.clearance = NumberField(gui, guard, "clearance [mm]", 10.0, lo=1.0, hi=200.0)
            self.force = NumberField(gui, guard, "contact force [N]", 20.0, lo=1.0, hi=50.0)
            self.speed = NumberField(gui, guard, "speed [mm/s]", 20.0, lo=1.0, hi=100.0)
            self.contour = gui.add_dropdown(
                "Contour", CONTOURS, initial_value="closed",
                hint="closed: round the part, back to the start; open: along a wall, from the "
                "click the way Teach's arrow points, to the end chosen below",
            )  # fmt: skip
            self.end = gui.add_dropdown(
                "Open contour ends at", tuple(ENDS), initial_value="second click",
                hint="second click: the end point clicked in Teach; distance: the travel below; "
                "contour end: where the wall ends or turns away",
            )  # fmt: skip
            self.distance = NumberField(
                gui, guard, "open contour distance [mm]", 200.0, lo=10.0, hi=5000.0
            )
            self.propose = gui.add_button("Propose task at the click", icon=viser.Icon.WAND)
            self.propose.on_click(guard.wrap(self._on_propose, "propose task"))
            self.status = gui.add_markdown("")
        editor.subscribe(self._follow_editor)

    def _follow_editor(self, editor: PresetEditor) -> None:
        """A loaded preset shows its part and holder here (no proposal: nothing is changed);
        the last proposal's text goes with the task it describes (a new task starts clean)."""
        cell = editor.preset.cell
        note = editor.last_edit
        loaded = note is not None and note.what.startswith("load ")
        if self._proposed is not None and (editor.preset.cell != self._proposed.cell or loaded):
            self._proposed, self.proposed_T_wp = None, None
            self.status.content = ""
        with self.guard.quiet():
            if cell.workpiece in WORKPIECES:
                self.part.value = cell.workpiece
            else:
                self.part.value = UPLOADED
                self._mesh_path = mesh_path(cell.workpiece, editor.base_dir).resolve()
                self.units.value = cell.mesh_unit
            self.holder.value = cell.holder

    # --- callbacks -------------------------------------------------------------------------
    def _on_part(self, event: Any) -> None:
        if self.part.value == UPLOADED:
            if self._mesh_path is None:
                self.status.content = "Upload a mesh file (choose its units first)."
                return
        else:  # a built-in wall (its seam is open): a click on it teaches an open contour
            seam = build_workpiece(self.part.value).seam
            with self.guard.quiet():
                self.contour.value = "open" if seam is not None and not seam.closed else "closed"
        self._propose_default(event.client)

    def _on_holder(self, event: Any) -> None:
        self._propose_default(event.client)

    def _on_upload(self, event: Any) -> None:
        f = self.upload.value
        suffix = Path(f.name).suffix.lower()
        if suffix not in SUPPORTED_SUFFIXES:
            raise MeshImportError(f"{f.name}: use one of {', '.join(SUPPORTED_SUFFIXES)}")
        if len(f.content) > MAX_FILE_BYTES:
            raise MeshImportError(
                f"{f.name}: {len(f.content) / 2**20:.1f} MB; the limit is {MAX_FILE_BYTES // 2**20} MB"
            )
        stem = re.sub(r"[^A-Za-z0-9_-]", "_", Path(f.name).stem)[:40] or "mesh"
        digest = hashlib.sha256(f.content).hexdigest()[:10]  # same content, same file
        self.upload_dir.mkdir(parents=True, exist_ok=True)
        path = (self.upload_dir / f"{stem}-{digest}{suffix}").resolve()
        path.write_bytes(f.content)
        unit = self.units.value
        with self.guard.progress(
            "Mesh",
            f"Importing {f.name} ({unit}): checking it and splitting it into convex pieces for "
            "the collision model…",
            client=event.client,
        ) as progress:
            try:
                wp = load_mesh_workpiece(path, scale=MESH_UNIT_M[unit])  # validates, decomposes
            except Exception:
                path.unlink(missing_ok=True)
                raise
            progress.done("Mesh", f"{f.name}: {wp.description}")
        self._mesh_path = path
        self._display_names[str(path)] = f.name
        with self.guard.quiet():
            self.part.value = UPLOADED
        self._propose(wp, None, event.client)

    def repropose_at_click(self, event: Any) -> None:
        """Teach's contour axis changed: the task at the click again, round the new axis (when a
        task was proposed at a click)."""
        if self.proposed_T_wp is not None and self._teach().placed_T_wp is not None:
            self._on_propose(event)

    def _on_propose(self, event: Any) -> None:
        T = self._teach().placed_T_wp
        if T is None:
            raise ProposalError("click on the part first: where should the tool touch it?")
        self._propose(self._workpiece(), T, event.client)

    # --- proposing -------------------------------------------------------------------------
    def _workpiece(self) -> Workpiece:
        if self.part.value == UPLOADED:
            if self._mesh_path is None:
                raise ProposalError("upload a mesh file first (Upload part)")
            return load_mesh_workpiece(self._mesh_path, scale=MESH_UNIT_M[self.units.value])
        return build_workpiece(self.part.value)

    def _display_name(self, mesh: bool, wp: Workpiece) -> str:
        """The operator's file name for an upload (the stored one carries a content hash)."""
        return self._display_names.get(str(self._mesh_path), "the mesh") if mesh else wp.name

    def _mesh_base(self) -> Path | None:
        """The base folder of a task on the current mesh: the user folder for an upload; the
        editor's own for a mesh a loaded preset names from elsewhere."""
        path = self._mesh_path
        if path is not None and path.parent == self.upload_dir.resolve():
            return self.user_folder.resolve()
        return self.editor.base_dir

    def _mesh_reference(self, base: Path | None) -> str:
        """`cell.workpiece` for the current mesh: relative to `base` when it lies below it."""
        path = self._mesh_path
        assert path is not None
        if base is not None and path.is_relative_to(base.resolve()):
            return path.relative_to(base.resolve()).as_posix()
        return str(path)

    def _propose_default(self, client: Any) -> None:
        self._propose(self._workpiece(), None, client)

    def _propose(self, wp: Workpiece, T_click: np.ndarray | None, client: Any) -> None:
        what = self._display_name(self.part.value == UPLOADED, wp)
        with self.guard.progress(
            "New task", f"Proposing a task on **{what}**…", client=client
        ) as progress:
            ran = self._proposal(wp, T_click, client)
            progress.done("New task", ran, seconds=6.0)

    def _proposal(self, wp: Workpiece, T_click: np.ndarray | None, client: Any) -> str:
        """Propose, load and describe the task; returns what the toast says."""
        holder = self.holder.value
        if T_click is None:
            C, axis, placement = default_touch(wp, holder)
            where = "its side facing the tool arm"
        else:
            C, axis, placement = taught_at(wp, T_click, holder, self._teach().axis_wp)
            where = "the click"
        open_contour = T_click is not None and self.contour.value == "open"
        contour: dict[str, Any] = {}
        if open_contour:
            teach = self._teach()
            kind = ENDS[self.end.value]
            end_T = teach.end_T_wp
            if kind == "point" and end_T is None:
                raise ProposalError(
                    "an open contour ending at a second click: press 'Click the end point next' "
                    "in Teach and click where the tracking should end"
                )
            contour = {
                "contour": "open",
                "direction": teach.direction,
                "end": OpenEnd(
                    kind,  # type: ignore[arg-type]
                    distance_mm=self.distance.value if kind == "distance" else None,
                    point_wp_m=tuple(end_T[:3, 3]) if kind == "point" else None,  # type: ignore[index]
                    normal_wp=tuple(end_T[:3, 2]) if kind == "point" else None,  # type: ignore[index]
                ),
            }
        mesh = self.part.value == UPLOADED
        tool = self.editor.preset.cell.tool if not mesh else "stylus"
        tool = "stylus" if tool == "burr" else tool  # a contour task tracks with the stylus
        base = self._mesh_base() if mesh else None
        proposal = propose_contour_task(
            name=task_name(self._display_name(mesh, wp)),
            workpiece=self._mesh_reference(base) if mesh else wp.name,
            mesh_unit=self.units.value if mesh else "m",
            holder=holder,
            tool=tool,
            tip_radius_m=TOOLS[tool].tip_radius_m,
            T_wp_taught=C,
            clearance_mm=self.clearance.value,
            force_n=self.force.value,
            speed_mm_s=self.speed.value,
            description=(
                f"Open contour along {self._display_name(mesh, wp)} ({holder}) to "
                f"{self.end.value}, taught by clicks"
                if open_contour
                else f"Contour round {self._display_name(mesh, wp)} ({holder}), taught by a click"
            ),
            part_axis_wp=tuple(float(v) for v in axis),
            workpiece_in_holder=placement,
            **contour,
        )
        self._proposed = proposal.preset  # before the editor's listeners see it
        self.editor.replace(  # not saved: no file holds it yet (Undo brings the last task back)
            proposal.preset, base, saved=False, what=f"new task at {where}",
            client_id=getattr(client, "client_id", None),
        )  # fmt: skip
        self.proposed_T_wp, self._proposed = proposal.T_wp_taught, proposal.preset
        if self.session.snapshot().state in ("idle", "done"):
            self.session.load(proposal.preset, base)
            ran = "Run it, or edit any move first."
        else:
            ran = "It runs at the next Run (a run is in progress)."
        name = self._display_name(mesh, wp)
        x, y, z = (1000.0 * C[:3, 3]).tolist()
        what = (
            f"open contour along **{name}** to {self.end.value}"
            if open_contour
            else f"contour round **{name}**"
        )
        self.status.content = (
            f"Proposed: {what} on the {holder.replace('_', ' ')}, touching at "
            f"{where} ({x:.1f}, {y:.1f}, {z:.1f}) mm — approach, track, retract. {ran}"
        )
        return f"Proposed on **{name}** at {where}. {ran}"
