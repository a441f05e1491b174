"""A point-to-point joint move at a safe speed, one velocity command per control period.

The path is a straight line in joint space with quintic time scaling (zero velocity and
acceleration at both ends), its duration set by the joint that has furthest to go so that no
joint exceeds `max_speed_rad_s` (a quintic's peak speed is 15/8 of its mean). A proportional
term on the measured joints keeps the arm on the path against the servo's lag. It is how a
robot is brought to a task's start (`Ros2Cell.reset`, the workbench's Move to start): the
simulated cell is simply set there instead.
"""

from __future__ import annotations

import numpy as np

SAFE_SPEED_RAD_S = np.deg2rad(10.0)  # a move the operator watches: 10 °/s at the fastest joint
_PATH_GAIN_PER_S = 5.0  # pulls the measured joints to the path (servo bandwidth ~150 rad/s)
ARRIVED_RAD = np.deg2rad(0.05)  # every joint this close to its goal: arrived


class JointMove:
    """From `q_start` to `q_goal` (12,) [rad]; `velocity(t, q)` is the command at time t [s]
    since the start, given the measured joints q."""

    def __init__(
        self,
        q_start: np.ndarray,
        q_goal: np.ndarray,
        *,
        max_speed_rad_s: float = SAFE_SPEED_RAD_S,
    ) -> None:
        if not max_speed_rad_s > 0:
            raise ValueError(f"max_speed_rad_s must be > 0, got {max_speed_rad_s}")
        self.q_start = np.array(q_start, dtype=float)
        self.q_goal = np.array(q_goal, dtype=float)
        self.delta = self.q_goal - self.q_start
        self.max_speed_rad_s = float(max_speed_rad_s)
        self.duration_s = 15.0 / 8.0 * float(np.max(np.abs(self.delta))) / self.max_speed_rad_s

    def path(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) on the path at t [s]."""
        if self.duration_s <= 0.0 or t_s >= self.duration_s:
            return self.q_goal.copy(), np.zeros_like(self.q_goal)
        tau = max(0.0, t_s) / self.duration_s
        s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / self.duration_s
        return self.q_start + s * self.delta, ds * self.delta

    def velocity(self, t_s: float, q_meas: np.ndarray) -> np.ndarray:
        """(12,) the command: the path's velocity plus a pull to the path, within the speed."""
        q_ref, qd_ref = self.path(t_s)
        qd = qd_ref + _PATH_GAIN_PER_S * (q_ref - q_meas)
        return np.clip(qd, -self.max_speed_rad_s, self.max_speed_rad_s)

    def arrived(self, t_s: float, q_meas: np.ndarray) -> bool:
        return t_s >= self.duration_s and bool(np.max(np.abs(self.q_goal - q_meas)) <= ARRIVED_RAD)


def farthest_joint(q: np.ndarray, q_goal: np.ndarray, names: tuple[str, ...]) -> tuple[str, float]:
    """(name, |Δ| [rad]) of the joint furthest from its goal."""
    k = int(np.argmax(np.abs(np.asarray(q_goal) - np.asarray(q))))
    return names[k], float(abs(q_goal[k] - q[k]))
