"""Arm health: per-joint distance to the nearer limit, manipulability, motion share.

The motion share is each arm's part of the relative motion: over the last ~0.5 s (it answers
the share slider at once) and over the whole run. A margin is a fraction of the joint's range (0 at a limit, 0.5 mid-range); bars show it as a
percentage of the best possible (mid-range = 100 %), red under 10 %.
"""

from __future__ import annotations

import numpy as np
import viser

from server.session.views import Snapshot

ARMS = ("tool_arm", "part_arm")
LOW = 10.0  # % of the best margin


class ArmsPanel:
    def __init__(self, server: viser.ViserServer) -> None:
        gui = server.gui
        self.bars: list[viser.GuiProgressBarHandle] = []
        self.text: dict[str, viser.GuiMarkdownHandle] = {}
        with gui.add_folder("Arms", expand_by_default=False):
            for arm in ARMS:
                self.text[arm] = gui.add_markdown(f"**{arm}**")
                for _j in range(6):
                    self.bars.append(gui.add_progress_bar(100.0, color="teal"))

    def update(self, snap: Snapshot) -> None:
        pct = np.clip(np.asarray(snap.joint_margins, float) * 200.0, 0.0, 100.0)
        for bar, v in zip(self.bars, pct, strict=True):
            v = round(float(v), 1)
            if bar.value != v:
                bar.value = v
            color = "red" if v < LOW else "teal"
            if bar.color != color:
                bar.color = color
        for k, arm in enumerate(ARMS):
            m = pct[6 * k : 6 * k + 6]
            self.text[arm].content = (
                f"**{arm}** · min margin {m.min():.0f} % (A{int(m.argmin()) + 1}) · "
                f"manipulability {snap.manipulability[k]:.3f} · "
                f"motion share {100 * snap.motion_share_recent[k]:.0f} % now, "
                f"{100 * snap.motion_share[k]:.0f} % over the run"
            )
