"""The burr map during deburring: one bar per stretch of the edge, as tall as the burr left.

The plant's burr map arrives in the snapshot as plain arrays (`Snapshot.burr`, workpiece frame,
refreshed a few times a second). Each bar stands on the edge and points along the outward
normal, BURR_SCALE × the highest burr in its stretch, coloured from red (the initial burr is all
there) to green (cut away); a stretch that was clean to begin with shows no bar.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from server.session.views import BurrView, Snapshot
from web_panels.scene_view import WORKPIECE_BODY, node

BURR_SCALE = 10.0  # bars are 10× the burr height: a 2 mm burr shows as 20 mm
BAR_PX = 4.0  # bars this many pixels wide at any distance: readable from the fitted view
MAX_BARS = 140  # every update resends all bars; 2 mm apart on a 280 mm edge they read as bars
CLEAN_M = 1e-5  # below this a stretch counts as burr-free
LEFT_RGB, CUT_RGB = np.array([230, 40, 30]), np.array([40, 190, 70])


def bars(burr: BurrView) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(segments (m, 2, 3), colours (m, 2, 3) uint8, height per bar [m]) in the workpiece frame.

    The edge is cut into ≤ MAX_BARS stretches; a bar stands at each stretch's middle with the
    stretch's highest burr (what the operator must still remove)."""
    n = len(burr.height_m)
    edges = np.linspace(0, n, min(n, MAX_BARS) + 1).astype(int)
    mid = (edges[:-1] + edges[1:]) // 2
    h = np.maximum.reduceat(np.asarray(burr.height_m), edges[:-1])
    h0 = np.maximum.reduceat(np.asarray(burr.initial_m), edges[:-1])
    keep = h0 > CLEAN_M
    mid, h, h0 = mid[keep], h[keep], h0[keep]
    base = burr.points_m[mid]
    tip = base + burr.normals[mid] * (BURR_SCALE * h)[:, None]
    left = np.clip(h / h0, 0.0, 1.0)[:, None]
    c = ((1 - left) * CUT_RGB + left * LEFT_RGB).astype(np.uint8)
    return np.stack([base, tip], axis=1), np.stack([c, c], axis=1), h


class BurrOverlay:
    def __init__(self, server: viser.ViserServer, show: Any) -> None:
        self.server = server
        self.show = show  # the "Burr map" checkbox
        self.handle: Any = None
        self.shown: Any = None  # the BurrView drawn (the loop shares unchanged ones)
        self.heights_m = np.zeros(0)  # height per drawn bar (tests compare with the plant)
        show.on_update(lambda _e: self._set_visible())

    def _set_visible(self) -> None:
        if self.handle is not None:
            self.handle.visible = self.show.value

    def clear(self) -> None:
        """Before the scene's bodies are rebuilt: the bars hang under the workpiece frame."""
        if self.handle is not None:
            self.handle.remove()
        self.handle, self.shown, self.heights_m = None, None, np.zeros(0)

    def update(self, snap: Snapshot) -> None:
        burr = snap.burr
        if burr is None:
            if self.handle is not None:
                self.clear()
            return
        if burr is self.shown:
            return
        segments, colors, self.heights_m = bars(burr)
        if len(segments) == 0:
            segments, colors = np.zeros((1, 2, 3)), np.zeros((1, 2, 3), np.uint8)
        if self.handle is None:
            self.handle = self.server.scene.add_line_segments(
                f"{node(WORKPIECE_BODY)}/burr",
                segments,
                colors,
                thickness=BAR_PX,
                thickness_units="screen",
                visible=self.show.value,
            )
        else:
            with self.server.atomic():
                self.handle.points = segments
                self.handle.colors = colors
        self.shown = burr
