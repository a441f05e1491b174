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

import numpy as np

from server.control.kinematics import DualArmModel
from server.control.objectives import ArmObjectives
from server.control.resolution import resolve
from server.control.spatial import cross3
from task_library.schema import RedundancySpec

ARMS = ("tool_arm", "part_arm")
MAX_NULLSPACE_RATE = 0.3  # [rad/s]: a barrier close to a limit must not swing the arms
NULLSPACE_EVERY = 4  # ticks (16 ms at 4 ms)
_LEVER2 = (1.0, 1.0, 1.0, 0.01, 0.01, 0.01)  # motion share weights: angular × (0.1 m)²
_WRIST_CENTRE = {a: f"{a}/wrist_centre" for a in ARMS}
_ZERO_3x6 = np.zeros((3, 6))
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
        self.base_R = {  # None where it is exactly the identity (no product needed)
            a: None if np.array_equal(R, np.eye(3)) else R
            for a, R in ((a, kin.layout.base(a).rotation) for a in ARMS)
        }
        self.base_p = {a: kin.layout.base(a).translation for a in ARMS}
        self.gains = {  # the objectives switched on, with their gains
            name: float(k) for name, k in redundancy.objectives.model_dump().items() if k
        }
        self._needs_wc_jacobian = "shoulder" in self.gains or "manipulability" in self.gains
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
        self._q_posture.setflags(write=False)  # replaced, never edited: the floats below hold
        self._q_posture_l = self._q_posture.tolist()

    def set_weights(self, tool_arm_weight: float, part_arm_weight: float) -> None:
        self.w_inv = np.concatenate(
            [np.full(6, 1.0 / tool_arm_weight), np.full(6, 1.0 / part_arm_weight)]
        )  # (12,) W⁻¹ diagonal
        # W = I (the default weights) needs no scaling of J: J · 1 is J, and skips a 6×12 product
        self._w_inv_or_none = None if bool((self.w_inv == 1.0).all()) else self.w_inv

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
                J_rel, t_world, self._w_inv_or_none, z=self._nullspace_preference(q),
                damping_max=red.damping_max, sigma_threshold=red.singular_value_threshold,
            )  # fmt: skip
            qd = res.qd
        else:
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
        z: list[float] = []  # arms in column order; floats: cheaper than numpy on 6-vectors
        kin = self.kin
        ql = q.tolist()
        for arm, obj in self.objectives.items():
            cols = self.cols[arm]
            Rb = self.base_R[arm]  # None: the arm's base has the world's axes
            wc = kin.position(_WRIST_CENTRE[arm]) - self.base_p[arm]
            if Rb is not None:  # into base axes
                wc = Rb.T.dot(wc)
            if self._needs_wc_jacobian:
                Jwc = kin.jacobian(_WRIST_CENTRE[arm])[:3, cols]  # (3, 6)
                if Rb is not None:
                    Jwc = Rb.T.dot(Jwc)
            else:
                Jwc = _ZERO_3x6  # the only objectives that need it are off
            g = obj.weighted_gradient(ql[cols], wc, Jwc, self._q_posture_l[cols], self.gains)
            z += [-gi for gi in g]
        n = max(map(abs, z))
        if n > MAX_NULLSPACE_RATE:
            s = MAX_NULLSPACE_RATE / n
            z = [zi * s for zi in z]
        return np.array(z)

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


def motion_share(J_rel: np.ndarray, qd: np.ndarray) -> tuple[float, float]:
    """(tool arm, part arm): each arm's twist J_arm q̇_arm · the relative twist (lever-weighted)."""
    tw_a, tw_b = J_rel[:, :6].dot(qd[:6]).tolist(), J_rel[:, 6:].dot(qd[6:]).tolist()
    sa = sb = 0.0
    for a, b, s in zip(tw_a, tw_b, _LEVER2, strict=True):
        c = (a + b) * s
        sa += a * c
        sb += b * c
    return sa, sb
