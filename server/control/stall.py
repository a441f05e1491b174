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
from typing import NamedTuple

import numba
import numpy as np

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
    """The contact point's trail over `WINDOW_S` and the time stalled, in arrays that one
    compiled pass (`stall_update`) updates in place."""

    def __init__(self, dt_s: float, *, force_setpoint_n: float, max_force_n: float) -> None:
        self.dt = dt_s
        n = max(2, round(WINDOW_S / dt_s))
        bound = force_setpoint_n + RISE_FRACTION * (max_force_n - force_setpoint_n)
        self.consts = np.array([float(n), dt_s, bound])  # window (ticks), dt, force bound
        self.trail = np.zeros((n + 1, 3))  # a ring of the last n + 1 contact points
        self.state = np.zeros(3)  # points held, index of the oldest, time stalled [s]

    def reset(self) -> None:
        """Out of contact: no contact point to follow."""
        self.state[:] = 0.0

    def update(
        self, p_contact_wp_m: np.ndarray, v_cmd_tangent_m_s: float, force_n: float
    ) -> StallState:
        out = np.empty(3)
        stall_update(
            self.trail, self.state, self.consts, np.asarray(p_contact_wp_m, dtype=float),
            v_cmd_tangent_m_s, force_n, out,
        )  # fmt: skip
        return StallState(bool(out[0]), bool(out[1]), float(out[2]))


@numba.njit(cache=True)
def stall_update(trail, state, consts, p, v_cmd_tangent_m_s, force_n, out):
    """One tick of `StallDetector`: out = (stalled, blocked, the contact point's speed (NaN
    while the window fills)); trail and state in place."""
    n, dt, force_bound = int(consts[0]), consts[1], consts[2]
    cap = trail.shape[0]  # n + 1
    held, oldest = int(state[0]), int(state[1])
    if held < cap:
        j = (oldest + held) % cap
        held += 1
    else:  # full: the newest replaces the oldest
        j = oldest
        oldest = (oldest + 1) % cap
    trail[j, 0], trail[j, 1], trail[j, 2] = p[0], p[1], p[2]
    state[0], state[1] = held, oldest
    if held <= n:  # not enough history yet: it is moving as far as we know
        out[0], out[1], out[2] = 0.0, 0.0, math.nan
        return
    a, b = trail[oldest], trail[j]
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    speed = math.sqrt(dx * dx + dy * dy + dz * dz) / (n * dt)
    v_cmd = abs(v_cmd_tangent_m_s)
    stalled = v_cmd > MIN_COMMAND_M_S and speed < SPEED_FRACTION * v_cmd
    state[2] = state[2] + dt if stalled else 0.0
    blocked = state[2] >= HOLD_S and force_n > force_bound
    out[0], out[1], out[2] = 1.0 if stalled else 0.0, 1.0 if blocked else 0.0, speed
