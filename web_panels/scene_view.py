"""The 3-D cell: one scene frame per MuJoCo body, geoms as children, poses pushed each frame.

Geometry arrives as plain data (`GeomInfo`: kind, MuJoCo size, pose in the body frame); this
module never sees MuJoCo. The workpiece is drawn from its true trimesh surface instead of
MuJoCo's convex collision pieces, so what the operator clicks on is the part itself.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import trimesh
import viser

from scenes.workpiece import Workpiece
from server.cell.geometry import GeomInfo
from server.session.views import Snapshot

log = logging.getLogger("duet.web")

WORKPIECE_BODY = "workpiece"
POSE_EPS = 1e-7  # below this a body did not move: do not resend it
# while a run is live, the part arm (links, flange, gripper) is drawn see-through: held up to
# the tool arm it stands between the fitted view and the contact for the whole run
SEE_THROUGH_PREFIX = "part_arm/"
SEE_THROUGH_OPACITY = 0.3


def node(body: str, root: str = "/cell") -> str:
    """Scene node of a body; MuJoCo's '/' would otherwise nest nodes under missing parents."""
    return f"{root}/" + body.replace("/", "__")


def _rgb(rgba: np.ndarray) -> tuple[int, int, int]:
    r, g, b = (round(255 * float(c)) for c in rgba[:3])
    return (r, g, b)


def _primitive(kind: str, size: np.ndarray) -> trimesh.Trimesh | None:
    """MuJoCo primitive (radius / half-lengths) as a low-poly mesh (software WebGL is slow)."""
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=1, radius=float(size[0]))
    if kind == "capsule":
        return trimesh.creation.capsule(
            height=2 * float(size[1]), radius=float(size[0]), count=[10, 10]
        )
    if kind == "cylinder":
        return trimesh.creation.cylinder(
            radius=float(size[0]), height=2 * float(size[1]), sections=20
        )
    if kind == "box":
        return trimesh.creation.box(extents=2 * np.asarray(size[:3], float))
    return None


class SceneView:
    """The bodies of one cell under `root` (the live cell; the calibration cell is another one,
    drawn under its own root while a calibration runs). The first view sets up lights and floor."""

    def __init__(
        self, server: viser.ViserServer, root: str = "/cell", environment: bool = True
    ) -> None:
        self.server = server
        self.root = root
        scene = server.scene
        if environment:
            scene.set_up_direction("+z")
            # No HDRI environment: prefiltering it in software WebGL (headless, no GPU) freezes a
            # new browser tab for 6-9 s; a hemisphere light plus the default lights read as well.
            scene.configure_environment_map(None)
            scene.configure_default_lights(True, cast_shadow=False)
            scene.add_light_hemisphere(
                "/light/sky", sky_color=(255, 255, 255), ground_color=(90, 90, 100), intensity=1.2
            )
            scene.add_grid("/floor", width=4.0, height=4.0, cell_size=0.25, section_size=1.0)
        self.visible = True
        self._frames: dict[str, viser.FrameHandle] = {}
        self._children: list[Any] = []
        self._see_through: list[tuple[Any, float | None]] = []  # (mesh, its own opacity)
        self.see_through = False
        self._last: dict[str, np.ndarray] = {}
        self.workpiece_mesh: Any = None
        self.frames_pushed = 0  # updates that moved at least one body (benchmarks read it)

    def rebuild(
        self,
        geoms: Sequence[GeomInfo],
        body_names: Sequence[str],
        workpiece: Workpiece | None,
        on_workpiece_click: Callable[[Any], None],
    ) -> None:
        """Replace every drawn body (a preset with another cell was loaded)."""
        self.clear()
        scene = self.server.scene
        for body in body_names:
            self._frames[body] = scene.add_frame(
                node(body, self.root), show_axes=False, visible=self.visible
            )
        wp_color = (190, 190, 180)
        for k, g in enumerate(geoms):
            if g.kind == "plane":
                continue  # the floor is the grid
            if g.body == WORKPIECE_BODY and workpiece is not None:
                wp_color = _rgb(g.rgba)
                continue  # drawn from the true surface below
            if g.kind == "mesh":
                if g.vertices is None or g.faces is None:
                    continue
                mesh = trimesh.Trimesh(g.vertices, g.faces, process=False)
            else:
                mesh = _primitive(g.kind, g.size)
                if mesh is None:
                    log.info("geom %s: kind %s is not drawn", g.name, g.kind)
                    continue
            opacity = float(g.rgba[3]) if g.rgba[3] < 1 else None
            h = scene.add_mesh_simple(
                f"{node(g.body, self.root)}/g{k}",
                mesh.vertices,
                mesh.faces,
                color=_rgb(g.rgba),
                opacity=SEE_THROUGH_OPACITY
                if self.see_through and g.body.startswith(SEE_THROUGH_PREFIX)
                else opacity,
                wxyz=g.quat_wxyz,
                position=g.pos,
                cast_shadow=False,
                receive_shadow=False,
            )
            self._children.append(h)
            if g.body.startswith(SEE_THROUGH_PREFIX):
                self._see_through.append((h, opacity))
        self.workpiece_mesh = None
        if workpiece is not None and WORKPIECE_BODY in self._frames:
            h = scene.add_mesh_simple(
                f"{node(WORKPIECE_BODY, self.root)}/surface",
                workpiece.mesh.vertices,
                workpiece.mesh.faces,
                color=wp_color,
                cast_shadow=False,
                receive_shadow=False,
            )
            h.on_click(on_workpiece_click)
            self._children.append(h)
            self.workpiece_mesh = h
            for j, piece in enumerate(workpiece.visual_pieces):
                self._children.append(
                    scene.add_mesh_simple(
                        f"{node(WORKPIECE_BODY, self.root)}/visual{j}",
                        piece.vertices,
                        piece.faces,
                        color=(200, 120, 60),
                        cast_shadow=False,
                        receive_shadow=False,
                    )
                )

    def set_visible(self, visible: bool) -> None:
        """Show or hide every drawn body (children follow their frame)."""
        if visible == self.visible:
            return
        self.visible = visible
        for f in self._frames.values():
            f.visible = visible

    def set_see_through(self, on: bool) -> None:
        """Draw the part arm see-through (a live run) or as it is."""
        if on == self.see_through:
            return
        self.see_through = on
        for h, opacity in self._see_through:
            h.opacity = SEE_THROUGH_OPACITY if on else opacity

    def opacities(self) -> dict[str, float | None]:
        """Node name → opacity of the meshes that go see-through (tests)."""
        return {h.name: h.opacity for h, _ in self._see_through}

    def clear(self) -> None:
        for h in reversed(self._children):
            h.remove()
        for f in self._frames.values():
            f.remove()
        self._children, self._frames, self._last = [], {}, {}
        self._see_through = []

    def update(self, snap: Snapshot) -> None:
        """Move the body frames; call inside `server.atomic()` so a frame lands in one piece."""
        moved = False
        for body, pose in zip(snap.body_names, snap.body_poses, strict=True):
            frame = self._frames.get(body)
            if frame is None:
                continue
            last = self._last.get(body)
            if last is not None and np.max(np.abs(last - pose)) < POSE_EPS:
                continue
            frame.position = pose[:3]
            frame.wxyz = pose[3:7]
            self._last[body] = np.array(pose)
            moved = True
        self.frames_pushed += moved
