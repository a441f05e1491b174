"""One control tick of the task frame formalism on two arms seen as one 12-joint manipulator.

Per tick (DESIGN §2): read q, q̇ and the raw wrench → contact wrench in the task frame → hybrid
law per direction → tracking turns the frame → relative Jacobian and weighted damped least squares
(+ null-space objectives) → safety → joint velocity command. Stop conditions use only what a real
controller measures; the seam never enters here.

Frames: the task frame t is attached to the tool point (moves with it) or to the workpiece. The
commanded twist is that of the tool relative to the workpiece, at the task-frame origin, in task
axes. Force setpoints are the wrench the tool exerts on the workpiece, in task axes.

The tools are axisymmetric (ball stylus, burr): turning one about its own axis changes nothing at
the contact. So the component of the commanded rotation about the tool axis turns the task frame
on the tool ("frame spin", an angle ψ) instead of the wrist — a 2-D contour needs no A6 winding.

This is the hot path (budget: median ≤ 50 µs on the CI machine, where one small numpy call costs
~1 µs): per-move constants are folded in `CompiledMove`, 3-vectors use `cross3`/`norm3`, and
figures that cannot change (a parked arm's condition) are computed once per move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from scenes.arms import ToolSpec, rpy_to_matrix
from server.control.feed import AXIS_INDEX, FeedAdapter
from server.control.kinematics import DualArmModel
from server.control.objectives import ArmCondition, ArmObjectives
from server.control.resolution import resolve
from server.control.spatial import cross3, norm3, skew
from server.control.tracking import FrameTracker
from server.control.wrench import ContactWrenchEstimator
from task_library.schema import AXES, MoveSpec, RedundancySpec

Outcome = Literal[
    "completed",
    "joint_limit",
    "singularity",
    "force_limit",
    "contact_lost",
    "timeout",
    "unreachable",
    "aborted",
]
OUTCOMES: tuple[str, ...] = Outcome.__args__  # type: ignore[attr-defined]
ARMS = ("tool_arm", "part_arm")
_WRIST_CENTRE = {a: f"{a}/wrist_centre" for a in ARMS}  # frame names, built once (hot path)

_CONTACT_LOST_S = 0.05  # contact must be gone this long before `contact_lost` (debounce)
_STOP_LOOKAHEAD = 3.0  # the joint-limit damper looks this many periods beyond the servo delay
_FORCE_FILTER_S = 0.03  # low-pass of the compliance-deflection estimate [s]
_CLOSED_LOOP_DEG = 270.0  # `closed_loop` arms after the frame has turned this much
# ... and its start point is taken this far into the move, once the contact force has built up
# (the compliance deflects and the ball settles into a corner in the first millimetres)
_CLOSED_LOOP_START_M = 0.010
# Joints closer than this (fraction of range) to a limit get the look-ahead velocity damper. At
# the fastest joint speed (4.5 rad/s) the look-ahead covers < 0.1 rad, well inside this zone.
_DAMPER_ZONE = 0.05
# Industrial controllers limit joint acceleration; so does this one (it also keeps the inertia of
# the tool out of the force reading when a move starts). [rad/s²]
_MAX_JOINT_ACCEL = 8.0
# The null-space velocity is a preference, not a task: bounded so that a barrier close to a
# limit cannot swing the arms (it would also shake the tool through the relative task). [rad/s]
_MAX_NULLSPACE_RATE = 0.3
# ... and recomputed every this many ticks (16 ms at 4 ms: far faster than the objectives change)
_NULLSPACE_EVERY = 4
# Speed override on tight contours: the tracker's demanded turn rate is held at this fraction of
# the move's limit, the override never below the minimum, and it changes with this time constant.
_OVERRIDE_RATE_FRACTION = 0.8
_MIN_SPEED_OVERRIDE = 0.1
_OVERRIDE_TAU_S = 0.2
_ZERO_3x6 = np.zeros((3, 6))


@dataclass(frozen=True)
class CompiledMove:
    """A move in SI units with the per-tick constants of the hybrid law folded in."""

    name: str
    attached_to: Literal["tool", "workpiece"]
    R_offset: np.ndarray  # (3, 3) task frame axes in the tool-point / workpiece frame (absolute)
    p_offset: np.ndarray  # (3,) task origin in that frame [m] (absolute)
    force_mask: np.ndarray  # (6,) bool: force-controlled directions
    setpoint: np.ndarray  # (6,) m/s, rad/s for velocity; N, N·m for force
    velocity_part: np.ndarray  # (6,) setpoint where velocity-controlled, else 0
    force_gain: np.ndarray  # (6,) k_f/K_c [m/(N·s)] or k_τ/K_rot where force-controlled, else 0
    compliance_m_n: float  # 1 / K_c, the controller's model of the tool compliance [m/N]
    max_speed_m_s: float
    max_rate_rad_s: float
    spec: MoveSpec

    @staticmethod
    def from_spec(move: MoveSpec) -> CompiledMove:
        mask = np.zeros(6, dtype=bool)
        sp = np.zeros(6)
        for i, ax in enumerate(AXES):
            d = getattr(move.directions, ax)
            mask[i] = d.is_force
            if i < 3:
                sp[i] = d.force_n if d.is_force else d.velocity_mm_s / 1000.0
            else:
                sp[i] = d.torque_nm if d.is_force else np.deg2rad(d.velocity_deg_s)
        g = move.gains
        k_lin = g.force_gain_per_s / (g.compliance_n_mm * 1000.0)
        k_rot = g.torque_gain_per_s / np.rad2deg(g.rotational_compliance_nm_deg)
        gains = np.array([k_lin] * 3 + [k_rot] * 3)
        for a in (mask, sp):
            a.setflags(write=False)
        return CompiledMove(
            name=move.name,
            attached_to=move.task_frame.attached_to,
            R_offset=rpy_to_matrix(np.deg2rad(move.task_frame.pose.rpy_deg)),
            p_offset=np.array(move.task_frame.pose.xyz_mm) / 1000.0,
            force_mask=mask,
            setpoint=sp,
            velocity_part=np.where(mask, 0.0, sp),
            force_gain=np.where(mask, gains, 0.0),
            compliance_m_n=1.0 / (g.compliance_n_mm * 1000.0),
            max_speed_m_s=move.limits.max_speed_mm_s / 1000.0,
            max_rate_rad_s=float(np.deg2rad(move.limits.max_angular_speed_deg_s)),
            spec=move,
        )


class Tick(NamedTuple):
    qd_cmd: np.ndarray  # (12,) [rad/s]
    outcome: str | None  # set when the move ends (completed or a safety stop)
    reason: str


class TaskController:
    """Runs moves one after another on a `DualArmModel`; the caller owns the loop."""

    def __init__(
        self,
        kin: DualArmModel,
        tool: ToolSpec,
        redundancy: RedundancySpec,
        control_period_s: float,
        *,
        delay_samples: int = 1,
    ) -> None:
        self.kin = kin
        self.tool = tool
        self.dt = control_period_s
        self.redundancy = redundancy
        self.mode = redundancy.mode
        self.estimator = ContactWrenchEstimator(tool.payload_mass_kg, tool.payload_com_in_sensor_m)
        self.objectives = {a: ArmObjectives(kin.arms[a].spec) for a in ARMS}
        self._cols = {a: kin.arms[a].cols for a in ARMS}
        self._base_R = {a: kin.layout.base(a).rotation for a in ARMS}
        self._base_p = {a: kin.layout.base(a).translation for a in ARMS}
        self._base_R_is_eye = {a: bool(np.allclose(self._base_R[a], np.eye(3))) for a in ARMS}
        # sensor origin in the tool-point frame (same axes: it sits back along the tool's z)
        self._p_tp_sensor = -tool.tool_point_in_sensor.translation
        self._T_w_wp_fixed: np.ndarray | None = None
        self._single_share = {"tool_arm": 1.0, "part_arm": 0.0}
        self._near_limits = False
        self._qd_prev = np.zeros(12)
        self.speed_override = 1.0
        self._override_alpha = control_period_s / (_OVERRIDE_TAU_S + control_period_s)
        self._z: np.ndarray | None = None
        self._z_age = 0
        self._objective_gains = {  # the objectives switched on, with their gains
            name: float(k) for name, k in redundancy.objectives.model_dump().items() if k
        }
        self.q_posture = kin.home()
        self._dqd_max = _MAX_JOINT_ACCEL * control_period_s
        self._lookahead_s = (delay_samples + _STOP_LOOKAHEAD) * control_period_s
        self._inv_span = 1.0 / (kin.upper - kin.lower)
        self._inv_vmax = 1.0 / (0.9 * kin.velocity_limit)  # keep 10 % below the servo's clip
        self._holder_on_arm = kin.holder == "part_arm"
        self._f_alpha = control_period_s / (_FORCE_FILTER_S + control_period_s)
        self.set_weights(redundancy.tool_arm_weight, redundancy.part_arm_weight)
        # task frame state, in the tool-point frame (or the workpiece frame): R = Rz(ψ) R0, where
        # ψ (tool frames only) is the tracking turn about the tool's axis, kept for the whole run
        self._R0 = np.eye(3)
        self._spins = True
        self._p_att = np.zeros(3)
        self.spin_rad = 0.0
        self.move: CompiledMove | None = None
        self.tracker: FrameTracker | None = None
        self.feed: FeedAdapter | None = None
        # latest figures, read by the session for telemetry (copied there, never mutated outside)
        self.wrench_task = np.zeros(6)
        self.twist_cmd_task = np.zeros(6)
        self.twist_meas_task = np.zeros(6)
        self.T_world_task = np.eye(4)
        self.conditions: dict[str, ArmCondition] = {}
        self.damping = 0.0
        self.sigma_min = 0.0
        self.task_residual = 0.0
        self.arm_twist_along_relative = {"tool_arm": 0.0, "part_arm": 0.0}
        self.contact = False
        self._defl_filtered = np.zeros(3)

    @staticmethod
    def min_margin(kin: DualArmModel, q: np.ndarray) -> float:
        """Smallest distance of any joint to a limit, as a fraction of its range."""
        return float(np.min(np.minimum(q - kin.lower, kin.upper - q) / (kin.upper - kin.lower)))

    # --- configuration, applied between ticks by the loop (single writer) -----------------
    def set_weights(self, tool_arm_weight: float, part_arm_weight: float) -> None:
        self.w_inv = np.concatenate(
            [np.full(6, 1.0 / tool_arm_weight), np.full(6, 1.0 / part_arm_weight)]
        )

    @property
    def R_att_task(self) -> np.ndarray:
        """Task axes in the attachment frame (tool point or workpiece), spin included."""
        if not self.spin_rad or not self._spins:
            return self._R0
        c, s = math.cos(self.spin_rad), math.sin(self.spin_rad)
        return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))) @ self._R0  # Rz(ψ) R0

    def start_move(self, move: CompiledMove, q: np.ndarray) -> None:
        """Begin `move` from configuration q.

        The move's task frame is its pose, absolute in the frame it is attached to (one meaning,
        `task_library.schema.TaskFrameSpec`): in the workpiece frame, or in the tool-point frame.
        It is never composed with the frame that ran before. The one thing a tool frame carries
        from move to move is the frame spin ψ: the turn about the (axisymmetric) tool's own axis
        that tracking gives the frame instead of A6 — it stands for a turn of the tool, so the
        tool frame keeps it, as it would keep a turn of A6."""
        self.kin.update(q)
        self._R0 = move.R_offset
        self._p_att = move.p_offset
        self._spins = move.attached_to == "tool"  # a workpiece frame stays as taught
        self._has_offset = bool(self._p_att.any())
        # spin axis (the tool's z in task axes), constant during the move
        self._z_tool_in_task = self._R0.T[:, 2].tolist()
        self.move = move
        self._z = None  # the null-space preference is recomputed at the first tick
        self.speed_override = 1.0
        spec = move.spec
        trans_vel = [i for i in range(3) if not move.force_mask[i]]
        tangent = max(trans_vel, key=lambda i: abs(move.setpoint[i])) if trans_vel else 0
        normals = [i for i in range(3) if move.force_mask[i]]
        normal = max(normals, key=lambda i: abs(move.setpoint[i])) if normals else None
        self.feed = None
        if spec.feed.enabled:
            a = AXIS_INDEX[spec.feed.axis]
            self.feed = FeedAdapter(spec.feed, float(move.setpoint[a]), self.dt)
        self.tracker = None
        if spec.tracking.mode != "off":
            self.tracker = FrameTracker(
                mode=spec.tracking.mode,
                gain_per_s=spec.tracking.gain_per_s,
                feedforward=spec.tracking.feedforward,
                tangent_axis=tangent,
                normal_axis=normal,
                normal_sign=float(np.sign(move.setpoint[normal])) if normal is not None else 1.0,
                rotation_mask=np.array([a in spec.tracking.axes for a in ("rx", "ry", "rz")]),
                chord_m=spec.tracking.chord_mm / 1000.0,
                min_force_n=spec.contact_threshold_n,
                max_rate_rad_s=move.max_rate_rad_s,
            )
        self.t_move = 0.0
        self.distance_m = 0.0
        self.angle_rad = 0.0
        self.closest_return_m = math.inf
        self._contact_seen = False
        self._no_contact_s = 0.0
        self._p_wp_start: np.ndarray | None = None
        self.conditions = self.arm_conditions(q)
        self._stop_checks = self._compile_stop(spec)

    def tare(self, wrench_raw: np.ndarray, q: np.ndarray) -> None:
        """Sensor bias in free air (call before the first contact). q becomes the posture
        reference of the null-space posture objective."""
        self.q_posture = np.array(q, dtype=float)
        self.kin.update(q)
        self.estimator.tare(wrench_raw, self.kin.rotation("tool_arm/ft_site"))

    # --- the tick ------------------------------------------------------------------------
    def tick(self, q: np.ndarray, qd: np.ndarray, wrench_raw: np.ndarray) -> Tick:
        move = self.move
        assert move is not None, "start_move first"
        if not math.isfinite(float(q.sum() + qd.sum() + wrench_raw.sum())):
            return Tick(np.zeros(12), "aborted", "non-finite measurement")
        kin = self.kin
        kin.update(q)
        dt = self.dt
        T_w_tp = kin.pose("tool_arm/tool_point")
        R_w_tp, p_w_tp = T_w_tp[:3, :3], T_w_tp[:3, 3]
        if self._holder_on_arm or self._T_w_wp_fixed is None:
            T_w_wp = kin.pose("workpiece")
            if not self._holder_on_arm:
                self._T_w_wp_fixed = T_w_wp.copy()  # clamped on the table: it never moves
        else:
            T_w_wp = self._T_w_wp_fixed
        R_w_wp, p_w_wp = T_w_wp[:3, :3], T_w_wp[:3, 3]
        R_att = self.R_att_task
        if move.attached_to == "tool":
            R = R_w_tp @ R_att
            p = p_w_tp + R_w_tp @ self._p_att if self._has_offset else p_w_tp
        else:
            R, p = R_w_wp @ R_att, p_w_wp + R_w_wp @ self._p_att

        # relative Jacobian at the task origin, world axes: tool minus workpiece      (6, 12)
        J_rel = kin.jacobian("tool_arm/tool_point")
        if move.attached_to == "workpiece" or self._has_offset:
            J_rel[:3] -= skew(p - p_w_tp) @ J_rel[3:]
        if self._holder_on_arm:
            J_wp = kin.jacobian("workpiece")
            J_rel -= J_wp
            J_rel[:3] += skew(p - p_w_wp) @ J_wp[3:]
        tw_meas = (J_rel @ qd).reshape(2, 3) @ R  # rows: Rᵀv, Rᵀω              (2, 3)

        # contact wrench (tool on workpiece) in the task frame, about the task origin. The
        # sensor frame is the tool-point frame shifted back along its z: same axes.
        R_t_s = R_att.T if move.attached_to == "tool" else R.T @ R_w_tp
        fm = self.estimator.contact_wrench(wrench_raw, R_w_tp).reshape(2, 3) @ R_t_s.T
        f_t = fm[0]
        fm[1] += cross3(R_t_s @ self._p_tp_sensor - R.T @ (p - p_w_tp), f_t)
        wrench = fm.ravel()
        fl = f_t.tolist()
        force_n = math.sqrt(fl[0] ** 2 + fl[1] ** 2 + fl[2] ** 2)
        self.contact = force_n > move.spec.contact_threshold_n

        # hybrid law per direction: velocity setpoint, or velocity from the force error
        ov = self.speed_override
        t_cmd = move.velocity_part * ov + move.force_gain * (move.setpoint - wrench)
        if self.feed is not None:  # deburring: the feed follows the force resisting it
            a = self.feed.axis
            t_cmd[a] = self.feed.update(fl[a] * self.feed.sign) * ov
        tl = t_cmd.tolist()
        nv = math.sqrt(tl[0] ** 2 + tl[1] ** 2 + tl[2] ** 2)
        if nv > move.max_speed_m_s:
            t_cmd[:3] *= move.max_speed_m_s / nv
        w = tl[3:]
        if self.tracker is not None:
            # contact point: the rigid tool point minus the compliance deflection F / K_c,
            # low-passed (no sensor noise in the chord) in the workpiece frame: filtered in task
            # axes it would go stale, and jump, whenever the frame turns
            defl_wp = (R @ f_t) @ R_w_wp * move.compliance_m_n
            self._defl_filtered += self._f_alpha * (defl_wp - self._defl_filtered)
            if self.contact:
                p_contact_wp = ((p_w_tp - p_w_wp) @ R_w_wp - self._defl_filtered).tolist()
                wt = self.tracker.update(p_contact_wp, R_w_wp.T @ R, fl, dt)
                w = [w[i] + wt[i] for i in range(3)]
                self._update_speed_override(move.max_rate_rad_s)
            else:
                self.tracker.reset_trail()
        nw = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
        if nw > move.max_rate_rad_s:
            w = [c * move.max_rate_rad_s / nw for c in w]
        t_cmd[3:] = w

        # frame spin: rotation about the (axisymmetric) tool's axis turns the frame, not A6
        spin_rate = 0.0
        if move.attached_to == "tool":
            z = self._z_tool_in_task
            spin_rate = w[0] * z[0] + w[1] * z[1] + w[2] * z[2]
            if spin_rate:
                w = [w[i] - spin_rate * z[i] for i in range(3)]
                self.spin_rad += spin_rate * dt
        t_world = np.concatenate((R @ t_cmd[:3], R @ np.array(w)))

        qd_cmd = self._resolve(J_rel, t_world, q, R_w_wp)
        outcome, reason = self._safety(q, qd_cmd, force_n)
        if outcome is None:
            qd_cmd = self._limit_velocities(q, qd_cmd)
            outcome, reason = self._stop_conditions(tw_meas, spin_rate, force_n, p, p_w_wp, R_w_wp)
        self.t_move += dt
        # figures for telemetry
        self.wrench_task = wrench
        self.twist_cmd_task = t_cmd
        self.twist_meas_task = tw_meas.ravel()
        self._R_world_task, self._p_world_task = R, p
        if outcome is not None and outcome != "completed":
            qd_cmd = np.zeros(12)
            self._qd_prev = qd_cmd
        return Tick(qd_cmd, outcome, reason)

    # --- pieces of the tick --------------------------------------------------------------
    def _update_speed_override(self, max_rate_rad_s: float) -> None:
        """Slow the move down where the contour turns faster than the frame may (v·κ above the
        rate limit): the tracking error would otherwise grow without bound. The override is set
        so that the tracker's demanded rate settles at _OVERRIDE_RATE_FRACTION of the limit, and
        goes back to 1 where the contour straightens (like a robot's speed override)."""
        demand = self.tracker.rate_demand  # type: ignore[union-attr]
        limit = _OVERRIDE_RATE_FRACTION * max_rate_rad_s
        target = 1.0 if demand <= 0.0 else min(1.0, self.speed_override * limit / demand)
        target = max(_MIN_SPEED_OVERRIDE, target)
        self.speed_override += self._override_alpha * (target - self.speed_override)

    def _resolve(self, J_rel, t_world, q, R_w_wp) -> np.ndarray:
        red = self.redundancy
        A, B = self._cols["tool_arm"], self._cols["part_arm"]
        if self.mode == "relative":
            res = resolve(
                J_rel, t_world, self.w_inv, z=self._nullspace_preference(q),
                damping_max=red.damping_max, sigma_threshold=red.singular_value_threshold,
            )  # fmt: skip
            qd = res.qd
        else:
            qd = np.zeros(12)
            t_arm = t_world
            if self.mode == "feedforward":
                qd[B] = self._part_motion(R_w_wp)
                if red.part_motion.feedforward_to_tool:
                    # the part's own motion moved to the task frame: J_rel,B q̇_B (sign included)
                    t_arm = t_world - J_rel[:, B] @ qd[B]
            res = resolve(
                J_rel[:, A], t_arm, None,
                damping_max=red.damping_max, sigma_threshold=red.singular_value_threshold,
            )  # fmt: skip
            qd[A] = res.qd
        self.damping, self.sigma_min, self.task_residual = (
            res.damping,
            res.sigma_min,
            res.task_residual,
        )
        if self.mode == "single":
            self.arm_twist_along_relative = self._single_share
        else:
            # motion share: each arm's twist projected on the relative twist they produce together
            # (angular ×0.1 m, a characteristic lever). Null-space motion — both arms moving
            # together — cancels in the sum and does not count as producing the task.
            ta = (J_rel[:, A] @ qd[A]).tolist()
            tb = (J_rel[:, B] @ qd[B]).tolist()
            lever2 = (1.0, 1.0, 1.0, 0.01, 0.01, 0.01)
            ab = [(a + b) * s for a, b, s in zip(ta, tb, lever2, strict=True)]
            self.arm_twist_along_relative = {
                "tool_arm": sum(a * c for a, c in zip(ta, ab, strict=True)),
                "part_arm": sum(b * c for b, c in zip(tb, ab, strict=True)),
            }
        return qd

    def _nullspace_preference(self, q: np.ndarray) -> np.ndarray:
        """z, recomputed every `_NULLSPACE_EVERY` ticks and held in between: the objectives
        change over hundreds of ms, and z is only a preference (its projection onto the task's
        null space is redone every tick with the current Jacobian)."""
        self._z_age += 1
        if self._z_age >= _NULLSPACE_EVERY or self._z is None:
            self._z = self._nullspace_velocity(q)
            self._z_age = 0
        return self._z

    def _nullspace_velocity(self, q: np.ndarray) -> np.ndarray:
        z = np.zeros(12)
        for arm, obj in self.objectives.items():
            cols = self._cols[arm]
            Rb = self._base_R[arm]
            wc = Rb.T @ (self.kin.position(_WRIST_CENTRE[arm]) - self._base_p[arm])
            if "shoulder" in self._objective_gains or "manipulability" in self._objective_gains:
                Jwc = Rb.T @ self.kin.jacobian(_WRIST_CENTRE[arm])[:3, cols]
            else:
                Jwc = _ZERO_3x6  # the only objective that needs it is off
            z[cols] = obj.weighted_gradient(
                q[cols].tolist(), wc, Jwc, self.q_posture[cols], self._objective_gains
            )
        z *= -1.0  # z = −Σ kᵢ ∇Hᵢ
        n = float(np.abs(z).max())
        return z * (_MAX_NULLSPACE_RATE / n) if n > _MAX_NULLSPACE_RATE else z

    def _part_motion(self, R_w_wp: np.ndarray) -> np.ndarray:
        """Feedforward mode: part-arm joint velocities that turn the part about its axis."""
        pm = self.redundancy.part_motion
        B = self._cols["part_arm"]
        omega_w = np.deg2rad(pm.speed_deg_s) * (R_w_wp @ np.array(pm.axis_in_workpiece))
        pivot_w = R_w_wp @ (np.array(pm.pivot_in_workpiece_mm) / 1000.0)  # pivot − origin
        # twist at the workpiece origin of a turn about an axis through the pivot
        twist = np.concatenate([-cross3(omega_w, pivot_w), omega_w])
        J = self.kin.jacobian("workpiece")[:, B]
        return resolve(J, twist, np.ones(6)).qd

    def _condition(self, arm: str, q_list: list[float], margin: float) -> ArmCondition:
        wc = self.kin.position(_WRIST_CENTRE[arm]) - self._base_p[arm]
        if self._base_R_is_eye[arm]:
            xy = wc.tolist()[:2]
        else:
            xy = (wc @ self._base_R[arm]).tolist()[:2]
        k = 0 if arm == "tool_arm" else 6
        return self.objectives[arm].condition(q_list[k + 2], q_list[k + 4], xy, margin)

    def arm_conditions(self, q: np.ndarray) -> dict[str, ArmCondition]:
        """Condition of both arms at q (kinematics must be updated at q)."""
        frac = (np.minimum(q - self.kin.lower, self.kin.upper - q) * self._inv_span).tolist()
        ql = q.tolist()
        return {
            "tool_arm": self._condition("tool_arm", ql, min(frac[:6])),
            "part_arm": self._condition("part_arm", ql, min(frac[6:])),
        }

    def _moving_arms(self) -> tuple[str, ...]:
        return ("tool_arm",) if self.mode == "single" else ARMS

    def _safety(self, q, qd_cmd, force_n) -> tuple[str | None, str]:
        spec = self.move.spec  # type: ignore[union-attr]
        if not math.isfinite(float(qd_cmd.sum())):
            return "aborted", "non-finite joint command"
        if force_n > spec.limits.max_force_n:
            return "force_limit", (
                f"contact force {force_n:.1f} N above the limit {spec.limits.max_force_n} N"
            )
        lo, hi = self.kin.lower, self.kin.upper
        frac_np = np.minimum(q - lo, hi - q) * self._inv_span  # (12,) distance to nearer limit
        frac = frac_np.tolist()
        ql = q.tolist()
        self.conditions["tool_arm"] = self._condition("tool_arm", ql, min(frac[:6]))
        if self.mode != "single":
            self.conditions["part_arm"] = self._condition("part_arm", ql, min(frac[6:]))
        margin = spec.limits.joint_margin_stop
        self._near_limits = min(frac) < _DAMPER_ZONE
        if min(frac) < margin:
            near_lo = (q - lo) * self._inv_span < margin
            near_hi = (hi - q) * self._inv_span < margin
            toward = (near_lo & (qd_cmd < 0)) | (near_hi & (qd_cmd > 0))
            if toward.any():
                j = int(np.argmax(toward))
                return "joint_limit", f"{self.kin.joint_names[j]} within {margin:.0%} of its limit"
        min_m = self.redundancy.min_manipulability
        if min_m > 0:
            for arm in self._moving_arms():
                c = self.conditions[arm]
                if c.manipulability < min_m:
                    return (
                        "singularity",
                        f"{arm} manipulability {c.manipulability:.4f} below {min_m}",
                    )
        if self.sigma_min < 0.2 * self.redundancy.singular_value_threshold:
            return "singularity", (
                f"smallest singular value {self.sigma_min:.4f} of the task Jacobian"
            )
        if spec.require_contact:
            if self.contact:
                self._contact_seen = True
                self._no_contact_s = 0.0
            elif self._contact_seen:
                self._no_contact_s += self.dt
                if self._no_contact_s >= _CONTACT_LOST_S:
                    return "contact_lost", f"contact force below {spec.contact_threshold_n} N"
        return None, ""

    def _limit_velocities(self, q, qd_cmd) -> np.ndarray:
        """Scale the whole command (keeping its direction) into the velocity limits and, near a
        limit, so that no joint can reach it within the servo's delay + a few periods."""
        # acceleration limit, keeping the direction of the change
        dq = qd_cmd - self._qd_prev
        step = float(np.abs(dq).max())
        if step > self._dqd_max:
            qd_cmd = self._qd_prev + dq * (self._dqd_max / step)
        scale = float((np.abs(qd_cmd) * self._inv_vmax).max())
        if scale > 1.0:
            qd_cmd = qd_cmd / scale
        if self._near_limits:
            lo, hi = self.kin.lower, self.kin.upper
            room = np.where(qd_cmd > 0, hi - q, q - lo)
            over = np.abs(qd_cmd) * self._lookahead_s / np.maximum(room, 1e-9)
            qd_cmd = qd_cmd / max(1.0, float(over.max()))
        self._qd_prev = qd_cmd
        return qd_cmd

    @staticmethod
    def _compile_stop(spec: MoveSpec) -> list[tuple[str, str, float]]:
        st = spec.stop
        checks: list[tuple[str, str, float]] = []
        if st.force_above_n is not None:
            checks.append(("force_above", f"force above {st.force_above_n} N", st.force_above_n))
        if st.force_below_n is not None:
            checks.append(("force_below", f"force below {st.force_below_n} N", st.force_below_n))
        if st.distance_mm is not None:
            checks.append(("distance", f"{st.distance_mm} mm travelled", st.distance_mm / 1000.0))
        if st.angle_deg is not None:
            checks.append(("angle", f"turned {st.angle_deg}°", math.radians(st.angle_deg)))
        if st.closed_loop:
            checks.append(("closed_loop", "back at the start after a closed loop", 0.0))
        if st.time_s is not None:
            checks.append(("time", f"{st.time_s} s elapsed", st.time_s))
        if st.contact_lost:
            checks.append(("contact_lost", "contact lost", 0.0))
        return checks

    def _stop_conditions(
        self, tw_meas, spin_rate, force_n, p, p_w_wp, R_w_wp
    ) -> tuple[str | None, str]:
        spec = self.move.spec  # type: ignore[union-attr]
        dt = self.dt
        # measured progress of the task frame relative to the workpiece
        self.distance_m += norm3(tw_meas[0]) * dt
        w = tw_meas[1].tolist()
        z = self._z_tool_in_task
        w_frame = [w[i] + spin_rate * z[i] for i in range(3)]  # tool rotation + frame spin
        self.angle_rad += math.sqrt(w_frame[0] ** 2 + w_frame[1] ** 2 + w_frame[2] ** 2) * dt
        results: list[bool] = []
        for kind, _, value in self._stop_checks:
            if kind == "force_above":
                ok = force_n > value
            elif kind == "force_below":
                ok = force_n < value
            elif kind == "distance":
                ok = self.distance_m >= value
            elif kind == "angle":
                ok = self.angle_rad >= value
            elif kind == "time":
                ok = self.t_move >= value
            elif kind == "contact_lost":
                ok = not self.contact
            else:  # closed_loop: stop at the closest return to the start point
                p_wp = (p - p_w_wp) @ R_w_wp
                if self._p_wp_start is None and self.distance_m >= _CLOSED_LOOP_START_M:
                    self._p_wp_start = p_wp
                ok = False
                if (
                    self._p_wp_start is not None
                    and math.degrees(self.angle_rad) >= _CLOSED_LOOP_DEG
                ):
                    d = norm3(p_wp - self._p_wp_start)
                    if d < 0.005:
                        ok = d > self.closest_return_m + 1e-5 or d < 2e-4
                        self.closest_return_m = min(self.closest_return_m, d)
            results.append(ok)
        hit = any(results) if spec.stop.combine == "any" else all(results)
        if hit:
            met = [c[1] for c, ok in zip(self._stop_checks, results, strict=True) if ok]
            return "completed", "; ".join(met)
        if self.t_move + dt > spec.max_duration_s:
            return "timeout", f"no stop condition met within {spec.max_duration_s} s"
        return None, ""
