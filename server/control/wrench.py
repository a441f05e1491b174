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

import numba
import numpy as np

GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])


@numba.njit(cache=True)
def gravity_reading_into(mass_kg, com, R_world_sensor, out):
    """out (6,): what the sensor reads for the payload alone — it holds the weight −m g at the
    centre of mass com (3,): f = −m Rᵀ g, m = com × f."""
    g = -9.81  # GRAVITY_WORLD's z (the other two are 0)
    for i in range(3):
        out[i] = -mass_kg * (g * R_world_sensor[2, i])
    out[3] = com[1] * out[2] - com[2] * out[1]
    out[4] = com[2] * out[0] - com[0] * out[2]
    out[5] = com[0] * out[1] - com[1] * out[0]


@numba.njit(cache=True)
def contact_wrench_into(wrench_raw, bias, mass_kg, com, R_world_sensor, out):
    """out (6,) = raw − bias − the payload's reading: the tool's wrench on the environment at the
    sensor origin, sensor axes."""
    gravity_reading_into(mass_kg, com, R_world_sensor, out)
    for i in range(6):
        out[i] = wrench_raw[i] - bias[i] - out[i]


class ContactWrenchEstimator:
    def __init__(self, payload_mass_kg: float, payload_com_in_sensor_m: np.ndarray) -> None:
        self.mass_kg = float(payload_mass_kg)
        self.com_m = np.asarray(payload_com_in_sensor_m, dtype=float)
        self.bias = np.zeros(6)
        self.has_bias = False
        self._bias_step = np.zeros(6)
        self._ramp_left = 0

    def gravity_reading(self, R_world_sensor: np.ndarray) -> np.ndarray:
        """What the sensor reads for the payload alone: it holds the weight, −m g, at the COM."""
        out = np.empty(6)
        gravity_reading_into(self.mass_kg, self.com_m, np.asarray(R_world_sensor, float), out)
        return out

    def tare(self, wrench_raw: np.ndarray, R_world_sensor: np.ndarray) -> None:
        """Take the bias in free air (no contact): raw minus the payload's weight."""
        self.bias = wrench_raw - self.gravity_reading(R_world_sensor)
        self.has_bias = True
        self._ramp_left = 0

    def retare(self, wrench_raw: np.ndarray, R_world_sensor: np.ndarray, ramp_ticks: int) -> None:
        """Tare again in free air, the bias ramping to the new value over `ramp_ticks` ticks."""
        target = wrench_raw - self.gravity_reading(R_world_sensor)
        n = max(1, int(ramp_ticks))
        self._bias_step = (target - self.bias) / n
        self._ramp_left = n

    def tick_bias(self) -> np.ndarray:
        """(6,) the bias of this tick: one step further along a retare's ramp, if one runs."""
        if self._ramp_left > 0:
            self.bias = self.bias + self._bias_step
            self._ramp_left -= 1
        return self.bias

    def contact_wrench(self, wrench_raw: np.ndarray, R_world_sensor: np.ndarray) -> np.ndarray:
        """(6,) wrench the tool exerts on the environment, at the sensor origin, sensor axes."""
        out = np.empty(6)
        contact_wrench_into(
            np.asarray(wrench_raw, float), self.tick_bias(), self.mass_kg, self.com_m,
            np.asarray(R_world_sensor, float), out,
        )  # fmt: skip
        return out
