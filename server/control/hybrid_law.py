"""The hybrid law of the task frame formalism, per direction, in task axes.

    t_cmd = S t_d · override + (I − S) K_f K_c⁻¹ (w_d − w_m)

S selects the velocity-controlled directions; `CompiledMove` folds S t_d into `velocity_part`
and (I − S) K_f K_c⁻¹ into `force_gain`, so the law is one expression over the six directions.
The speed override (< 1 on contours tighter than the frame may turn) scales the velocity part
only: the force loop keeps its bandwidth. Deburring replaces the feed direction's velocity by
the feed law's (`feed.FeedAdapter`). The commanded translation is then clamped to the move's
speed limit, the rotation (tracking included) to its rate limit, both keeping the direction.

The tools are axisymmetric (ball stylus, burr): turning one about its own axis changes nothing
at the contact. `split_spin` therefore takes the component of the commanded rotation about the
tool's axis out of the arm's twist and gives it to the frame (a turn ψ of the task frame on the
tool): a 2-D contour needs no A6 winding.

Plain floats on purpose: on 3- and 6-vectors a Python float operation costs ~0.05 µs, a numpy
call ~1 µs, and this runs every tick.
"""

from __future__ import annotations

import math
from typing import NamedTuple


def hybrid_twist(
    velocity_part: list[float],
    force_gain: list[float],
    setpoint: list[float],
    wrench_task: list[float],
    speed_override: float,
) -> list[float]:
    """t_cmd (6 floats) [m/s, rad/s] in task axes, before clamps and tracking."""
    return [
        v * speed_override + k * (s - w)
        for v, k, s, w in zip(velocity_part, force_gain, setpoint, wrench_task, strict=True)
    ]


def clamp_norm3(v: list[float], limit: float) -> list[float]:
    """v scaled down (same direction) so that ‖v‖ ≤ limit."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n > limit:
        s = limit / n
        return [v[0] * s, v[1] * s, v[2] * s]
    return v


class SpinSplit(NamedTuple):
    omega_arm: list[float]  # rotation the arms make, task axes [rad/s]
    spin_rate_rad_s: float  # rotation the task frame makes about the tool's axis


def split_spin(omega: list[float], z_tool: tuple[float, float, float]) -> SpinSplit:
    """ω = ω_arm + ψ̇ ẑ_tool with ω_arm ⟂ ẑ_tool (ẑ_tool: unit tool axis in task axes)."""
    rate = omega[0] * z_tool[0] + omega[1] * z_tool[1] + omega[2] * z_tool[2]
    if not rate:
        return SpinSplit(omega, 0.0)
    return SpinSplit([omega[i] - rate * z_tool[i] for i in range(3)], rate)
