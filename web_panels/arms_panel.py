"""Arm health: per-joint distance to the nearer limit, manipulability, motion share, clearance.

The clearance is the shortest distance from the arm to the other arm, the part and the table,
now and over the run (measured up to the cell's contact gap, shown as "≥" there); bold with a
warning sign under CLOSE_MM.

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
CLOSE_MM = 5.0  # a clearance under this is shown red


class ArmsPanel:
    def __init__(self, server: viser.ViserServer) -> None:
        gui = server.gui
        self.bars: list[viser.GuiProgressBarHandle] = []
        self.labels: list[viser.GuiMarkdownHandle] = []  # "A1 · 45 %" above each bar
        self.text: dict[str, viser.GuiMarkdownHandle] = {}
        with gui.add_folder("Arms", expand_by_default=False):
            for arm in ARMS:
                self.text[arm] = gui.add_markdown(f"**{arm}**")
                for j in range(6):
                    self.labels.append(gui.add_markdown(f"A{j + 1}"))
                    self.bars.append(gui.add_progress_bar(100.0, color="teal"))

    def update(self, snap: Snapshot) -> None:
        pct = np.clip(np.asarray(snap.joint_margins, float) * 200.0, 0.0, 100.0)
        for k, (bar, label, v) in enumerate(zip(self.bars, self.labels, pct, strict=True)):
            text = f"A{k % 6 + 1} · {float(v):.0f} % of its best margin"
            if label.content != text:
                label.content = text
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
                f"{100 * snap.motion_share[k]:.0f} % over the run · "
                f"clearance {_mm(snap.clearance_now_mm[k], snap.clearance_margin_mm)} now, "
                f"{_mm(snap.clearance_min_mm[k], snap.clearance_margin_mm)} min"
            )


def _mm(v: float, margin: float) -> str:
    if v != v:  # NaN: a robot's cell has no clearance scan (a simulator's capability)
        return "not measured"
    text = f"≥ {margin:.0f} mm" if v >= margin - 1e-9 else f"{v:.1f} mm"
    return f"**{text} ⚠**" if v < CLOSE_MM else text
