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

from task_library.schema import END_PLANE_RADIUS_MM, StopSpec

# an open contour turns away (`ContourEnd`) when its frame turns towards the part by more than
# this within about this much travel (a leaky integral of the signed turn, decaying over it): a
# steady bend tighter than 10 mm / 45° = 12.7 mm radius; a 90° corner taken round by a 5 mm ball
# reaches it, a 40 mm radius (the sinusoidal benchmark wall's tightest) gives at most 14°
CORNER_TURN_RAD = math.radians(45.0)
CORNER_WINDOW_M = 0.010
ENDED_LOST, ENDED_TURNED = 1.0, 2.0  # `MoveProgress.state[_ENDED]`: how the contour ended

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


@dataclass(frozen=True)
class ContourEnd:
    """The end of an open contour, after at least `after_m` of travel: the wall ends (the
    contact watch, `safety.ContactWatch`, which debounces, found contact lost: the safety checks
    find the loss, `control_pass` turns it into this condition when the travel is done — before
    it the loss stays `contact_lost`, a tool that never got going has not reached an end), or it
    turns away (a convex corner: the frame turned by more than `CORNER_TURN_RAD` towards the
    part, about `turn_axis` in task axes — the tangent × the pushing direction —, within about
    `CORNER_WINDOW_M` of travel: tighter than a `CORNER_WINDOW_M / CORNER_TURN_RAD` radius, which
    a ball tracks round as round any corner, so it would go on round the part's end)."""

    after_m: float
    turn_axis: tuple[float, float, float] | None = None  # None: contact loss only

    @property
    def reason(self) -> str:
        return "the contour ended"

    def reason_at(self, progress: MoveProgress) -> str:
        mm = progress.distance_m * 1000.0
        if progress.state[_ENDED] == ENDED_TURNED:
            return (
                f"the contour ended (it turned away by more than "
                f"{math.degrees(CORNER_TURN_RAD):.0f}° within {CORNER_WINDOW_M * 1e3:.0f} mm, "
                f"after {mm:.0f} mm)"
            )
        return f"the contour ended (contact lost after {mm:.0f} mm)"


@dataclass(frozen=True)
class PastPlane:
    """The task origin (workpiece frame) is on the side of the plane its normal points to, within
    `radius_m` of `point_m`: the end point of a stretch of contour, the plane square to the
    direction of travel there."""

    point_m: tuple[float, float, float]
    normal: tuple[float, float, float]
    radius_m: float

    @property
    def reason(self) -> str:
        return "past the end point"


StopCondition = (
    ForceAbove
    | ForceBelow
    | DistanceTravelled
    | AngleTurned
    | ClosedLoop
    | TimeElapsed
    | ContactLost
    | ContourEnd
    | PastPlane
)


# the kinds as the compiled evaluation takes them (`kind_code`)
(
    _FORCE_ABOVE, _FORCE_BELOW, _DISTANCE, _ANGLE, _CLOSED_LOOP, _TIME, _CONTACT_LOST,
    _CONTOUR_END, _PAST_PLANE,
) = range(9)  # fmt: skip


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
        case ContourEnd(after_m=d):
            return _CONTOUR_END, d
        case PastPlane(radius_m=r):
            return _PAST_PLANE, r
        case _:
            assert_never(cond)


def geometry_of(cond: StopCondition) -> tuple[float, ...]:
    """A condition's point and direction (workpiece frame, 6 values; zeros for the kinds that
    have none)."""
    if isinstance(cond, PastPlane):
        return (*cond.point_m, *cond.normal)
    if isinstance(cond, ContourEnd) and cond.turn_axis is not None:
        return (0.0, 0.0, 0.0, *cond.turn_axis)
    return (0.0,) * 6


@dataclass(frozen=True)
class StopRule:
    conditions: tuple[StopCondition, ...]
    combine: Literal["any", "all"]
    max_duration_s: float  # beyond this the move ends `timeout`
    # the conditions' `kind_code`s, decided once (the tick's compiled pass reads them)
    kinds: np.ndarray = field(init=False, repr=False, compare=False)
    values: np.ndarray = field(init=False, repr=False, compare=False)
    geometry: np.ndarray = field(init=False, repr=False, compare=False)  # (n, 6)

    def __post_init__(self) -> None:
        codes = [kind_code(c) for c in self.conditions]
        object.__setattr__(self, "kinds", np.array([k for k, _ in codes], dtype=np.int64))
        object.__setattr__(self, "values", np.array([v for _, v in codes], dtype=float))
        geometry = np.array([geometry_of(c) for c in self.conditions], dtype=float)
        object.__setattr__(self, "geometry", geometry.reshape(len(self.conditions), 6))

    def reasons(self, met: np.ndarray, progress: MoveProgress | None = None) -> str:
        """The met conditions' reasons, in the rule's order (the contour's end says how far the
        move went when `progress` is given)."""
        return "; ".join(
            c.reason_at(progress)
            if isinstance(c, ContourEnd) and progress is not None
            else c.reason
            for c, ok in zip(self.conditions, met, strict=True)
            if ok
        )


def compile_stop(
    stop: StopSpec,
    max_duration_s: float,
    corner_axis: tuple[float, float, float] | None = None,
) -> StopRule:
    """The preset's stop table in SI, in a fixed order (the order of the reasons it prints).
    `corner_axis`: the axis (task axes) a convex corner turns the frame about, the tangent ×
    the pushing direction (`move.corner_axis`), for the contour's end; None: none is found."""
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
    if stop.contour_end_after_mm is not None:
        conds.append(ContourEnd(stop.contour_end_after_mm / 1000.0, corner_axis))
    if stop.past_plane is not None:
        pl = stop.past_plane
        point = tuple(v / 1000.0 for v in pl.point_mm)
        conds.append(PastPlane(point, tuple(pl.normal), END_PLANE_RADIUS_MM / 1000.0))  # type: ignore[arg-type]
    return StopRule(tuple(conds), stop.combine, max_duration_s)


# `MoveProgress.state`'s layout (_ENDED: the contour's end found, `ENDED_*`; _RECENT_TURN: the
# leaky integral of the frame's turn towards the part, `ContourEnd`)
_T, _DIST, _ANGLE_TURNED, _HAS_START, _START, _CLOSEST, _ENDED, _RECENT_TURN = (
    0, 1, 2, 3, 4, 7, 8, 9
)  # fmt: skip


class MoveProgress:
    """What the move has done so far, measured (the loop's single writer owns it). Its values
    live in one array (`state`) that the compiled evaluation (`conditions_met_into`) and the
    tick's pass edit in place; the attributes read it."""

    def __init__(self, time_s: float = 0.0, distance_m: float = 0.0, angle_rad: float = 0.0):
        # time [s], distance [m], angle [rad], closed loop: start point taken?, the start
        # point in the workpiece frame (3) [m], the closest return to it [m]
        self.state = np.array(
            [time_s, distance_m, angle_rad, 0.0, 0.0, 0.0, 0.0, math.inf, 0.0, 0.0]
        )  # fmt: skip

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
    contour_ended = property(lambda self: bool(self.state[_ENDED]))
    recent_turn_rad = property(lambda self: float(self.state[_RECENT_TURN]))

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
def contour_end_due(kinds, values, state):
    """The contact watch found contact lost: is it the contour's end (a `ContourEnd` whose
    travel is done)? If so it is recorded in `state` for the rule to read."""
    for i in range(kinds.shape[0]):
        if kinds[i] == _CONTOUR_END and state[_DIST] >= values[i]:
            state[_ENDED] = ENDED_LOST
            return True
    return False


@numba.njit(cache=True)
def corner_turn_into(kinds, geometry, state, omega, travel_speed, dt):
    """Advance a `ContourEnd`'s leaky turn by one tick: the frame's turn rate omega (3,) (task
    axes) about its corner axis, the integral decaying over `CORNER_WINDOW_M` of travel."""
    for i in range(kinds.shape[0]):
        if kinds[i] == _CONTOUR_END:
            g = geometry[i]
            rate = omega[0] * g[3] + omega[1] * g[4] + omega[2] * g[5]
            decay = math.exp(-travel_speed * dt / CORNER_WINDOW_M)
            state[_RECENT_TURN] = state[_RECENT_TURN] * decay + rate * dt


@numba.njit(cache=True)
def conditions_met_into(kinds, values, geometry, force_n, contact, state, p, met):
    """met (n,): each condition (`kind_code`) decided from the tick's force [N], contact, the
    progress `state` and the task origin p (3,) in the workpiece frame [m] (a plane's point and
    normal in `geometry`, (n, 6)); every condition is evaluated (the closed loop keeps state)."""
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
        elif kind == _CONTACT_LOST:
            met[i] = not contact
        elif kind == _CONTOUR_END:
            if state[_ENDED] == 0.0 and state[_DIST] >= value:
                if state[_RECENT_TURN] > CORNER_TURN_RAD:
                    state[_ENDED] = ENDED_TURNED
            met[i] = state[_ENDED] != 0.0
        else:  # _PAST_PLANE
            g = geometry[i]
            d0, d1, d2 = p[0] - g[0], p[1] - g[1], p[2] - g[2]
            met[i] = (d0 * g[3] + d1 * g[4] + d2 * g[5] >= 0.0
                      and d0 * d0 + d1 * d1 + d2 * d2 <= value * value)  # fmt: skip


STOP_NONE, STOP_COMPLETED, STOP_TIMEOUT = 0, 1, 2  # `rule_verdict`'s codes


@numba.njit(cache=True)
def rule_verdict(
    kinds, values, geometry, combine_all, max_duration_s, force_n, contact, state, p, dt, met
):  # fmt: skip
    """`check_stop`'s outcome as a code: STOP_COMPLETED (met (n,) says which), STOP_TIMEOUT
    when the next tick would pass the time limit, else STOP_NONE."""
    conditions_met_into(kinds, values, geometry, force_n, contact, state, p, met)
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
        np.array([kind]), np.array([value]), np.array([geometry_of(cond)]), force_n, contact,
        progress.state, np.asarray(p_task_wp, dtype=float), met,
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
        rule.kinds, rule.values, rule.geometry, rule.combine == "all", rule.max_duration_s,
        force_n, contact, progress.state, p, dt, met,
    )  # fmt: skip
    return stop_check(rule, code, met, progress)


def stop_check(
    rule: StopRule, code: int, met: np.ndarray, progress: MoveProgress | None = None
) -> StopCheck:
    """`rule_verdict`'s code as a `StopCheck` (the reasons formatted only here)."""
    if code == STOP_COMPLETED:
        return StopCheck("completed", rule.reasons(met, progress))
    if code == STOP_TIMEOUT:
        return StopCheck("timeout", f"no stop condition met within {rule.max_duration_s} s")
    return StopCheck(None, "")
