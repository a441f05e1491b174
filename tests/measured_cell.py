"""A cell that gives only what a robot gives: the simulated plant behind `RobotCell`'s calls,
without its truth, clearance scan or cutting process (the capabilities only a simulator has)."""

from __future__ import annotations

import numpy as np

from server.cell.mujoco_cell import MujocoCell
from server.cell.robot_cell import CellLinkLost, CellReading, Collision, RobotCell


class MeasuredOnlyCell(RobotCell):
    """`plant`'s measurements and commands, nothing else. `link_lost_after`: the period count
    after which every cycle raises `CellLinkLost` (a driver whose readings went stale)."""

    def __init__(self, plant: MujocoCell, *, link_lost_after: int | None = None) -> None:
        self.plant = plant
        self.joint_names = plant.joint_names
        self.control_period_s = plant.control_period_s
        self.link_lost_after = link_lost_after
        self.periods = 0
        self.commands: list[np.ndarray] = []  # every command sent, stops included

    def read(self) -> CellReading:
        return self.plant.read()

    def latest(self) -> CellReading:
        return self.plant.latest()

    def command(self, qd_rad_s: np.ndarray) -> None:
        self.commands.append(np.array(qd_rad_s, dtype=float))
        self.plant.command(qd_rad_s)

    def step(self) -> None:
        if self.link_lost_after is not None and self.periods >= self.link_lost_after:
            raise CellLinkLost(f"joint states older than two periods after period {self.periods}")
        self.periods += 1
        self.plant.step()

    def cycle(self, qd_rad_s: np.ndarray) -> None:
        self.command(qd_rad_s)
        self.step()

    def reset(self, q_rad: np.ndarray) -> None:
        self.plant.reset(q_rad)

    def collision(self) -> Collision | None:
        return self.plant.collision()
