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

The `*_into` forms are compiled (numba): the tick runs them on its arrays; the list forms are
the same law for a reader and for the tests.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np


def hybrid_twist(
    velocity_part: list[float],
    force_gain: list[float],
    setpoint: list[float],
    wrench_task: list[float],
    speed_override: float,
) -> list[float]:
    """t_cmd (6 floats) [m/s, rad/s] in task axes, before clamps and tracking."""
    out = np.empty(6)
    hybrid_twist_into(
        *(np.asarray(a, dtype=float) for a in (velocity_part, force_gain, setpoint, wrench_task)),
        speed_override, out,
    )  # fmt: skip
    return out.tolist()


def clamp_norm3(v: list[float], limit: float) -> list[float]:
    """v scaled down (same direction) so that ‖v‖ ≤ limit."""
    a = np.array(v, dtype=float)
    clamp_norm3_into(a, limit)
    return a.tolist()


class SpinSplit(NamedTuple):
    omega_arm: list[float]  # rotation the arms make, task axes [rad/s]
    spin_rate_rad_s: float  # rotation the task frame makes about the tool's axis


def split_spin(omega: list[float], z_tool: tuple[float, float, float]) -> SpinSplit:
    """ω = ω_arm + ψ̇ ẑ_tool with ω_arm ⟂ ẑ_tool (ẑ_tool: unit tool axis in task axes)."""
    arm = np.empty(3)
    rate = split_spin_into(np.asarray(omega, dtype=float), np.asarray(z_tool, dtype=float), arm)
    return SpinSplit(arm.tolist(), rate)


@numba.njit(cache=True)
def hybrid_twist_into(velocity_part, force_gain, setpoint, wrench_task, speed_override, out):
    """out (6,) = S t_d · override + (I − S) K_f K_c⁻¹ (w_d − w_m), per direction."""
    for i in range(6):
        out[i] = velocity_part[i] * speed_override + force_gain[i] * (setpoint[i] - wrench_task[i])


@numba.njit(cache=True)
def clamp_norm3_into(v, limit):
    """v (3,) scaled down in place (same direction) so that ‖v‖ ≤ limit."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n > limit:
        s = limit / n
        v[0], v[1], v[2] = v[0] * s, v[1] * s, v[2] * s


@numba.njit(cache=True)
def split_spin_into(omega, z_tool, omega_arm):
    """omega_arm (3,) = ω − ψ̇ ẑ_tool; returns ψ̇ = ω · ẑ_tool."""
    rate = omega[0] * z_tool[0] + omega[1] * z_tool[1] + omega[2] * z_tool[2]
    for i in range(3):
        omega_arm[i] = omega[i] - rate * z_tool[i] if rate else omega[i]
    return rate


@numba.njit(cache=True)
def world_twist_into(t_cmd, max_speed, max_rate, on_tool, z_tool, R_world_task, t_world):
    """The commanded twist t_cmd (6,) [v; ω], task axes, clamped in place to the speed and rate
    limits; the frame's spin taken out of ω on a tool frame (`split_spin_into`); the rest into
    world axes, t_world (6,) = [R v; R ω_arm]. Returns the spin rate ψ̇ [rad/s]."""
    v, w = t_cmd[:3], t_cmd[3:]
    clamp_norm3_into(v, max_speed)
    clamp_norm3_into(w, max_rate)
    w_arm = w.copy()
    rate = split_spin_into(w, z_tool, w_arm) if on_tool else 0.0
    R = R_world_task
    for i in range(3):
        t_world[i] = R[i, 0] * v[0] + R[i, 1] * v[1] + R[i, 2] * v[2]
        t_world[3 + i] = R[i, 0] * w_arm[0] + R[i, 1] * w_arm[1] + R[i, 2] * w_arm[2]
    return rate
