"""Safety: the arms' condition, the checks that stop a run, and the joint velocity limits.

A check that fires ends the move with a named outcome and the loop brings the arms to rest.
In order: a non-finite command (`aborted`), the contact force above the move's limit
(`force_limit`), a joint within the move's margin of a limit and commanded towards it
(`joint_limit`), an arm's manipulability or the task Jacobian's smallest singular value too low
(`singularity`), contact gone for `CONTACT_LOST_S` after it was made (`contact_lost`).

The velocity limiter scales the whole command (keeping its direction) into the joint
acceleration and velocity limits and, near a limit, so that no joint can reach it within the
servo's delay plus a few periods.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numba
import numpy as np

from server.control.kinematics import DualArmModel
from server.control.objectives import ArmCondition, ArmObjectives, condition_figures

Outcome = Literal[
    "completed",
    "joint_limit",
    "singularity",
    "force_limit",
    "blocked",
    "contact_lost",
    "timeout",
    "unreachable",
    "aborted",
]
OUTCOMES: tuple[str, ...] = Outcome.__args__  # type: ignore[attr-defined]

CONTACT_LOST_S = 0.05  # contact must be gone this long before `contact_lost` (debounce)
# Joints closer than this (fraction of range) to a limit get the look-ahead velocity damper. At
# the fastest joint speed (4.5 rad/s) the look-ahead covers < 0.1 rad, well inside this zone.
DAMPER_ZONE = 0.05
STOP_LOOKAHEAD = 3.0  # the damper looks this many periods beyond the servo delay
# Industrial controllers limit joint acceleration; so does this one (it also keeps the inertia of
# the tool out of the force reading when a move starts). [rad/s²]
MAX_JOINT_ACCEL = 8.0
VELOCITY_FRACTION = 0.9  # keep 10 % below the servo's velocity clip
SIGMA_STOP_FRACTION = 0.2  # of the damping threshold: below it the task is lost, not damped


class Stop(NamedTuple):
    outcome: Outcome
    reason: str


class ArmConditions(NamedTuple):
    tool_arm: ArmCondition
    part_arm: ArmCondition


class ArmMonitor:
    """Condition figures of both arms (closed form, `objectives.condition_figures`). `kin` must
    be updated at q (the wrist centres are read from it)."""

    def __init__(self, kin: DualArmModel, objectives: dict[str, ArmObjectives]) -> None:
        self.kin = kin
        self.lower, self.upper = kin.lower, kin.upper
        self.inv_span = 1.0 / (kin.upper - kin.lower)  # (12,)
        arms = tuple(objectives)  # tool arm, part arm
        self._wc = tuple(f"{a}/wrist_centre" for a in arms)
        self._base_p = np.array([kin.layout.base(a).translation for a in arms])  # (2, 3)
        self._base_R = np.array([kin.layout.base(a).rotation for a in arms])  # (2, 3, 3)
        self._beta = np.array([objectives[a].beta for a in arms])
        self._det_scale = np.array([objectives[a].det_scale for a in arms])
        # `arm_figures_into`'s constants, in order (the compiled pass takes them as a group)
        self.constants = (
            self.lower, self.upper, self.inv_span, self._beta, self._det_scale, self._base_p,
            self._base_R,
        )  # fmt: skip

    def conditions(
        self, q: np.ndarray, previous: ArmConditions | None = None
    ) -> tuple[ArmConditions, float]:
        """Both arms' conditions at q and the smallest joint margin of all 12 (fraction of range);
        with `previous`, the part arm's condition is kept (it stands still: single mode)."""
        out = np.empty((2, 5))
        kin = self.kin
        lower, upper, inv_span, beta, det_scale, base_p, base_R = self.constants
        m_min = arm_figures_into(
            q, kin.position(self._wc[0]), kin.position(self._wc[1]), base_p, base_R, lower, upper,
            inv_span, beta, det_scale, out,
        )  # fmt: skip
        tool, part = out.tolist()
        part_c = previous.part_arm if previous is not None else ArmCondition(*part)
        return ArmConditions(ArmCondition(*tool), part_c), m_min


@numba.njit(cache=True)
def arm_figures_into(
    q, p_wc_tool, p_wc_part, base_p, base_R, lower, upper, inv_span, beta, det_scale, out
):  # fmt: skip
    """out (2, 5): per arm the `ArmCondition` fields (wrist, elbow, shoulder, manipulability,
    smallest joint margin); returns the smallest margin of all joints."""
    m_all = np.inf
    for arm in range(2):
        p = p_wc_tool if arm == 0 else p_wc_part
        b, R = base_p[arm], base_R[arm]
        d0, d1, d2 = p[0] - b[0], p[1] - b[1], p[2] - b[2]
        x = R[0, 0] * d0 + R[1, 0] * d1 + R[2, 0] * d2  # Rᵀ (p − b): the base's x and y
        y = R[0, 1] * d0 + R[1, 1] * d1 + R[2, 1] * d2
        c0 = 6 * arm
        margin = np.inf
        for j in range(c0, c0 + 6):
            margin = min(margin, min(q[j] - lower[j], upper[j] - q[j]) * inv_span[j])
        m_all = min(m_all, margin)
        s5, e, r, det = condition_figures(q[c0 + 2], q[c0 + 4], x, y, beta[arm], det_scale[arm])
        out[arm, 0], out[arm, 1], out[arm, 2], out[arm, 3], out[arm, 4] = s5, e, r, det, margin
    return m_all


class ContactWatch:
    """Once contact has been made, its loss for `CONTACT_LOST_S` is `contact_lost`."""

    def __init__(self, dt_s: float) -> None:
        self.dt = dt_s
        self.state = np.zeros(2)  # contact seen, time without it since [s]

    seen = property(lambda self: bool(self.state[0]))
    lost_s = property(lambda self: float(self.state[1]))

    def lost(self, contact: bool) -> bool:
        return _watch_lost(self.state, self.dt, contact)


@numba.njit(cache=True)
def _watch_lost(state, dt, contact):
    if contact:
        state[0], state[1] = 1.0, 0.0
    elif state[0] != 0.0:
        state[1] += dt
    return state[0] != 0.0 and state[1] >= CONTACT_LOST_S


class SafetyLimits(NamedTuple):
    """The move's part of the checks (from `CompiledMove`)."""

    max_force_n: float
    joint_margin_stop: float
    require_contact: bool
    contact_threshold_n: float


class SafetyMonitor:
    """The run-ending checks with the cell's constants (joint limits, the redundancy spec's
    manipulability floor and damping threshold); the move's own limits come per call."""

    def __init__(
        self,
        kin: DualArmModel,
        *,
        moving_arms: tuple[str, ...],
        min_manipulability: float,
        sigma_threshold: float,
    ) -> None:
        self.lower, self.upper = kin.lower, kin.upper
        self.inv_span = 1.0 / (kin.upper - kin.lower)  # (12,)
        self.joint_names = kin.joint_names
        self.moving_arms = moving_arms
        self._moving = ("tool_arm" in moving_arms, "part_arm" in moving_arms)
        self.min_manipulability = min_manipulability
        self.sigma_threshold = sigma_threshold

    def check_constants(self, limits: SafetyLimits, contact: ContactWatch | None) -> tuple:
        """The checks' group of `control_pass`, in `first_stop`'s order: the move's limits, the
        arms that move, the manipulability and σ floors, the contact watch."""
        return (
            limits.max_force_n, limits.joint_margin_stop, self._moving[0], self._moving[1],
            self.min_manipulability, SIGMA_STOP_FRACTION * self.sigma_threshold,
            contact is not None, NO_WATCH if contact is None else contact.state,
        )  # fmt: skip

    def joint_toward_limit(self, q: np.ndarray, qd_cmd: np.ndarray, margin: float) -> int | None:
        """First joint within `margin` (fraction of range) of a limit and commanded towards it."""
        j = _joint_toward_limit(q, qd_cmd, margin, self.lower, self.upper, self.inv_span)
        return None if j < 0 else j

    def check(
        self,
        limits: SafetyLimits,
        *,
        qd_cmd: np.ndarray,
        force_n: float,
        q: np.ndarray,
        margin_min: float,
        conditions: ArmConditions,
        sigma_min: float,
        contact: ContactWatch | None,
        contact_now: bool,
    ) -> Stop | None:
        """The first check that fires, or None. margin_min: the smallest joint margin (fraction
        of range); `contact` (None: contact not required) is advanced only when every check
        before it passes."""
        watch = NO_WATCH if contact is None else contact.state
        code, index = first_stop(
            qd_cmd, force_n, limits.max_force_n, q, margin_min, limits.joint_margin_stop,
            self.lower, self.upper, self.inv_span, conditions.tool_arm.manipulability,
            conditions.part_arm.manipulability, self._moving[0], self._moving[1],
            self.min_manipulability, sigma_min, SIGMA_STOP_FRACTION * self.sigma_threshold,
            contact is not None, watch, contact_now, 0.0 if contact is None else contact.dt,
        )  # fmt: skip
        return self.stop_for(code, index, limits, force_n, conditions, sigma_min)

    def stop_for(
        self,
        code: int,
        index: int,
        limits: SafetyLimits,
        force_n: float,
        conditions: ArmConditions,
        sigma_min: float,
    ) -> Stop | None:
        """The `Stop` of `first_stop`'s verdict (code, index), None for `VERDICT_OK`; the reason is
        built only here, when a check has fired."""
        if code == VERDICT_OK:
            return None
        if code == _ABORTED:
            return Stop("aborted", "non-finite joint command")
        if code == _FORCE:
            return Stop(
                "force_limit",
                f"contact force {force_n:.1f} N above the limit {limits.max_force_n} N",
            )
        if code == _JOINT:
            margin = limits.joint_margin_stop
            return Stop(
                "joint_limit", f"{self.joint_names[index]} within {margin:.0%} of its limit"
            )
        if code == _MANIPULABILITY:
            arm = ("tool_arm", "part_arm")[index]
            c = getattr(conditions, arm)
            return Stop(
                "singularity",
                f"{arm} manipulability {c.manipulability:.4f} below {self.min_manipulability}",
            )
        if code == _SIGMA:
            return Stop(
                "singularity", f"smallest singular value {sigma_min:.4f} of the task Jacobian"
            )
        return Stop("contact_lost", f"contact force below {limits.contact_threshold_n} N")


NO_WATCH = np.zeros(2)  # the contact watch's state where contact is not required
# `first_stop`'s verdicts, in the order the checks run
VERDICT_OK, _ABORTED, _FORCE, _JOINT, _MANIPULABILITY, _SIGMA, _CONTACT_LOST = range(7)
VERDICT_CONTACT_LOST = _CONTACT_LOST  # (`control_pass` turns it into an open contour's end)


@numba.njit(cache=True)
def _joint_toward_limit(q, qd_cmd, margin, lower, upper, inv_span):
    for j in range(q.shape[0]):
        near_lo = (q[j] - lower[j]) * inv_span[j] < margin
        near_hi = (upper[j] - q[j]) * inv_span[j] < margin
        if (near_lo and qd_cmd[j] < 0) or (near_hi and qd_cmd[j] > 0):
            return j
    return -1


@numba.njit(cache=True)
def first_stop(
    qd_cmd, force_n, max_force_n, q, margin_min, joint_margin, lower, upper, inv_span,
    manip_tool, manip_part, tool_moves, part_moves, min_manip, sigma_min, sigma_stop, has_watch,
    watch, contact_now, dt,
):  # fmt: skip
    """(verdict, index): the first of `SafetyMonitor.check`'s checks that fires (index: the
    joint, or the arm 0/1), else (VERDICT_OK, -1); the contact watch advanced only if it is reached."""
    total = 0.0
    for x in qd_cmd:
        total += x
    if not math.isfinite(total):
        return _ABORTED, -1
    if force_n > max_force_n:
        return _FORCE, -1
    if margin_min < joint_margin:
        j = _joint_toward_limit(q, qd_cmd, joint_margin, lower, upper, inv_span)
        if j >= 0:
            return _JOINT, j
    if min_manip > 0:
        if tool_moves and manip_tool < min_manip:
            return _MANIPULABILITY, 0
        if part_moves and manip_part < min_manip:
            return _MANIPULABILITY, 1
    if sigma_min < sigma_stop:
        return _SIGMA, -1
    if has_watch and _watch_lost(watch, dt, contact_now):
        return _CONTACT_LOST, -1
    return VERDICT_OK, -1


class VelocityLimiter:
    """Joint acceleration, velocity and near-limit scaling of the command (direction kept)."""

    def __init__(self, kin: DualArmModel, dt_s: float, *, delay_samples: int) -> None:
        self.lower, self.upper = kin.lower, kin.upper
        self.dqd_max = MAX_JOINT_ACCEL * dt_s  # [rad/s] per tick
        self.inv_vmax = 1.0 / (VELOCITY_FRACTION * kin.velocity_limit)  # (12,)
        self.lookahead_s = (delay_samples + STOP_LOOKAHEAD) * dt_s
        self.qd_prev = np.zeros(12)  # the last command (edited in place)

    def limit(self, q: np.ndarray, qd_cmd: np.ndarray, *, near_limits: bool) -> np.ndarray:
        out = np.empty(12)
        limit_into(
            q, qd_cmd, self.qd_prev, self.dqd_max, self.inv_vmax, near_limits, self.lower,
            self.upper, self.lookahead_s, out,
        )  # fmt: skip
        self.qd_prev[:] = out
        return out

    def stopped(self) -> None:
        """The run stopped: the next command starts from rest."""
        self.qd_prev[:] = 0.0


@numba.njit(cache=True)
def limit_into(q, qd_cmd, qd_prev, dqd_max, inv_vmax, near_limits, lower, upper, lookahead_s, out):
    """out: qd_cmd scaled as a whole (direction kept) into the per-tick step dqd_max from
    qd_prev, then into the velocity limits (1 / inv_vmax), then — near_limits — so that no joint
    reaches its limit within lookahead_s."""
    n = qd_cmd.shape[0]
    step = 0.0
    for j in range(n):
        step = max(step, abs(qd_cmd[j] - qd_prev[j]))
    for j in range(n):
        out[j] = qd_cmd[j]
    if step > dqd_max:
        s = dqd_max / step
        for j in range(n):
            out[j] = qd_prev[j] + (qd_cmd[j] - qd_prev[j]) * s
    scale = 0.0
    for j in range(n):
        scale = max(scale, abs(out[j]) * inv_vmax[j])
    if scale > 1.0:
        for j in range(n):
            out[j] = out[j] / scale
    if near_limits:
        over = 0.0
        for j in range(n):
            room = upper[j] - q[j] if out[j] > 0 else q[j] - lower[j]
            over = max(over, abs(out[j]) * lookahead_s / max(room, 1e-9))
        over = max(1.0, over)
        for j in range(n):
            out[j] = out[j] / over
