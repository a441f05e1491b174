"""Feed adaptation for deburring: keep the force that resists the feed at its setpoint.

With a burr of section A the cutting force is F = c·A·v (c = u/(ω r)), so at a fixed burr the
normalised law v ← v·(1 + γ·dt·(F_d − F)/F_d) linearises to δv̇ = −γ·δv: a first-order loop at
rate γ whatever the burr size (a fixed-gain law on F − F_d would be c·A times faster where the
burr is large). The force is low-passed (sensor noise, tooth-passing ripple), the feed limited
to [v_min, v_max] and its change to a_max·dt per tick. With the loop's delays (filter, servo,
the arms' response ≈ 50 ms in all) γ ≈ 3/s keeps γ·τ ≈ 0.15, well damped.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from task_library.schema import FeedAdaptationSpec

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


class FeedSettings(NamedTuple):
    """The feed law of a move in SI (`FeedAdaptationSpec` in the preset's units)."""

    axis: int  # 0..2, a velocity-controlled translation of the task frame
    cutting_force_n: float  # F_d
    gain_per_s: float  # γ
    min_feed_m_s: float
    max_feed_m_s: float
    max_feed_accel_m_s2: float
    filter_s: float  # time constant of the force low-pass

    @staticmethod
    def from_spec(spec: FeedAdaptationSpec) -> FeedSettings:
        return FeedSettings(
            axis=AXIS_INDEX[spec.axis],
            cutting_force_n=spec.cutting_force_n,
            gain_per_s=spec.gain_per_s,
            min_feed_m_s=spec.min_feed_mm_s / 1000.0,
            max_feed_m_s=spec.max_feed_mm_s / 1000.0,
            max_feed_accel_m_s2=spec.max_feed_accel_mm_s2 / 1000.0,
            filter_s=spec.filter_ms / 1000.0,
        )


class FeedAdapter:
    """The feed law's state lives in one array (`state`) that the compiled `feed_update` advances
    (the tick runs it inside its compiled pass); the attributes below read it."""

    def __init__(
        self, settings: FeedSettings | FeedAdaptationSpec, initial_feed_m_s: float, dt_s: float
    ) -> None:
        s = settings if isinstance(settings, FeedSettings) else FeedSettings.from_spec(settings)
        self.axis = s.axis
        self.sign = -1.0 if initial_feed_m_s < 0 else 1.0
        self.v_min = s.min_feed_m_s
        self.v_max = s.max_feed_m_s
        self.f_set = s.cutting_force_n
        feed = min(max(abs(initial_feed_m_s), self.v_min), self.v_max)
        # the feed [m/s] and the filtered force resisting it [N], then the law's constants
        self.state = np.array([
            feed, 0.0, s.axis, self.sign, self.v_min, self.v_max, self.f_set,
            s.gain_per_s * dt_s / s.cutting_force_n, s.max_feed_accel_m_s2 * dt_s,
            dt_s / (s.filter_s + dt_s),
        ])  # fmt: skip

    feed_m_s = property(lambda self: float(self.state[0]))
    force_n = property(lambda self: float(self.state[1]))  # filtered force resisting the feed

    def update(self, force_along_feed_n: float) -> float:
        """Force the tool exerts along its feed direction [N] → signed feed velocity [m/s]."""
        return feed_update(self.state, force_along_feed_n)


@numba.njit(cache=True)
def feed_update(state, force_along_feed_n):
    """`FeedAdapter.update` on its state (feed, force, axis, sign, v_min, v_max, F_d, γ·dt/F_d,
    a_max·dt, the filter's α)."""
    v, force, _, sign, v_min, v_max, f_set, k, dv_max, alpha = state
    force += alpha * (force_along_feed_n - force)
    dv = min(max(v * k * (f_set - force), -dv_max), dv_max)
    state[0] = min(max(v + dv, v_min), v_max)
    state[1] = force
    return sign * state[0]
