"""A blocked tool: it stops moving along the tangent while commanded to, and the force rises.

The stylus sits behind a compliance, so when something stops the ball the arm goes on at the
commanded speed and only the deflection grows: the arm's own velocity does not show the stop.
The ball's — the contact point's, tool point minus F/K_c (`tracking.ContactPointFilter`) —
does. Its speed is measured over the last `WINDOW_S`:

    stalled  ⇔  |Δp_contact| / Δt  <  SPEED_FRACTION · |v_cmd,tangent|

While stalled the measured tangent is noise (a chord of sensor jitter) and the force direction
is the push against the obstacle, so tracking holds the frame (it must not turn the frame when
the tool is not moving). Pushing on at v against a stop raises the force at K_c·v (5 N/mm ×
20 mm/s = 100 N/s); the move ends `blocked` once it has been stalled for `HOLD_S` and the force
is above the setpoint by `RISE_FRACTION` of the way to the force limit — at 50 mm/s that is
reached ~0.1 s after the stop, ~0.1 s before the limit would trip.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

WINDOW_S = 0.05  # the contact point's speed is taken over this much history
SPEED_FRACTION = 0.25  # below this fraction of the commanded tangential speed: stalled
HOLD_S = 0.08  # stalled this long (with the force risen) → blocked
RISE_FRACTION = 0.25  # of the way from the normal setpoint to the force limit
MIN_COMMAND_M_S = 1e-3  # below 1 mm/s commanded there is no motion to miss


class StallState(NamedTuple):
    stalled: bool  # the tool is not moving as commanded: hold the frame
    blocked: bool  # stalled long enough with the force risen: end the move
    speed_m_s: float  # the contact point's measured speed


class StallDetector:
    def __init__(self, dt_s: float, *, force_setpoint_n: float, max_force_n: float) -> None:
        self.dt = dt_s
        self._n = max(2, round(WINDOW_S / dt_s))
        self._trail: deque[tuple[float, float, float]] = deque(maxlen=self._n + 1)
        self._force_bound_n = force_setpoint_n + RISE_FRACTION * (max_force_n - force_setpoint_n)
        self.stalled_s = 0.0

    def reset(self) -> None:
        """Out of contact: no contact point to follow."""
        self._trail.clear()
        self.stalled_s = 0.0

    def update(
        self, p_contact_wp_m: list[float], v_cmd_tangent_m_s: float, force_n: float
    ) -> StallState:
        trail = self._trail
        trail.append((p_contact_wp_m[0], p_contact_wp_m[1], p_contact_wp_m[2]))
        if len(trail) <= self._n:  # not enough history yet: it is moving as far as we know
            return StallState(False, False, math.nan)
        a, b = trail[0], trail[-1]
        speed = math.dist(a, b) / (self._n * self.dt)
        v_cmd = abs(v_cmd_tangent_m_s)
        stalled = v_cmd > MIN_COMMAND_M_S and speed < SPEED_FRACTION * v_cmd
        self.stalled_s = self.stalled_s + self.dt if stalled else 0.0
        blocked = self.stalled_s >= HOLD_S and force_n > self._force_bound_n
        return StallState(stalled, blocked, speed)
