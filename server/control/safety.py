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

import numpy as np

from server.control.kinematics import DualArmModel
from server.control.objectives import ArmCondition, ArmObjectives
from server.control.spatial import rotate_back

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
    """Condition figures of both arms (closed form, `objectives.ArmObjectives.condition`).
    `kin` must be updated at q (the wrist centres are read from it)."""

    def __init__(self, kin: DualArmModel, objectives: dict[str, ArmObjectives]) -> None:
        self.kin = kin
        self.objectives = objectives
        self.lower, self.upper = kin.lower, kin.upper
        self.inv_span = 1.0 / (kin.upper - kin.lower)  # (12,)
        self._limits = tuple(
            zip(self.lower.tolist(), self.upper.tolist(), self.inv_span.tolist(), strict=True)
        )
        self._wc = {a: f"{a}/wrist_centre" for a in objectives}
        self._base_p = {a: kin.layout.base(a).translation for a in objectives}
        self._base_R = {a: kin.layout.base(a).rotation for a in objectives}
        self._base_R_is_eye = {a: bool(np.allclose(R, np.eye(3))) for a, R in self._base_R.items()}
        self._base_p_l = {a: p.tolist() for a, p in self._base_p.items()}
        self._base_R_l = {a: R.tolist() for a, R in self._base_R.items()}

    def margins(self, q: np.ndarray) -> np.ndarray:
        """(12,) each joint's distance to its nearer limit, as a fraction of its range."""
        return np.minimum(q - self.lower, self.upper - q) * self.inv_span

    def margins_list(self, q_list: list[float]) -> list[float]:
        """`margins` as 12 floats, from q as floats (the tick's form: no numpy calls)."""
        return [
            min(x - lo, hi - x) * s for x, (lo, hi, s) in zip(q_list, self._limits, strict=True)
        ]

    def condition(self, arm: str, q_list: list[float], margin: float) -> ArmCondition:
        # the wrist centre in the arm's base, in plain floats (one numpy call)
        x, y, z = self.kin.position(self._wc[arm]).tolist()
        bx, by, bz = self._base_p_l[arm]
        wc = (x - bx, y - by, z - bz)
        xy = wc[:2] if self._base_R_is_eye[arm] else rotate_back(self._base_R_l[arm], wc)[:2]
        k = 0 if arm == "tool_arm" else 6
        return self.objectives[arm].condition(q_list[k + 2], q_list[k + 4], xy, margin)

    def conditions(
        self, q_list: list[float], margins: list[float], previous: ArmConditions | None = None
    ) -> ArmConditions:
        """Both arms; with `previous`, the part arm's is kept (it stands still: single mode)."""
        tool = self.condition("tool_arm", q_list, min(margins[:6]))
        if previous is not None:
            return ArmConditions(tool, previous.part_arm)
        return ArmConditions(tool, self.condition("part_arm", q_list, min(margins[6:])))


class ContactWatch:
    """Once contact has been made, its loss for `CONTACT_LOST_S` is `contact_lost`."""

    def __init__(self, dt_s: float) -> None:
        self.dt = dt_s
        self.seen = False
        self.lost_s = 0.0

    def lost(self, contact: bool) -> bool:
        if contact:
            self.seen = True
            self.lost_s = 0.0
        elif self.seen:
            self.lost_s += self.dt
        return self.seen and self.lost_s >= CONTACT_LOST_S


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
        self.min_manipulability = min_manipulability
        self.sigma_threshold = sigma_threshold

    def joint_toward_limit(self, q: np.ndarray, qd_cmd: np.ndarray, margin: float) -> int | None:
        """First joint within `margin` (fraction of range) of a limit and commanded towards it."""
        near_lo = (q - self.lower) * self.inv_span < margin  # (12,)
        near_hi = (self.upper - q) * self.inv_span < margin
        toward = (near_lo & (qd_cmd < 0)) | (near_hi & (qd_cmd > 0))
        return int(np.argmax(toward)) if toward.any() else None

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
        if not math.isfinite(sum(qd_cmd.tolist())):  # (a float sum: cheaper than numpy's)
            return Stop("aborted", "non-finite joint command")
        if force_n > limits.max_force_n:
            return Stop(
                "force_limit",
                f"contact force {force_n:.1f} N above the limit {limits.max_force_n} N",
            )
        margin = limits.joint_margin_stop
        if margin_min < margin:
            j = self.joint_toward_limit(q, qd_cmd, margin)
            if j is not None:
                return Stop(
                    "joint_limit", f"{self.joint_names[j]} within {margin:.0%} of its limit"
                )
        m_min = self.min_manipulability
        if m_min > 0:
            for arm in self.moving_arms:
                c = getattr(conditions, arm)
                if c.manipulability < m_min:
                    return Stop(
                        "singularity", f"{arm} manipulability {c.manipulability:.4f} below {m_min}"
                    )
        if sigma_min < SIGMA_STOP_FRACTION * self.sigma_threshold:
            return Stop(
                "singularity", f"smallest singular value {sigma_min:.4f} of the task Jacobian"
            )
        if contact is not None and contact.lost(contact_now):
            return Stop("contact_lost", f"contact force below {limits.contact_threshold_n} N")
        return None


class VelocityLimiter:
    """Joint acceleration, velocity and near-limit scaling of the command (direction kept)."""

    def __init__(self, kin: DualArmModel, dt_s: float, *, delay_samples: int) -> None:
        self.lower, self.upper = kin.lower, kin.upper
        self.dqd_max = MAX_JOINT_ACCEL * dt_s  # [rad/s] per tick
        self.inv_vmax = 1.0 / (VELOCITY_FRACTION * kin.velocity_limit)  # (12,)
        self._inv_vmax = self.inv_vmax.tolist()
        self.lookahead_s = (delay_samples + STOP_LOOKAHEAD) * dt_s
        self.qd_prev = np.zeros(12)

    def limit(self, q: np.ndarray, qd_cmd: np.ndarray, *, near_limits: bool) -> np.ndarray:
        # the two scalings in plain floats: a max over 12 floats costs less than numpy's
        # reduction of a 12-array, and this runs every tick (same operations, same result)
        cmd, prev = qd_cmd.tolist(), self.qd_prev.tolist()
        dq = [c - p for c, p in zip(cmd, prev, strict=True)]
        step = max(map(abs, dq))
        scaled = step > self.dqd_max
        if scaled:
            s = self.dqd_max / step
            cmd = [p + d * s for p, d in zip(prev, dq, strict=True)]
        scale = max(abs(c) * k for c, k in zip(cmd, self._inv_vmax, strict=True))
        if scale > 1.0:
            cmd = [c / scale for c in cmd]
            scaled = True
        if scaled:
            qd_cmd = np.array(cmd)
        if near_limits:
            room = np.where(qd_cmd > 0, self.upper - q, q - self.lower)
            over = np.abs(qd_cmd) * self.lookahead_s / np.maximum(room, 1e-9)
            qd_cmd = qd_cmd / max(1.0, float(over.max()))
        self.qd_prev = qd_cmd
        return qd_cmd

    def stopped(self) -> None:
        """The run stopped: the next command starts from rest."""
        self.qd_prev = np.zeros(12)
