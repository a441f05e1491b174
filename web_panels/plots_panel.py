"""Live plots (uPlot): force vs setpoint per force-controlled direction, tangential speed,
tracking error.

There is one force plot per task-frame direction (x, y, z in N; rx, ry, rz in N·m); only the
directions the current move controls by force are shown. Every update resends the whole
buffer, so buffers are short (`PLOT_POINTS` samples at the pusher's slow rate, ~60 s of
history) and hidden plots are not sent at all.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import viser

from server.session.views import Snapshot

PLOT_POINTS = 300
DIRECTIONS = ("x", "y", "z", "rx", "ry", "rz")
AXES = DIRECTIONS[:3]
X_SCALE: Any = {"x": {"time": False}}
# one sample: t, wrench (6), setpoint (6), speed [mm/s], tracking error [°]
T, WRENCH, SETPOINT, SPEED, TRACKING = 0, slice(1, 7), slice(7, 13), 13, 14


def force_axis(snap: Snapshot) -> int | None:
    """The force-controlled translational axis with the largest setpoint (None: none)."""
    forced = [k for k in range(3) if snap.force_mask[k]]
    if not forced:
        return None
    return max(forced, key=lambda k: abs(float(snap.setpoint[k])))


def plot_title(k: int) -> str:
    return f"{'force' if k < 3 else 'torque'} {DIRECTIONS[k]} (task frame)"


def _series(*labels_colors: tuple[str, str]) -> tuple[Any, ...]:
    return ({"label": "t [s]"},) + tuple(
        {"label": label, "stroke": color, "width": 2} for label, color in labels_colors
    )


class PlotsPanel:
    def __init__(self, server: viser.ViserServer) -> None:
        self._seen: tuple[bool, ...] = (False,) * 6
        gui = server.gui
        self._buf: deque[np.ndarray] = deque(maxlen=PLOT_POINTS)
        empty = np.zeros(1)
        with gui.add_folder("Live plots"):
            self.none_forced = gui.add_markdown("force: no force-controlled direction")
            self.forces = []
            for k in range(6):
                unit = "N" if k < 3 else "N·m"
                self.forces.append(
                    gui.add_uplot(
                        (empty, empty, empty),
                        _series((f"measured [{unit}]", "#d0308f"), (f"setpoint [{unit}]", "#555")),
                        title=plot_title(k),
                        scales=X_SCALE,
                        aspect=2.0,
                        visible=False,
                    )
                )
            self.speed = gui.add_uplot(
                (empty, empty),
                _series(("speed [mm/s]", "#2070d0")),
                title="tangential speed",
                scales=X_SCALE,
                aspect=2.5,
            )
            self.tracking = gui.add_uplot(
                (empty, empty),
                _series(("error [°]", "#20a040")),
                title="tracking error",
                scales=X_SCALE,
                aspect=2.5,
            )
        self._shown: tuple[bool, ...] = (False,) * 6
        self._main_axis: int | None = None
        self.samples = 0  # how many samples were plotted (tests)

    @property
    def force(self) -> Any:
        """The plot of the largest force setpoint's axis (the first force plot if none)."""
        return self.forces[self._main_axis if self._main_axis is not None else 0]

    def clear(self) -> None:
        """A new task was loaded: no curve of the last one stays."""
        self._buf.clear()
        self._seen = self._shown = (False,) * 6
        self._main_axis = None
        empty = np.zeros(1)
        for plot in self.forces:
            plot.visible = False
            plot.data = (empty, empty, empty)
        self.none_forced.visible = True
        self.speed.data = (empty, empty)
        self.tracking.data = (empty, empty)

    def update(self, snap: Snapshot) -> None:
        t = float(snap.sim_time_s)
        if self._buf and t < self._buf[-1][T]:  # a new run started
            self._buf.clear()
            self._seen = (False,) * 6
        if self._buf and t == self._buf[-1][T]:
            return  # nothing new (idle, paused, done: the plots stay as the run left them)
        # every axis force-controlled at some point of this run keeps its plot, also after the
        # run ends on a move without force control (the retract)
        self._seen = tuple(a or bool(m) for a, m in zip(self._seen, snap.force_mask, strict=True))
        shown = self._seen
        if shown != self._shown:
            self._shown = shown
            for plot, visible in zip(self.forces, shown, strict=True):
                plot.visible = visible
            self.none_forced.visible = not any(shown)
        self._main_axis = force_axis(snap)
        self._buf.append(
            np.concatenate(
                [
                    [t],
                    snap.wrench_task,
                    snap.setpoint,
                    [float(snap.tangential_speed_m_s) * 1000.0, float(snap.tracking_error_deg)],
                ]
            )
        )
        a = np.array(self._buf).T
        w, sp = a[WRENCH], a[SETPOINT]
        for k, plot in enumerate(self.forces):
            if shown[k]:
                plot.data = (a[T], w[k], sp[k])
        self.speed.data = (a[T], a[SPEED])
        self.tracking.data = (a[T], a[TRACKING])
        self.samples += 1
