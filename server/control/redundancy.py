"""Redundancy resolution: from the commanded relative twist to the 12 joint velocities.

Modes (`RedundancySpec.mode`):
- relative: both arms resolve the relative task as one 12-joint manipulator,
      q̇ = J_W⁺ t + (I − J_W⁺ J) z,   z = −Σ kᵢ ∇Hᵢ   (`resolution.resolve`, `objectives`);
- single: the tool arm alone resolves it (the part arm stands still);
- feedforward: the part arm runs its own motion (a turn about an axis of the workpiece) and the
  tool arm resolves the task plus, optionally, the part's twist at the task origin.

z is a preference, not a task: it is bounded (`MAX_NULLSPACE_RATE`) and recomputed every
`NULLSPACE_EVERY` ticks, held in between — the objectives change over hundreds of ms, and its
projection on the task's null space is redone every tick with the current Jacobian.

Motion share: each arm's twist projected on the relative twist both produce (angular ×0.1 m, a
characteristic lever). Null-space motion — both arms moving together — cancels in the sum and
does not count as producing the task.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from server.control.kinematics import DualArmModel
from server.control.objectives import OBJECTIVES, ArmObjectives, weighted_gradient_into
from server.control.resolution import resolve, resolve_into
from server.control.spatial import cross3
from task_library.schema import RedundancySpec

ARMS = ("tool_arm", "part_arm")
MAX_NULLSPACE_RATE = 0.3  # [rad/s]: a barrier close to a limit must not swing the arms
NULLSPACE_EVERY = 4  # ticks (16 ms at 4 ms)
_LEVER2 = np.array([1.0, 1.0, 1.0, 0.01, 0.01, 0.01])  # motion share weights: angular × (0.1 m)²
_WRIST_CENTRE = {a: f"{a}/wrist_centre" for a in ARMS}
_SINGLE_SHARE = (1.0, 0.0)
# the modes as the compiled pass takes them (`control_pass`)
MODE_RELATIVE, MODE_SINGLE, MODE_FEEDFORWARD = 0, 1, 2
_MODE_CODES = {"relative": MODE_RELATIVE, "single": MODE_SINGLE, "feedforward": MODE_FEEDFORWARD}


class RedundancyResult(NamedTuple):
    qd: np.ndarray  # (12,) [rad/s]
    damping: float  # λ of the damped least squares
    sigma_min: float  # smallest singular value of the (weighted) task Jacobian
    task_residual: float  # ‖J q̇ − t‖ [m/s, rad/s mixed], nonzero only when damped
    motion_share: tuple[float, float]  # tool arm, part arm [m²/s²]


class RedundancyResolver:
    """Owns the mode, the arm weights and the held null-space preference. `kin` must be updated
    at the tick's q before `resolve` (it reads wrist-centre and workpiece Jacobians from it)."""

    def __init__(self, kin: DualArmModel, redundancy: RedundancySpec) -> None:
        self.kin = kin
        self.spec = redundancy
        self.mode = redundancy.mode
        self.objectives = {a: ArmObjectives(kin.arms[a].spec) for a in ARMS}
        self.cols = {a: kin.arms[a].cols for a in ARMS}
        # both arms' constants stacked (tool arm, part arm) for the compiled null-space pass
        self._base_R = np.array([kin.layout.base(a).rotation for a in ARMS])  # (2, 3, 3)
        self._base_p = np.array([kin.layout.base(a).translation for a in ARMS])  # (2, 3)
        self._mid = np.concatenate([self.objectives[a].mid for a in ARMS])  # (12,)
        self._half = np.concatenate([self.objectives[a].half for a in ARMS])
        self._beta = np.array([self.objectives[a].beta for a in ARMS])
        gains = redundancy.objectives.model_dump()
        self.gains = np.array([float(gains[name]) for name in OBJECTIVES])  # (6,) 0: off
        self._mode_code = _MODE_CODES[self.mode]
        self._ff_to_tool = self.mode == "feedforward" and redundancy.part_motion.feedforward_to_tool
        self.q_posture = kin.home()
        self.w_inv = np.empty(12)  # (12,) W⁻¹ diagonal
        self.set_weights(redundancy.tool_arm_weight, redundancy.part_arm_weight)
        self.z_held = np.zeros(12)  # the held null-space preference (edited in place)
        self._qd_null_age = NULLSPACE_EVERY  # due at the first tick

    @property
    def q_posture(self) -> np.ndarray:
        """(12,) the posture objective's reference (the controller's tare sets it)."""
        return self._q_posture

    @q_posture.setter
    def q_posture(self, q: np.ndarray) -> None:
        self._q_posture = np.array(q, dtype=float)
        self._q_posture.setflags(write=False)  # replaced, never edited
        # the objectives' constants in `nullspace_velocity_into`'s order
        self.objective_constants = (
            self._base_p, self._base_R, self._q_posture, self._mid, self._half, self._beta,
            self.gains, MAX_NULLSPACE_RATE,
        )  # fmt: skip

    def set_weights(self, tool_arm_weight: float, part_arm_weight: float) -> None:
        """(Edits W⁻¹ in place: the compiled pass's group holds the array.)"""
        self.w_inv[:6] = 1.0 / tool_arm_weight
        self.w_inv[6:] = 1.0 / part_arm_weight

    @property
    def weights(self) -> tuple[float, float]:
        return 1.0 / float(self.w_inv[0]), 1.0 / float(self.w_inv[6])

    def pass_inputs(self, qd_part: np.ndarray) -> tuple:
        """The redundancy group of `control_pass`: mode, W⁻¹, the held preference, the damping
        law, the part arm's own motion (feedforward), the motion share's weights, the
        objectives' constants."""
        red = self.spec
        return (
            self._mode_code, self.w_inv, self.z_held, red.damping_max,
            red.singular_value_threshold, qd_part, self._ff_to_tool, _LEVER2,
            self.objective_constants,
        )  # fmt: skip

    def restart(self) -> None:
        """A new move: the null-space preference is recomputed at its first tick."""
        self._qd_null_age = NULLSPACE_EVERY

    def resolve(
        self, J_rel: np.ndarray, t_world: np.ndarray, q: np.ndarray, R_world_wp: np.ndarray
    ) -> RedundancyResult:
        """J_rel (6, 12) at the task origin, world axes; t_world (6,) commanded relative twist
        (`resolve_task_into`, which the tick's compiled pass calls too)."""
        red = self.spec
        z = self._nullspace_preference(q) if self.mode == "relative" else np.zeros(12)
        qd_part = self.part_motion(R_world_wp) if self.mode == "feedforward" else np.zeros(6)
        qd = np.empty(12)
        lam, sigma_min, residual, share_tool, share_part = resolve_task_into(
            self._mode_code, np.ascontiguousarray(J_rel, dtype=float),
            np.ascontiguousarray(t_world, dtype=float), self.w_inv, z, red.damping_max,
            red.singular_value_threshold, qd_part, self._ff_to_tool, _LEVER2, qd,
        )  # fmt: skip
        return RedundancyResult(qd, lam, sigma_min, residual, (share_tool, share_part))

    def nullspace_due(self) -> bool:
        """One tick on: is the held preference to be recomputed now (every `NULLSPACE_EVERY`
        ticks, and at a move's first)?"""
        due = self._qd_null_age >= NULLSPACE_EVERY
        self._qd_null_age = 1 if due else self._qd_null_age + 1
        return due

    def _nullspace_preference(self, q: np.ndarray) -> np.ndarray:
        if self.nullspace_due():
            self.z_held[:] = self.nullspace_velocity(q)
        return self.z_held.copy()

    def nullspace_velocity(self, q: np.ndarray) -> np.ndarray:
        """(12,) z = −Σ kᵢ ∇Hᵢ over both arms, scaled down to `MAX_NULLSPACE_RATE`."""
        kin = self.kin
        z = np.empty(12)
        tool, part = (_WRIST_CENTRE[a] for a in ARMS)
        nullspace_velocity_into(
            q, kin.position(tool), kin.position(part), kin.jacobian(tool), kin.jacobian(part),
            *self.objective_constants, z,
        )  # fmt: skip
        return z

    def part_motion(self, R_world_wp: np.ndarray) -> np.ndarray:
        """(6,) feedforward mode: part-arm joint velocities that turn the part about its axis."""
        pm = self.spec.part_motion
        B = self.cols["part_arm"]
        omega_w = np.deg2rad(pm.speed_deg_s) * (R_world_wp @ np.array(pm.axis_in_workpiece))
        pivot_w = R_world_wp @ (np.array(pm.pivot_in_workpiece_mm) / 1000.0)  # pivot − origin
        # twist at the workpiece origin of a turn about an axis through the pivot
        twist = np.concatenate([-cross3(omega_w, pivot_w), omega_w])
        J = self.kin.jacobian("workpiece")[:, B]
        return resolve(J, twist, np.ones(6)).qd


@numba.njit(cache=True)
def nullspace_velocity_into(
    q, p_wc_tool, p_wc_part, J_wc_tool, J_wc_part, base_p, base_R, q_posture, mid, half, beta,
    gains, max_rate, z,
):  # fmt: skip
    """z (12,) = −Σ kᵢ ∇Hᵢ of each arm (`objectives.weighted_gradient_into`), the largest
    |zᵢ| scaled down to max_rate. p_wc_*: wrist centres (3,), J_wc_*: their Jacobians (6, 12),
    world; base_p (2, 3), base_R (2, 3, 3): the arms' bases in the world."""
    wc = np.empty(3)
    J = np.empty((3, 6))
    g = np.empty(6)
    for arm in range(2):
        p_wc = p_wc_tool if arm == 0 else p_wc_part
        J_wc = J_wc_tool if arm == 0 else J_wc_part
        c0 = 6 * arm
        R, b = base_R[arm], base_p[arm]
        for i in range(3):  # into the arm's base axes: Rᵀ (p − b), Rᵀ J
            wc[i] = (
                R[0, i] * (p_wc[0] - b[0]) + R[1, i] * (p_wc[1] - b[1]) + R[2, i] * (p_wc[2] - b[2])
            )
            for j in range(6):
                J[i, j] = (
                    R[0, i] * J_wc[0, c0 + j]
                    + R[1, i] * J_wc[1, c0 + j]
                    + R[2, i] * J_wc[2, c0 + j]
                )
        weighted_gradient_into(
            q[c0 : c0 + 6], wc, J, q_posture[c0 : c0 + 6], mid[c0 : c0 + 6], half[c0 : c0 + 6],
            beta[arm], gains, g,
        )  # fmt: skip
        for j in range(6):
            z[c0 + j] = -g[j]
    n = 0.0
    for j in range(12):
        n = max(n, abs(z[j]))
    if n > max_rate:
        s = max_rate / n
        for j in range(12):
            z[j] *= s


def motion_share(J_rel: np.ndarray, qd: np.ndarray) -> tuple[float, float]:
    """(tool arm, part arm): each arm's twist J_arm q̇_arm · the relative twist (lever-weighted)."""
    return motion_share_into(J_rel, qd, _LEVER2)


@numba.njit(cache=True)
def motion_share_into(J_rel, qd, lever2):
    sa = sb = 0.0
    for i in range(6):
        a = b = 0.0
        for j in range(6):
            a += J_rel[i, j] * qd[j]
            b += J_rel[i, 6 + j] * qd[6 + j]
        c = (a + b) * lever2[i]
        sa += a * c
        sb += b * c
    return sa, sb


@numba.njit(cache=True)
def resolve_task_into(mode, J, t_world, w_inv, z, damping_max, sigma_threshold, qd_part,
                      ff_to_tool, lever2, qd):  # fmt: skip
    """The mode's resolution into qd (12,) (`resolution.resolve_into`); returns (λ, σ_min,
    residual, motion share of the tool arm, of the part arm). relative: both arms, W⁻¹ and the
    null-space term z; single: the tool arm alone; feedforward: the part arm runs `qd_part`, the
    tool arm the task (less the part's own motion at the task origin, with `ff_to_tool`)."""
    if mode == MODE_RELATIVE:
        lam2, sigma_min, residual = resolve_into(J, t_world, w_inv, z, damping_max,
                                                 sigma_threshold, qd)  # fmt: skip
        a, b = motion_share_into(J, qd, lever2)
        return math.sqrt(lam2), sigma_min, residual, a, b
    t_arm = t_world.copy()
    if mode == MODE_FEEDFORWARD and ff_to_tool:  # J_rel,B q̇_B (sign included)
        for i in range(6):
            for j in range(6):
                t_arm[i] -= J[i, 6 + j] * qd_part[j]
    qd_a = np.empty(6)
    lam2, sigma_min, residual = resolve_into(
        np.ascontiguousarray(J[:, :6]), t_arm, np.ones(6), np.zeros(6), damping_max,
        sigma_threshold, qd_a,
    )  # fmt: skip
    qd[:6] = qd_a
    if mode == MODE_SINGLE:
        qd[6:] = 0.0
        return math.sqrt(lam2), sigma_min, residual, _SINGLE_SHARE[0], _SINGLE_SHARE[1]
    qd[6:] = qd_part
    a, b = motion_share_into(J, qd, lever2)
    return math.sqrt(lam2), sigma_min, residual, a, b
