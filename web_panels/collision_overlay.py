"""The collision error map: how far MuJoCo's collision surface is from the real part, on it.

MuJoCo collides the part's convex pieces, not its mesh (`scenes.collision_map`). With the
"Collision error map" box ticked the part is drawn coloured by that distance at each vertex of
its subdivided surface (green: exact, yellow: the bound a run's path is checked against, red:
≥ `COLOUR_FULL_SCALE_M`, twice it), and the View folder says the largest and median error. The map is computed
when first shown for a part (a second or two for the largest parts), on viser's callback thread;
it only reads the workpiece, never the controller.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import trimesh
import viser

from scenes.collision_map import COLOUR_FULL_SCALE_M, collision_error_map, error_colours
from scenes.workpiece import Workpiece
from web_panels.scene_view import WORKPIECE_BODY, node

LIFT_M = 2e-4  # drawn this far out along the vertex normals: no z-fighting with the part


class CollisionErrorOverlay:
    def __init__(
        self, server: viser.ViserServer, show: Any, summary: Any, *, wrap: Callable[..., Any]
    ) -> None:
        self.server = server
        self.show = show  # the "Collision error map" checkbox
        self.summary = summary  # a markdown line in the View folder
        self.handle: Any = None
        self.error_m = np.zeros(0)  # per drawn vertex (tests read it)
        self._workpiece: Workpiece | None = None
        self._lock = threading.Lock()
        # through the workbench's Guard: an error becomes a notification, not a printed trace
        show.on_update(wrap(lambda _e: self.refresh(), "collision error map"))

    def clear(self) -> None:
        """Before the scene's bodies are rebuilt: the map hangs under the workpiece frame."""
        with self._lock:
            if self.handle is not None:
                self.handle.remove()
                self.handle = None
            self.error_m = np.zeros(0)

    def rebuild(self, workpiece: Workpiece | None) -> None:
        self.clear()
        self._workpiece = workpiece
        if workpiece is None:
            self.summary.content = "Collision error: no part"
        else:
            median = workpiece.collision_error_median_m
            self.summary.content = (
                f"Collision surface within **{workpiece.collision_error_max_m * 1e3:.3f} mm** of "
                f"the part (median {median * 1e3:.3f} mm); red ≥ {COLOUR_FULL_SCALE_M * 1e3:g} mm"
            )
        self.refresh()

    def refresh(self) -> None:
        with self._lock:
            wp = self._workpiece
            if self.handle is not None:
                self.handle.visible = bool(self.show.value)
                return
            if wp is None or not self.show.value:
                return
            emap = collision_error_map(wp)
            mesh = trimesh.Trimesh(emap.vertices_m, emap.faces, process=False)
            lifted = emap.vertices_m + LIFT_M * mesh.vertex_normals
            shown = trimesh.Trimesh(lifted, emap.faces, process=False)
            rgba = np.column_stack([error_colours(emap.error_m), np.full(len(lifted), 255)])
            shown.visual = trimesh.visual.ColorVisuals(shown, vertex_colors=rgba.astype(np.uint8))
            self.handle = self.server.scene.add_mesh_trimesh(
                f"{node(WORKPIECE_BODY)}/collision_error", shown
            )
            self.error_m = emap.error_m
            self.summary.content += f"; map max {emap.max_m * 1e3:.3f} mm"
