"""From the raw F/T reading to the contact wrench the tool exerts on the workpiece.

The sensor reads the wrench the flange side exerts on the tool side, at the sensor origin in sensor
axes. In free air that is the sensor bias plus the payload's weight (everything beyond the
measuring plane: compliance carrier and tool). The payload's mass and centre of mass come from the
tool description (on a real cell: from a load identification).

    w_contact = w_raw − bias − w_gravity(R_world_sensor)

is then the wrench the tool exerts on the environment, at the sensor origin, sensor axes.

A tare during a run (`retare`, at a contact-free moment: the offset drifts) does not replace the
bias at once: a step in the estimate would be a step in every force-controlled direction's
command. It moves the bias to the new value over `ramp_ticks` calls of `contact_wrench`.
"""

from __future__ import annotations

import numpy as np

GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])
_G = tuple(GRAVITY_WORLD.tolist())


class ContactWrenchEstimator:
    def __init__(self, payload_mass_kg: float, payload_com_in_sensor_m: np.ndarray) -> None:
        self.mass_kg = float(payload_mass_kg)
        self.com_m = np.asarray(payload_com_in_sensor_m, dtype=float)
        self._com = tuple(self.com_m.tolist())
        self.bias = np.zeros(6)
        self._bias = [0.0] * 6
        self.has_bias = False
        self._bias_step = np.zeros(6)
        self._ramp_left = 0

    def gravity_reading(self, R_world_sensor: np.ndarray) -> np.ndarray:
        """What the sensor reads for the payload alone: it holds the weight, −m g, at the COM."""
        return np.array(self._gravity_reading(R_world_sensor.tolist()))

    def _gravity_reading(self, R: list[list[float]]) -> list[float]:
        # f = −m Rᵀ g, m = c × f in plain floats (a dozen float operations cost less than one
        # numpy call; this runs every control tick)
        g0, g1, g2 = _G
        mk = -self.mass_kg
        f = [mk * (g0 * R[0][i] + g1 * R[1][i] + g2 * R[2][i]) for i in range(3)]
        c0, c1, c2 = self._com
        return [*f, c1 * f[2] - c2 * f[1], c2 * f[0] - c0 * f[2], c0 * f[1] - c1 * f[0]]

    def tare(self, wrench_raw: np.ndarray, R_world_sensor: np.ndarray) -> None:
        """Take the bias in free air (no contact): raw minus the payload's weight."""
        self.bias = wrench_raw - self.gravity_reading(R_world_sensor)
        self._bias = self.bias.tolist()
        self.has_bias = True
        self._ramp_left = 0

    def retare(self, wrench_raw: np.ndarray, R_world_sensor: np.ndarray, ramp_ticks: int) -> None:
        """Tare again in free air, the bias ramping to the new value over `ramp_ticks` ticks."""
        target = wrench_raw - self.gravity_reading(R_world_sensor)
        n = max(1, int(ramp_ticks))
        self._bias_step = (target - self.bias) / n
        self._ramp_left = n

    def contact_wrench(self, wrench_raw: np.ndarray, R_world_sensor: np.ndarray) -> np.ndarray:
        """(6,) wrench the tool exerts on the environment, at the sensor origin, sensor axes."""
        return np.array(self.contact_wrench_floats(wrench_raw.tolist(), R_world_sensor.tolist()))

    def contact_wrench_floats(
        self, wrench_raw: list[float], R_world_sensor: list[list[float]]
    ) -> list[float]:
        """`contact_wrench` on plain floats (the tick's form)."""
        if self._ramp_left > 0:
            self.bias = self.bias + self._bias_step
            self._bias = self.bias.tolist()
            self._ramp_left -= 1
        g = self._gravity_reading(R_world_sensor)
        b = self._bias
        return [r - b[i] - g[i] for i, r in enumerate(wrench_raw)]
