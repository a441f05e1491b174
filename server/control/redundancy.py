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

from typing import NamedTuple

import numba
import numpy as np

from server.control.kinematics import DualArmModel
from server.control.objectives import OBJECTIVES, ArmObjectives, weighted_gradient_into
from server.control.resolution import resolve
from server.control.spatial import cross3
from task_library.schema import RedundancySpec

ARMS = ("tool_arm", "part_arm")
MAX_NULLSPACE_RATE = 0.3  # [rad/s]: a barrier close to a limit must not swing the arms
NULLSPACE_EVERY = 4  # ticks (16 ms at 4 ms)
_LEVER2 = np.array([1.0, 1.0, 1.0, 0.01, 0.01, 0.01])  # motion share weights: angular × (0.1 m)²
_WRIST_CENTRE = {a: f"{a}/wrist_centre" for a in ARMS}
_SINGLE_SHARE = (1.0, 0.0)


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
        self.q_posture = kin.home()
        self.set_weights(redundancy.tool_arm_weight, redundancy.part_arm_weight)
        self._qd_null: np.ndarray | None = None
        self._qd_null_age = 0

    @property
    def q_posture(self) -> np.ndarray:
        """(12,) the posture objective's reference (the controller's tare sets it)."""
        return self._q_posture

    @q_posture.setter
    def q_posture(self, q: np.ndarray) -> None:
        self._q_posture = np.array(q, dtype=float)
        self._q_posture.setflags(write=False)  # replaced, never edited

    def set_weights(self, tool_arm_weight: float, part_arm_weight: float) -> None:
        self.w_inv = np.concatenate(
            [np.full(6, 1.0 / tool_arm_weight), np.full(6, 1.0 / part_arm_weight)]
        )  # (12,) W⁻¹ diagonal

    @property
    def weights(self) -> tuple[float, float]:
        return 1.0 / float(self.w_inv[0]), 1.0 / float(self.w_inv[6])

    def restart(self) -> None:
        """A new move: the null-space preference is recomputed at its first tick."""
        self._qd_null = None

    def resolve(
        self, J_rel: np.ndarray, t_world: np.ndarray, q: np.ndarray, R_world_wp: np.ndarray
    ) -> RedundancyResult:
        """J_rel (6, 12) at the task origin, world axes; t_world (6,) commanded relative twist."""
        red = self.spec
        A, B = self.cols["tool_arm"], self.cols["part_arm"]
        if self.mode == "relative":
            res = resolve(
                J_rel, t_world, self.w_inv, z=self._nullspace_preference(q),
                damping_max=red.damping_max, sigma_threshold=red.singular_value_threshold,
            )  # fmt: skip
            share = motion_share(J_rel, res.qd)
            return RedundancyResult(res.qd, res.damping, res.sigma_min, res.task_residual, share)
        qd = np.zeros(12)
        t_arm = t_world
        if self.mode == "feedforward":
            qd[B] = self.part_motion(R_world_wp)
            if red.part_motion.feedforward_to_tool:
                # the part's own motion moved to the task frame: J_rel,B q̇_B (sign included)
                t_arm = t_world - J_rel[:, B].dot(qd[B])
        res = resolve(
            J_rel[:, A], t_arm, None,
            damping_max=red.damping_max, sigma_threshold=red.singular_value_threshold,
        )  # fmt: skip
        qd[A] = res.qd
        share = _SINGLE_SHARE if self.mode == "single" else motion_share(J_rel, qd)
        return RedundancyResult(qd, res.damping, res.sigma_min, res.task_residual, share)

    def _nullspace_preference(self, q: np.ndarray) -> np.ndarray:
        self._qd_null_age += 1
        if self._qd_null_age >= NULLSPACE_EVERY or self._qd_null is None:
            self._qd_null = self.nullspace_velocity(q)
            self._qd_null_age = 0
        return self._qd_null

    def nullspace_velocity(self, q: np.ndarray) -> np.ndarray:
        """(12,) z = −Σ kᵢ ∇Hᵢ over both arms, scaled down to `MAX_NULLSPACE_RATE`."""
        kin = self.kin
        z = np.empty(12)
        tool, part = (_WRIST_CENTRE[a] for a in ARMS)
        _nullspace_velocity(
            q, kin.position(tool), kin.position(part), kin.jacobian(tool), kin.jacobian(part),
            self._base_p, self._base_R, self._q_posture, self._mid, self._half, self._beta,
            self.gains, MAX_NULLSPACE_RATE, z,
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
def _nullspace_velocity(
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
    return _motion_share(J_rel, qd, _LEVER2)


@numba.njit(cache=True)
def _motion_share(J_rel, qd, lever2):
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
