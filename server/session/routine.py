"""What the cell routines (base calibration, payload identification) share: stepping their cell.

A routine is the single writer of its own simulated cell, apart from the live session's. Each
control period it commands joint velocities, steps the cell, stops on an unplanned contact (the
cell's collision detection, as on a real robot) and calls `on_tick` — where the workbench's
runner publishes a view and paces the routine to real time (`routine_runner.py`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from server.cell.robot_cell import CellReading, RobotCell

_ZERO12 = np.zeros(12)
_ZERO12.setflags(write=False)


class CellRoutine:
    """Base of a routine on its own cell; `collision_error` is the exception a contact raises."""

    collision_error: type[Exception] = RuntimeError

    def __init__(self, cell: RobotCell, on_tick: Callable[[], None] | None = None) -> None:
        self.cell = cell
        self.dt = cell.control_period_s
        self.on_tick = on_tick
        self.doing = ""  # what the routine is doing now, for the collision message

    def _step(self, qd: np.ndarray) -> None:
        """One control period; an unplanned contact (the cell brakes the arms) raises."""
        self.cell.command(qd)
        self.cell.step()
        hit = self.cell.collision()
        if hit is not None:  # the cell has braked the arms already
            raise self.collision_error(
                f"{self.doing + ': ' if self.doing else ''}collision: {hit.body_a} ({hit.geom_a}) "
                f"touched {hit.body_b} ({hit.geom_b})"
            )
        if self.on_tick is not None:
            self.on_tick()

    def _hold(self, seconds: float) -> list[CellReading]:
        """Command rest for `seconds` (at least one period); the readings of each period."""
        readings = []
        for _ in range(max(1, round(seconds / self.dt))):
            self._step(_ZERO12)
            readings.append(self.cell.read())
        return readings
