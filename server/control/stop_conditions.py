"""Stop conditions of a move: one type per kind, checked exhaustively.

A move ends `completed` when its conditions hold (`any` or `all` of them, as the preset says).
Each kind is a small frozen value in SI units; `is_met` decides it from what a real controller
measures (force magnitude, contact, the move's progress), never from the seam.

Progress (`MoveProgress`) is the measured motion of the task frame relative to the workpiece:
distance travelled by its origin along the move's velocity-controlled directions (what the move
commands; along a force-controlled one the tool only follows the part) and angle turned by its
axes (tool rotation plus frame spin), integrated from the measured twist each tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, NamedTuple, assert_never

from task_library.schema import StopSpec

# `closed_loop` arms after the frame has turned this much ...
CLOSED_LOOP_ARM_RAD = math.radians(270.0)
# ... and its start point is taken this far into the move, once the contact force has built up
# (the compliance deflects and the ball settles into a corner in the first millimetres)
CLOSED_LOOP_START_M = 0.010
# The closed loop ends at the closest return to the start point within this radius ...
CLOSED_LOOP_RADIUS_M = 0.005
# ... detected one tick after it (the distance grows again by more than this) or at once when
# the start point is hit this closely
CLOSED_LOOP_GROWTH_M = 1e-5
CLOSED_LOOP_HIT_M = 2e-4


@dataclass(frozen=True)
class ForceAbove:
    force_n: float

    @property
    def reason(self) -> str:
        return f"force above {self.force_n} N"


@dataclass(frozen=True)
class ForceBelow:
    force_n: float

    @property
    def reason(self) -> str:
        return f"force below {self.force_n} N"


@dataclass(frozen=True)
class DistanceTravelled:
    distance_m: float

    @property
    def reason(self) -> str:
        return f"{round(self.distance_m * 1000.0, 6)} mm travelled"


@dataclass(frozen=True)
class AngleTurned:
    angle_rad: float

    @property
    def reason(self) -> str:
        return f"turned {round(math.degrees(self.angle_rad), 6)}°"


@dataclass(frozen=True)
class ClosedLoop:
    @property
    def reason(self) -> str:
        return "back at the start after a closed loop"


@dataclass(frozen=True)
class TimeElapsed:
    time_s: float

    @property
    def reason(self) -> str:
        return f"{self.time_s} s elapsed"


@dataclass(frozen=True)
class ContactLost:
    @property
    def reason(self) -> str:
        return "contact lost"


StopCondition = (
    ForceAbove
    | ForceBelow
    | DistanceTravelled
    | AngleTurned
    | ClosedLoop
    | TimeElapsed
    | ContactLost
)


# a condition decided from the tick's measurements: (force [N], contact, progress, the task
# origin in the workpiece frame [m]) → met
Predicate = Callable[[float, bool, "MoveProgress", tuple[float, float, float]], bool]


@dataclass(frozen=True)
class StopRule:
    conditions: tuple[StopCondition, ...]
    combine: Literal["any", "all"]
    max_duration_s: float  # beyond this the move ends `timeout`
    # each condition's `predicate`, its kind decided once (not at every tick)
    tests: tuple[Predicate, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "tests", tuple(predicate(c) for c in self.conditions))


def compile_stop(stop: StopSpec, max_duration_s: float) -> StopRule:
    """The preset's stop table in SI, in a fixed order (the order of the reasons it prints)."""
    conds: list[StopCondition] = []
    if stop.force_above_n is not None:
        conds.append(ForceAbove(stop.force_above_n))
    if stop.force_below_n is not None:
        conds.append(ForceBelow(stop.force_below_n))
    if stop.distance_mm is not None:
        conds.append(DistanceTravelled(stop.distance_mm / 1000.0))
    if stop.angle_deg is not None:
        conds.append(AngleTurned(math.radians(stop.angle_deg)))
    if stop.closed_loop:
        conds.append(ClosedLoop())
    if stop.time_s is not None:
        conds.append(TimeElapsed(stop.time_s))
    if stop.contact_lost:
        conds.append(ContactLost())
    return StopRule(tuple(conds), stop.combine, max_duration_s)


@dataclass
class MoveProgress:
    """What the move has done so far, measured (the loop's single writer owns it)."""

    time_s: float = 0.0
    distance_m: float = 0.0
    angle_rad: float = 0.0
    loop_start_wp_m: tuple[float, float, float] | None = None  # closed loop: start point
    closest_return_m: float = math.inf


def advance(progress: MoveProgress, speed_m_s: float, turn_rate_rad_s: float, dt: float) -> None:
    """Integrate one tick of measured motion of the task frame on the workpiece: its speed along
    the move's travel axes (`move.travel_axes`) and |ω|."""
    progress.distance_m += speed_m_s * dt
    progress.angle_rad += turn_rate_rad_s * dt


def closed_loop_met(progress: MoveProgress, p_task_wp: tuple[float, float, float]) -> bool:
    """True one tick after the task origin's closest return to its start point (workpiece frame),
    once the frame has turned `CLOSED_LOOP_ARM_RAD`. Records the start point and the closest
    return in `progress`."""
    if progress.loop_start_wp_m is None and progress.distance_m >= CLOSED_LOOP_START_M:
        progress.loop_start_wp_m = p_task_wp
    start = progress.loop_start_wp_m
    if start is None or progress.angle_rad < CLOSED_LOOP_ARM_RAD:
        return False
    d = math.dist(p_task_wp, start)
    if d >= CLOSED_LOOP_RADIUS_M:
        return False
    met = d > progress.closest_return_m + CLOSED_LOOP_GROWTH_M or d < CLOSED_LOOP_HIT_M
    progress.closest_return_m = min(progress.closest_return_m, d)
    return met


def predicate(cond: StopCondition) -> Predicate:
    """The condition as a function of the tick's measurements (`Predicate`)."""
    match cond:
        case ForceAbove(force_n=limit):
            return lambda force_n, contact, progress, p: force_n > limit
        case ForceBelow(force_n=limit):
            return lambda force_n, contact, progress, p: force_n < limit
        case DistanceTravelled(distance_m=d):
            return lambda force_n, contact, progress, p: progress.distance_m >= d
        case AngleTurned(angle_rad=a):
            return lambda force_n, contact, progress, p: progress.angle_rad >= a
        case ClosedLoop():
            return lambda force_n, contact, progress, p: closed_loop_met(progress, p)
        case TimeElapsed(time_s=t):
            return lambda force_n, contact, progress, p: progress.time_s >= t
        case ContactLost():
            return lambda force_n, contact, progress, p: not contact
        case _:
            assert_never(cond)


def is_met(
    cond: StopCondition,
    *,
    force_n: float,
    contact: bool,
    progress: MoveProgress,
    p_task_wp: tuple[float, float, float],
) -> bool:
    return predicate(cond)(force_n, contact, progress, p_task_wp)


class StopCheck(NamedTuple):
    outcome: Literal["completed", "timeout"] | None
    reason: str


def check_stop(
    rule: StopRule,
    *,
    force_n: float,
    contact: bool,
    progress: MoveProgress,
    p_task_wp: tuple[float, float, float],
    dt: float,
) -> StopCheck:
    """`completed` with the reasons met, `timeout` when the next tick would pass the move's
    time limit, else no outcome. Every condition is evaluated (the closed loop keeps state)."""
    met = [test(force_n, contact, progress, p_task_wp) for test in rule.tests]
    if any(met) if rule.combine == "any" else all(met):
        return StopCheck(
            "completed",
            "; ".join(c.reason for c, ok in zip(rule.conditions, met, strict=True) if ok),
        )
    if progress.time_s + dt > rule.max_duration_s:
        return StopCheck("timeout", f"no stop condition met within {rule.max_duration_s} s")
    return StopCheck(None, "")
