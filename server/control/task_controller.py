"""One control tick of the task frame formalism on two arms seen as one 12-joint manipulator.

The tick composes stages, each a module with one job, with the data passed explicitly:

    task_frame    pose of the task frame, relative Jacobian at its origin, measured twist and
                  contact wrench in task axes
    hybrid_law    velocity setpoint, or velocity from the force error, per direction; clamps;
                  frame spin about the tool's axis
    tracking      the frame turns onto the measured tangent / normal; speed override
    redundancy    weighted damped least squares + null-space objectives → 12 joint velocities
    stall         a blocked tool (no motion along the tangent, force rising): hold the frame,
                  end the move `blocked`
    safety        run-ending checks; joint acceleration/velocity/near-limit scaling
    stop_conditions  the move's own end (`completed`) or its time limit (`timeout`)

and returns one `TickReport` with everything telemetry records. Stop conditions use only what
a real controller measures; the seam never enters here.

The stages' arithmetic runs as one compiled pass (`control_pass`, which calls each stage's
kernel in this order): the tick updates pinocchio at q, hands the pass the stages' state, and
turns its verdict into the typed outcome with its reason.

Frames: the commanded twist is that of the tool relative to the workpiece, at the task-frame
origin, in task axes. Force setpoints are the wrench the tool exerts on the workpiece, in task
axes. The moves arrive compiled (`move.CompiledMove`, SI); nothing here reads a preset.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from scenes.arms import ToolSpec
from server.compiled_record import record
from server.control import control_pass as cp
from server.control.feed import FeedAdapter, FeedSettings
from server.control.kinematics import DualArmModel
from server.control.move import CompiledMove, normal_sign
from server.control.objectives import ArmCondition
from server.control.redundancy import ARMS, RedundancyResolver
from server.control.safety import (
    DAMPER_ZONE,
    OUTCOMES,
    VERDICT_OK,
    ArmConditions,
    ArmMonitor,
    ContactWatch,
    Outcome,
    SafetyLimits,
    SafetyMonitor,
    Stop,
    VelocityLimiter,
)
from server.control.stall import StallDetector
from server.control.stop_conditions import (
    STOP_COMPLETED,
    STOP_TIMEOUT,
    MoveProgress,
    stop_check,
)
from server.control.task_frame import FrameOnAttachment, start_frame
from server.control.tracking import ContactPointFilter, FrameTracker, SpeedOverride
from server.control.wrench import ContactWrenchEstimator
from task_library.schema import RedundancySpec

__all__ = ["ARMS", "OUTCOMES", "CompiledMove", "Outcome", "TaskController", "TickReport"]

_TOOL_POINT = "tool_arm/tool_point"
_FORCE_FILTER_S = 0.03  # low-pass of the contact-point estimate (tool point − deflection) [s]
# Speed override on tight contours: the tracker's demanded turn rate is held at this fraction of
# the move's limit, the override never below the minimum, and it rises with this time constant.
_OVERRIDE_RATE_FRACTION = 0.8
_MIN_SPEED_OVERRIDE = 0.1
_OVERRIDE_TAU_S = 0.2
# It falls with this one: at 50 mm/s on r = 35 mm (ω = 82°/s against the ring's 30°/s limit)
# the 0.2 s low-pass let the frame fall 10° behind at the start. The demand it answers is
# measured over the chord — half a 3 mm chord is 30 ms at 50 mm/s, plus the contact point's
# 30 ms filter — so it falls at about that rate, not faster than its own effect can show.
# Measured on the generality suite (rings at 50 mm/s, max; a wall at 20 mm/s, max): 0.02 s
# 5.1–5.3° / 4.6°, 0.05 s 5.2–5.3° / 3.5°, 0.1 s 5.6–6.0° / 3.4°. With the curvature filter
# only: the integral feed-forward's demand is the angle error itself (no curvature ahead), and
# falling that fast it lost the contact deburring at 5 N and 10 mm/s (the cutter riding a 2 mm
# burr: force below 2 N) and stopped `ring_3d_feedforward` on an offset part-arm base at a
# singularity 0.5 s into the track.
_OVERRIDE_TAU_DOWN_S = 0.05
_WRIST_CENTRES = tuple(f"{a}/wrist_centre" for a in ARMS)
# a move without deburring's feed law hands the compiled pass this one's state (it skips it)
_NO_FEED = FeedSettings(0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0)
_ZERO6 = np.zeros(6)
_ZERO12 = np.zeros(12)
for _a in (_ZERO6, _ZERO12):
    _a.setflags(write=False)


def _block(start: int, shape: tuple[int, ...]):
    n = int(np.prod(shape))
    return property(lambda self: self.values[start : start + n].reshape(shape))


def _value(index: int, kind=float):
    return property(lambda self: kind(self.values[index]))


class TickReport(NamedTuple):
    """Everything one tick decided and measured. `values` is the compiled pass's buffer (the
    tick's own, never reused; its layout: `control_pass`), which telemetry copies whole; the
    properties read it (arrays are views of it)."""

    values: np.ndarray  # (control_pass.OUT_WIDTH,)
    outcome: Outcome | None  # set when the move ends (completed or a safety stop)
    reason: str

    qd_cmd = _block(cp.QD, (12,))  # joint velocity command [rad/s]
    wrench_task = _block(cp.WRENCH, (6,))  # measured contact wrench, tool on workpiece, task axes
    twist_cmd_task = _block(cp.TWIST_CMD, (6,))  # commanded relative twist (before the spin split)
    twist_meas_task = _block(cp.TWIST_MEAS, (6,))  # measured relative twist [m/s, rad/s]
    R_world_task = _block(cp.R_TASK, (3, 3))
    p_world_task = _block(cp.P_TASK, (3,))  # [m]
    damping = _value(cp.DAMPING)
    sigma_min = _value(cp.SIGMA_MIN)
    task_residual = _value(cp.TASK_RESIDUAL)
    tracking_angle_error_rad = _value(cp.ANGLE_ERROR)
    feed_force_n = _value(cp.FEED_FORCE)  # the feed law's filtered force (0 without it)
    speed_override = _value(cp.SPEED_OVERRIDE)
    contact = _value(cp.CONTACT, bool)  # contact force above the move's threshold
    force_n = _value(cp.FORCE_N)  # |contact force| [N]

    @property
    def motion_share(self) -> tuple[float, float]:
        """(tool arm, part arm)."""
        return float(self.values[cp.SHARE_TOOL]), float(self.values[cp.SHARE_PART])

    @property
    def conditions(self) -> ArmConditions:
        f = self.values[cp.OUT_CONDITIONS].tolist()
        return ArmConditions(ArmCondition(*f[:5]), ArmCondition(*f[5:]))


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
        payload: tuple[float, np.ndarray] | None = None,
    ) -> None:
        """payload: (mass [kg], centre of mass in the sensor frame [m]) for gravity compensation,
        e.g. from a load identification; the tool's catalogue data when None."""
        self.kin = kin
        self.tool = tool
        self.dt = control_period_s
        self.mode = redundancy.mode
        mass, com = payload or (tool.payload_mass_kg, tool.payload_com_in_sensor_m)
        self.estimator = ContactWrenchEstimator(mass, com)
        self.redundancy = RedundancyResolver(kin, redundancy)
        self.monitor = ArmMonitor(kin, self.redundancy.objectives)
        self.safety = SafetyMonitor(
            kin,
            moving_arms=("tool_arm",) if self.mode == "single" else ARMS,
            min_manipulability=redundancy.min_manipulability,
            sigma_threshold=redundancy.singular_value_threshold,
        )
        self.limiter = VelocityLimiter(kin, control_period_s, delay_samples=delay_samples)
        lim = self.limiter
        self._limiter = (lim.qd_prev, lim.dqd_max, lim.inv_vmax, lim.lookahead_s, DAMPER_ZONE)
        self._qd_part = np.zeros(6)  # feedforward: the part arm's own motion of this tick
        self._delay_samples = delay_samples
        self.contact_point = ContactPointFilter(control_period_s, _FORCE_FILTER_S)
        # sensor origin in the tool-point frame (same axes: it sits back along the tool's z)
        self._p_tp_sensor = -tool.tool_point_in_sensor.translation
        self._holder_on_arm = kin.holder == "part_arm"
        # the arm columns of the tool point, the workpiece and the wrist centres (`control_pass`
        # makes their Jacobians from the joints')
        self._columns = tuple(
            kin.columns(f) for f in (_TOOL_POINT, "workpiece", *_WRIST_CENTRES)
        )  # fmt: skip
        self._wp_fixed: tuple[np.ndarray, np.ndarray] | None = None
        self.move: CompiledMove | None = None
        self.frame: FrameOnAttachment | None = None
        self.tracker: FrameTracker | None = None
        self.feed: FeedAdapter | None = None
        self.last_report: TickReport | None = None
        # a move without tracking hands the compiled pass this tracker's arrays (it skips them)
        self._no_tracker = FrameTracker(
            mode="off", gain_per_s=0.0, feedforward=False, tangent_axis=0, normal_axis=None,
            normal_sign=1.0, rotation_mask=np.zeros(3), chord_m=1e-3, min_force_n=0.0,
            max_rate_rad_s=0.0,
        )  # fmt: skip

    @staticmethod
    def min_margin(kin: DualArmModel, q: np.ndarray) -> float:
        """Smallest distance of any joint to a limit, as a fraction of its range."""
        return float(np.min(np.minimum(q - kin.lower, kin.upper - q) / (kin.upper - kin.lower)))

    # --- configuration, applied between ticks by the loop (single writer) -----------------
    def set_weights(self, tool_arm_weight: float, part_arm_weight: float) -> None:
        self.redundancy.set_weights(tool_arm_weight, part_arm_weight)

    def arm_conditions(self, q: np.ndarray) -> ArmConditions:
        """Condition of both arms at q (updates the kinematics at q)."""
        self.kin.update(q)
        return self.monitor.conditions(q)[0]

    def start_move(self, move: CompiledMove, q: np.ndarray) -> None:
        """Begin `move` from configuration q. Its task frame is its pose, absolute in the frame it
        is attached to; only the frame spin carries over (`task_frame.start_frame`)."""
        self.kin.update(q)
        self.frame = start_frame(move.attached_to, move.R_offset, move.p_offset, self.frame)
        self.move = move
        self.redundancy.restart()
        dt = self.dt
        self.feed = None
        if move.feed is not None:
            self.feed = FeedAdapter(move.feed, float(move.setpoint[move.feed.axis]), dt)
        self.tracker = None
        self.stall = None
        if move.tracking is not None and move.normal_axis is not None:
            self.stall = StallDetector(
                dt,
                force_setpoint_n=abs(float(move.setpoint[move.normal_axis])),
                max_force_n=move.max_force_n,
            )
        if (tr := move.tracking) is not None:
            self.tracker = FrameTracker(
                mode=tr.mode,
                gain_per_s=tr.gain_per_s,
                feedforward=tr.feedforward,
                curvature_model=tr.curvature_model,
                tangent_axis=move.tangent_axis,
                normal_axis=move.normal_axis,
                normal_sign=normal_sign(move),
                rotation_mask=np.array(tr.rotation_mask),
                chord_m=tr.chord_m,
                min_force_n=move.contact_threshold_n,
                max_rate_rad_s=move.max_rate_rad_s,
                lead_s=self._delay_samples * dt,
            )
        # the curvature filter takes tool point and deflection through one low-pass, the integral
        # feed-forward the tool point as it is (`ContactPointFilter` says why)
        curvature = self.tracker is not None and self.tracker.curvature is not None
        self.contact_point.reset(filter_tool_point=curvature)
        if self.tracker is not None:
            self.tracker.point_lag_s = self.contact_point.lag_s
        # with the curvature filter the override falls faster than it rises; the integral
        # feed-forward's demand is its own error (`_OVERRIDE_TAU_DOWN_S` says why not there)
        self.override = SpeedOverride(
            dt,
            tau_s=_OVERRIDE_TAU_S,
            tau_down_s=_OVERRIDE_TAU_DOWN_S if curvature else _OVERRIDE_TAU_S,
            rate_fraction=_OVERRIDE_RATE_FRACTION,
            minimum=_MIN_SPEED_OVERRIDE,
        )
        self.progress = MoveProgress()
        self.contact_watch = ContactWatch(dt) if move.require_contact else None
        self._limits = SafetyLimits(
            move.max_force_n, move.joint_margin_stop, move.require_contact, move.contact_threshold_n
        )
        self._z_tool = np.array(self.frame.z_tool_in_task)  # the spin axis, task axes
        self._start_conditions = self.monitor.conditions(q)[0]
        self._part_condition = np.array(self._start_conditions.part_arm)  # (single mode)
        self._groups_of_move()

    def _groups_of_move(self) -> None:
        """The compiled pass's input groups that stay as they are through the move
        (`control_pass` lists them); the tracking group is rebuilt when its trail grows."""
        move, dt, kin, frame, est = self.move, self.dt, self.kin, self.frame, self.estimator
        # the kinematics' views (they follow every `update`) and the fixture's pose
        self._kinematics = (
            kin.joint_jacobians_world, kin.rotation(_TOOL_POINT), kin.position(_TOOL_POINT),
            *self._workpiece_pose(), self._holder_on_arm, kin.position(_WRIST_CENTRES[0]),
            kin.position(_WRIST_CENTRES[1]), self._columns,
        )  # fmt: skip
        self._frame = (
            frame.attached_to == "tool", frame.R0, frame.state, frame.p_m, self._z_tool,
            est.mass_kg, est.com_m, self._p_tp_sensor,
        )  # fmt: skip
        travel = np.zeros(6)
        travel[list(move.travel_axes)] = 1.0
        self._law = (
            move.velocity_part, move.force_gain, move.setpoint, move.contact_threshold_n,
            move.tangent_axis, move.max_speed_m_s, move.max_rate_rad_s, move.compliance_m_n,
            travel, dt,
        )  # fmt: skip
        feed = self.feed or FeedAdapter(_NO_FEED, 0.0, dt)  # a placeholder's state: skipped
        self._feed = (self.feed is not None, feed.state)
        self._tracking_group()
        self._safety = (
            self.monitor.constants, self.safety.check_constants(self._limits, self.contact_watch)
        )  # fmt: skip
        rule = move.stop
        self._stop_met = np.zeros(len(rule.conditions), dtype=np.bool_)
        self._stop = (
            rule.kinds, rule.values, rule.geometry, rule.combine == "all", rule.max_duration_s,
            self.progress.state, self._stop_met,
        )  # fmt: skip
        self._pack_groups()

    def _pack_groups(self) -> None:
        """The move's groups as the pass's one record (`server.compiled_record`)."""
        self._groups = record(
            (
                self._kinematics, self._frame, self._law, self._feed, self._tracking,
                self.redundancy.pass_inputs(self._qd_part), self._safety, self._limiter,
                self._stop,
            )
        )  # fmt: skip

    def _tracking_group(self) -> None:
        # a move without a tracker or a stall watch passes placeholders' arrays (skipped)
        st = self.stall or StallDetector(self.dt, force_setpoint_n=0.0, max_force_n=0.0)
        tr = self.tracker or self._no_tracker
        self._tracking = (
            self.tracker is not None, -9.81 * self.estimator.mass_kg, self.override.state,
            (self.contact_point.flags, self.contact_point.deflection_wp_m,
             self.contact_point.point_wp_m),
            (self.stall is not None, st.trail, st.state, st.consts), tr.arrays,
        )  # fmt: skip

    def tare(self, wrench_raw: np.ndarray, q: np.ndarray) -> None:
        """Sensor bias in free air (call before the first contact). q becomes the posture
        reference of the null-space posture objective."""
        self.redundancy.q_posture = np.array(q, dtype=float)
        self.kin.update(q)
        self.estimator.tare(wrench_raw, self.kin.rotation("tool_arm/ft_site"))

    def retare_if_free(
        self, wrench_raw: np.ndarray, q: np.ndarray, *, free_below_n: float, ramp_s: float
    ) -> bool:
        """Tare again when the estimated contact force is below `free_below_n` (the tool is in
        free air: the offset has drifted since the last tare), ramped over `ramp_s`."""
        self.kin.update(q)
        R = self.kin.rotation("tool_arm/ft_site")
        w = wrench_raw - self.estimator.bias - self.estimator.gravity_reading(R)
        if float(np.linalg.norm(w[:3])) >= free_below_n:
            return False
        self.estimator.retare(wrench_raw, R, round(ramp_s / self.dt))
        return True

    # --- the tick ------------------------------------------------------------------------
    def tick(self, q: np.ndarray, qd: np.ndarray, wrench_raw: np.ndarray) -> TickReport:
        move, frame = self.move, self.frame
        assert move is not None and frame is not None, "start_move first"
        # the law in one compiled pass (`control_pass`): task frame, hybrid law and feed,
        # tracking, limits and spin, redundancy, safety, velocity limits, the stop rule; out
        # holds all it measured and decided (the report's values)
        out = np.empty(cp.OUT_WIDTH)
        self.kin.update(q)
        verdict, index = cp.control_pass(*self._pass_inputs(q, qd, wrench_raw), out)
        if verdict == cp.NON_FINITE_INPUT:
            return self._halt(Stop("aborted", "non-finite measurement"))
        if self.mode == "single":  # the part arm stands still: its condition as at the start
            out[cp.OUT_PART_CONDITION] = self._part_condition
        # a run-ending check, a blocked tool or the move's own stop rule
        stop = self._verdict(verdict, index, out)
        if stop is not None and stop.outcome != "completed":
            out[cp.OUT_QD] = 0.0
            self.limiter.stopped()
        rep = TickReport(out, None, "") if stop is None else TickReport(out, *stop)
        self.last_report = rep
        return rep

    # --- pieces of the tick --------------------------------------------------------------
    def _pass_inputs(self, q: np.ndarray, qd: np.ndarray, wrench_raw: np.ndarray) -> tuple:
        """`control_pass`'s groups for this tick (the kinematics updated at q): the
        measurements and what changes tick by tick; the rest is the move's (`_groups_of_move`)."""
        red = self.redundancy
        if self.tracker is not None and self.tracker.make_room():
            self._tracking_group()  # the trail grew: new arrays
            self._pack_groups()
        if self.mode == "feedforward":
            self._qd_part[:] = red.part_motion(self._kinematics[3])
        return (
            (q, qd, wrench_raw, self.estimator.tick_bias()),
            self.mode == "relative" and red.nullspace_due(), self._groups,
        )  # fmt: skip

    def _workpiece_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """R_world_wp, p_world_wp: the kinematics' views when the part arm holds it (valid until
        its next `update`: this tick's own), else the fixture's pose."""
        kin = self.kin
        if self._holder_on_arm:
            return kin.rotation("workpiece"), kin.position("workpiece")
        if self._wp_fixed is None:  # clamped on the table: it never moves
            T = kin.pose("workpiece")  # (in the layouts of the kinematics' own views)
            self._wp_fixed = (np.asfortranarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))
        return self._wp_fixed

    def _verdict(self, verdict: int, index: int, out: np.ndarray) -> Stop | None:
        """The pass's verdict as a `Stop`: a run-ending check that fired, the stall watch's
        blocked tool (the frame was held), or the move's stop rule (completed, timeout)."""
        if verdict == VERDICT_OK:
            return None
        if verdict in (cp.COMPLETED, cp.TIMEOUT):
            code = STOP_COMPLETED if verdict == cp.COMPLETED else STOP_TIMEOUT
            return Stop(*stop_check(self.move.stop, code, self._stop_met, self.progress))
        force_n = float(out[cp.FORCE_N])
        if verdict != cp.BLOCKED:
            conditions = TickReport(out, None, "").conditions
            return self.safety.stop_for(
                verdict, index, self._limits, force_n, conditions, float(out[cp.SIGMA_MIN])
            )  # fmt: skip
        return Stop(
            "blocked",
            f"the tool stopped along the tangent (contact point at "
            f"{out[cp.STALL_SPEED] * 1e3:.1f} mm/s, {abs(out[cp.V_TANGENT]) * 1e3:.0f} mm/s "
            f"commanded) with the force risen to {force_n:.1f} N; the frame was held",
        )

    def idle_report(self) -> TickReport:
        """The report of a controller that has not ticked in this move yet: zero command and
        figures, the arms' condition at the move's start."""
        out = np.zeros(cp.OUT_WIDTH)
        out[cp.OUT_R] = np.eye(3).ravel()
        out[cp.OUT_CONDITIONS] = [
            *self._start_conditions.tool_arm,
            *self._start_conditions.part_arm,
        ]
        out[cp.SPEED_OVERRIDE] = 1.0
        return TickReport(out, None, "")

    def _halt(self, stop: Stop) -> TickReport:
        """A tick that cannot run (non-finite input): zero command, the last figures kept."""
        out = (self.last_report or self.idle_report()).values.copy()
        out[cp.OUT_QD] = 0.0
        rep = TickReport(out, *stop)
        self.last_report = rep
        return rep
