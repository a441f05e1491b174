"""Stop conditions of a move: one type per kind, checked exhaustively.

A move ends `completed` when its conditions hold (`any` or `all` of them, as the preset says).
Each kind is a small frozen value in SI units; `is_met` decides it from what a real controller
measures (force magnitude, contact, the move's progress), never from the seam. The decision is
compiled (`conditions_met_into`, `rule_verdict`: the tick's pass runs it): each condition is
taken once per rule to its kind's code and value (`kind_code`, the exhaustive match), and the
progress, the closed loop's state included, lives in one array (`MoveProgress.state`).

Progress (`MoveProgress`) is the measured motion of the task frame relative to the workpiece:
distance travelled by its origin along the move's velocity-controlled directions (what the move
commands; along a force-controlled one the tool only follows the part) and angle turned by its
axes (tool rotation plus frame spin), integrated from the measured twist each tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple, assert_never

import numba
import numpy as np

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


# the kinds as the compiled evaluation takes them (`kind_code`)
_FORCE_ABOVE, _FORCE_BELOW, _DISTANCE, _ANGLE, _CLOSED_LOOP, _TIME, _CONTACT_LOST = range(7)


def kind_code(cond: StopCondition) -> tuple[int, float]:
    """(kind, its value in SI): the condition as `conditions_met_into` decides it."""
    match cond:
        case ForceAbove(force_n=limit):
            return _FORCE_ABOVE, limit
        case ForceBelow(force_n=limit):
            return _FORCE_BELOW, limit
        case DistanceTravelled(distance_m=d):
            return _DISTANCE, d
        case AngleTurned(angle_rad=a):
            return _ANGLE, a
        case ClosedLoop():
            return _CLOSED_LOOP, 0.0
        case TimeElapsed(time_s=t):
            return _TIME, t
        case ContactLost():
            return _CONTACT_LOST, 0.0
        case _:
            assert_never(cond)


@dataclass(frozen=True)
class StopRule:
    conditions: tuple[StopCondition, ...]
    combine: Literal["any", "all"]
    max_duration_s: float  # beyond this the move ends `timeout`
    # the conditions' `kind_code`s, decided once (the tick's compiled pass reads them)
    kinds: np.ndarray = field(init=False, repr=False, compare=False)
    values: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        codes = [kind_code(c) for c in self.conditions]
        object.__setattr__(self, "kinds", np.array([k for k, _ in codes], dtype=np.int64))
        object.__setattr__(self, "values", np.array([v for _, v in codes], dtype=float))

    def reasons(self, met: np.ndarray) -> str:
        """The met conditions' reasons, in the rule's order."""
        return "; ".join(c.reason for c, ok in zip(self.conditions, met, strict=True) if ok)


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


# `MoveProgress.state`'s layout
_T, _DIST, _ANGLE_TURNED, _HAS_START, _START, _CLOSEST = 0, 1, 2, 3, 4, 7


class MoveProgress:
    """What the move has done so far, measured (the loop's single writer owns it). Its values
    live in one array (`state`) that the compiled evaluation (`conditions_met_into`) and the
    tick's pass edit in place; the attributes read it."""

    def __init__(self, time_s: float = 0.0, distance_m: float = 0.0, angle_rad: float = 0.0):
        # time [s], distance [m], angle [rad], closed loop: start point taken?, the start
        # point in the workpiece frame (3) [m], the closest return to it [m]
        self.state = np.array([time_s, distance_m, angle_rad, 0.0, 0.0, 0.0, 0.0, math.inf])

    time_s = property(
        lambda self: float(self.state[_T]), lambda self, v: self.state.__setitem__(_T, v)
    )
    distance_m = property(
        lambda self: float(self.state[_DIST]), lambda self, v: self.state.__setitem__(_DIST, v)
    )
    angle_rad = property(
        lambda self: float(self.state[_ANGLE_TURNED]),
        lambda self, v: self.state.__setitem__(_ANGLE_TURNED, v),
    )
    closest_return_m = property(lambda self: float(self.state[_CLOSEST]))

    @property
    def loop_start_wp_m(self) -> tuple[float, float, float] | None:
        """The closed loop's start point (workpiece frame), once taken."""
        return tuple(self.state[_START : _START + 3].tolist()) if self.state[_HAS_START] else None


def advance(progress: MoveProgress, speed_m_s: float, turn_rate_rad_s: float, dt: float) -> None:
    """Integrate one tick of measured motion of the task frame on the workpiece: its speed along
    the move's travel axes (`move.travel_axes`) and |ω|."""
    advance_into(progress.state, speed_m_s, turn_rate_rad_s, dt)


@numba.njit(cache=True)
def advance_into(state, speed_m_s, turn_rate_rad_s, dt):
    state[_DIST] += speed_m_s * dt
    state[_ANGLE_TURNED] += turn_rate_rad_s * dt


def closed_loop_met(progress: MoveProgress, p_task_wp: tuple[float, float, float]) -> bool:
    """True one tick after the task origin's closest return to its start point (workpiece frame),
    once the frame has turned `CLOSED_LOOP_ARM_RAD`. Records the start point and the closest
    return in `progress`."""
    return _closed_loop_into(progress.state, np.asarray(p_task_wp, dtype=float))


@numba.njit(cache=True)
def _closed_loop_into(state, p):
    if state[_HAS_START] == 0.0 and state[_DIST] >= CLOSED_LOOP_START_M:
        state[_HAS_START] = 1.0
        state[_START : _START + 3] = p
    if state[_HAS_START] == 0.0 or state[_ANGLE_TURNED] < CLOSED_LOOP_ARM_RAD:
        return False
    d = math.sqrt(
        (p[0] - state[_START]) ** 2 + (p[1] - state[_START + 1]) ** 2
        + (p[2] - state[_START + 2]) ** 2
    )  # fmt: skip
    if d >= CLOSED_LOOP_RADIUS_M:
        return False
    met = d > state[_CLOSEST] + CLOSED_LOOP_GROWTH_M or d < CLOSED_LOOP_HIT_M
    state[_CLOSEST] = min(state[_CLOSEST], d)
    return met


@numba.njit(cache=True)
def conditions_met_into(kinds, values, force_n, contact, state, p, met):
    """met (n,): each condition (`kind_code`) decided from the tick's force [N], contact, the
    progress `state` and the task origin p (3,) in the workpiece frame [m]; every condition is
    evaluated (the closed loop keeps state)."""
    for i in range(kinds.shape[0]):
        kind, value = kinds[i], values[i]
        if kind == _FORCE_ABOVE:
            met[i] = force_n > value
        elif kind == _FORCE_BELOW:
            met[i] = force_n < value
        elif kind == _DISTANCE:
            met[i] = state[_DIST] >= value
        elif kind == _ANGLE:
            met[i] = state[_ANGLE_TURNED] >= value
        elif kind == _CLOSED_LOOP:
            met[i] = _closed_loop_into(state, p)
        elif kind == _TIME:
            met[i] = state[_T] >= value
        else:  # _CONTACT_LOST
            met[i] = not contact


STOP_NONE, STOP_COMPLETED, STOP_TIMEOUT = 0, 1, 2  # `rule_verdict`'s codes


@numba.njit(cache=True)
def rule_verdict(kinds, values, combine_all, max_duration_s, force_n, contact, state, p, dt, met):
    """`check_stop`'s outcome as a code: STOP_COMPLETED (met (n,) says which), STOP_TIMEOUT
    when the next tick would pass the time limit, else STOP_NONE."""
    conditions_met_into(kinds, values, force_n, contact, state, p, met)
    done = combine_all
    for i in range(met.shape[0]):
        done = (done and met[i]) if combine_all else (done or met[i])
    if done:
        return STOP_COMPLETED
    if state[_T] + dt > max_duration_s:
        return STOP_TIMEOUT
    return STOP_NONE


def is_met(
    cond: StopCondition,
    *,
    force_n: float,
    contact: bool,
    progress: MoveProgress,
    p_task_wp: tuple[float, float, float],
) -> bool:
    kind, value = kind_code(cond)
    met = np.zeros(1, dtype=np.bool_)
    conditions_met_into(
        np.array([kind]), np.array([value]), force_n, contact, progress.state,
        np.asarray(p_task_wp, dtype=float), met,
    )  # fmt: skip
    return bool(met[0])


class StopCheck(NamedTuple):
    outcome: Literal["completed", "timeout"] | None
    reason: str


def check_stop(
    rule: StopRule,
    *,
    force_n: float,
    contact: bool,
    progress: MoveProgress,
    p_task_wp: tuple[float, float, float] | None,
    dt: float,
) -> StopCheck:
    """`completed` with the reasons met, `timeout` when the next tick would pass the move's
    time limit, else no outcome (`rule_verdict`)."""
    met = np.zeros(len(rule.conditions), dtype=np.bool_)
    p = np.zeros(3) if p_task_wp is None else np.asarray(p_task_wp, dtype=float)
    code = rule_verdict(
        rule.kinds, rule.values, rule.combine == "all", rule.max_duration_s, force_n, contact,
        progress.state, p, dt, met,
    )  # fmt: skip
    return stop_check(rule, code, met)


def stop_check(rule: StopRule, code: int, met: np.ndarray) -> StopCheck:
    """`rule_verdict`'s code as a `StopCheck` (the reasons formatted only here)."""
    if code == STOP_COMPLETED:
        return StopCheck("completed", rule.reasons(met))
    if code == STOP_TIMEOUT:
        return StopCheck("timeout", f"no stop condition met within {rule.max_duration_s} s")
    return StopCheck(None, "")
