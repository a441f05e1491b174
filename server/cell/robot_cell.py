"""The plant interface: what the control loop may ask of a robot cell, simulated or real.

A real robot driver (KUKA RSI, ABB EGM, UR RTDE, ros2_control …) implements the same four calls:
read joint positions/velocities and the raw F/T sensor wrench, command joint velocities for the
next control period, and step (for a real cell: block until the next interpolation cycle).

What only a simulator has — ground truth of each period, the arms' clearance scan, the cutting
process — are optional capabilities (`truth()`, `clearance`, `process`): the loop and the metrics
ask for them and do without (measured figures, labelled so) when a cell has none.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from scenes.errors import DuetError

if TYPE_CHECKING:
    from server.cell.truth import Truth


class CellReading(NamedTuple):
    """One sample of everything a real controller can measure.

    time_s:           cell clock [s]
    q_rad:            (12,) joint positions, [tool_arm A1..A6, part_arm A1..A6]
    qd_rad_s:         (12,) joint velocities
    wrench_sensor:    (6,) raw F/T reading [f (N); m (N·m)] in the sensor frame, at the sensor
                      origin: the force the flange side exerts on the tool side (bias included)
    """

    time_s: float
    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    wrench_sensor: np.ndarray


class Collision(NamedTuple):
    """An unplanned contact the cell detected (a real robot: its collision detection)."""

    body_a: str
    body_b: str
    geom_a: str
    geom_b: str
    time_s: float


class CellLinkLost(DuetError, RuntimeError):
    """The link to a real cell broke (stale readings, a clock jump, a lost publisher): the run
    ends with outcome `link_lost`, zero velocity commanded."""


class RobotCell(ABC):
    """Two arms, one F/T sensor, joint-velocity commands every `control_period_s`.

    Simulator-only capabilities default to absent: `truth()` returns None, `clearance` (the arms'
    clearance monitor) and `process` (the cutting process) are None. `simulated`: the cell runs
    as fast as it is stepped and `reset` puts the arms anywhere at once (a simulator); False for
    a robot, whose `step` waits for its next cycle and whose `reset` is a real motion."""

    joint_names: tuple[str, ...]
    control_period_s: float
    simulated: bool = False
    clearance: Any = None
    process: Any = None

    @abstractmethod
    def read(self) -> CellReading:
        """The latest measurement."""

    @abstractmethod
    def command(self, qd_rad_s: np.ndarray) -> None:
        """Joint velocity command (12,) [rad/s] for the next control period."""

    @abstractmethod
    def step(self) -> None:
        """Advance one control period (a real driver waits for the next cycle)."""

    @abstractmethod
    def reset(self, q_rad: np.ndarray) -> None:
        """Bring the arms to q_rad at rest (a real cell: a point-to-point move)."""

    def cycle(self, qd_rad_s: np.ndarray) -> None:
        """One control cycle as a driver runs it: the command sent (`command`), the next period
        awaited (`step`)."""
        self.command(qd_rad_s)
        self.step()

    def latest(self) -> CellReading:
        """The latest measurement for a caller that only reads it, which a cell may hand out
        without a copy (`read` returns arrays the caller owns)."""
        return self.read()

    def collision(self) -> Collision | None:
        """The first unplanned contact, once the cell has detected one (it then holds still)."""
        return None

    def truth(self) -> Truth | None:
        """The last period's simulation ground truth; None on a cell that has none (a robot)."""
        return None

    def problems(self) -> list[str]:
        """What stops a run on this cell now, one line each (a robot's link: joints not found,
        readings stale, no wrench); empty when it can run."""
        return []

    def stop(self) -> None:
        """Command zero joint velocity now. Every end of a run calls it, errors included: a
        robot's velocity controller may hold the last command it was sent (ros2_control's
        forward_command_controller does)."""
        self.command(np.zeros(12))

    def close(self) -> None:
        """Release the cell (connections, threads); the arms are stopped first."""
        self.stop()
