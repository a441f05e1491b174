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

Frames: the commanded twist is that of the tool relative to the workpiece, at the task-frame
origin, in task axes. Force setpoints are the wrench the tool exerts on the workpiece, in task
axes. The moves arrive compiled (`move.CompiledMove`, SI); nothing here reads a preset.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from scenes.arms import ToolSpec
from server.control.feed import FeedAdapter
from server.control.hybrid_law import hybrid_twist_into, world_twist_into
from server.control.kinematics import DualArmModel
from server.control.move import CompiledMove, normal_sign
from server.control.redundancy import ARMS, RedundancyResolver
from server.control.safety import (
    DAMPER_ZONE,
    OUTCOMES,
    ArmConditions,
    ArmMonitor,
    ContactWatch,
    Outcome,
    SafetyLimits,
    SafetyMonitor,
    Stop,
    VelocityLimiter,
)
from server.control.spatial import rotate_back
from server.control.stall import StallDetector, StallState
from server.control.stop_conditions import MoveProgress, advance, check_stop
from server.control.task_frame import FrameOnAttachment, Measurement, measure, start_frame
from server.control.tracking import (
    TRACK_NO_CONTACT,
    ContactPointFilter,
    FrameTracker,
    SpeedOverride,
    track_stage,
)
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
_ZERO6 = np.zeros(6)
_ZERO12 = np.zeros(12)
for _a in (_ZERO6, _ZERO12):
    _a.setflags(write=False)


class TickReport(NamedTuple):
    """Everything one tick decided and measured (arrays are the tick's own, never reused)."""

    qd_cmd: np.ndarray  # (12,) joint velocity command [rad/s]
    outcome: Outcome | None  # set when the move ends (completed or a safety stop)
    reason: str
    wrench_task: np.ndarray  # (6,) measured contact wrench, tool on workpiece, task axes
    twist_cmd_task: np.ndarray  # (6,) commanded relative twist (before the spin split)
    twist_meas_task: np.ndarray  # (6,) measured relative twist [m/s, rad/s]
    R_world_task: np.ndarray  # (3, 3)
    p_world_task: np.ndarray  # (3,) [m]
    conditions: ArmConditions
    damping: float
    sigma_min: float
    task_residual: float
    motion_share: tuple[float, float]  # tool arm, part arm
    tracking_angle_error_rad: float
    feed_force_n: float  # the feed law's filtered force (0 without feed adaptation)
    speed_override: float
    contact: bool  # contact force above the move's threshold
    force_n: float  # |contact force| [N]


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
        self._delay_samples = delay_samples
        self.contact_point = ContactPointFilter(control_period_s, _FORCE_FILTER_S)
        # sensor origin in the tool-point frame (same axes: it sits back along the tool's z)
        self._p_tp_sensor = -tool.tool_point_in_sensor.translation
        self._holder_on_arm = kin.holder == "part_arm"
        self._T_w_wp_fixed: np.ndarray | None = None
        self.move: CompiledMove | None = None
        self.frame: FrameOnAttachment | None = None
        self.tracker: FrameTracker | None = None
        self.feed: FeedAdapter | None = None
        self.last_report: TickReport | None = None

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
        self._stall_state = None
        # the stall watch's arrays for the compiled tracking stage (a move without one passes
        # a placeholder's, which the stage skips)
        st = self.stall or StallDetector(dt, force_setpoint_n=0.0, max_force_n=0.0)
        self._stall_arrays = (self.stall is not None, st.trail, st.state, st.consts)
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
        self.conditions = self.monitor.conditions(q)[0]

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
        # (float sums: cheaper than numpy's)
        if not math.isfinite(sum(q.tolist()) + sum(qd.tolist()) + sum(wrench_raw.tolist())):
            return self._halt(Stop("aborted", "non-finite measurement"))
        # 1. task frame: pose, relative Jacobian, measured twist and contact wrench in it
        m = self._measure(q, qd, wrench_raw)
        # 2. hybrid law per direction, the feed law
        ov = self.override.value
        t_cmd = np.empty(6)
        hybrid_twist_into(move.velocity_part, move.force_gain, move.setpoint, m.wrench, ov, t_cmd)
        if self.feed is not None:  # deburring: the feed follows the force resisting it
            a = self.feed.axis
            t_cmd[a] = self.feed.update(float(m.wrench[a]) * self.feed.sign) * ov
        v_tan = float(t_cmd[move.tangent_axis])
        # 3. tracking turns the frame; the speed and rate limits; the spin about the tool's axis
        if self.tracker is not None:
            self._track(t_cmd[3:], m, v_tan)
        t_world = np.empty(6)  # R v, R ω_arm
        spin_rate = world_twist_into(
            t_cmd, move.max_speed_m_s, move.max_rate_rad_s, m.on_tool, self._z_tool, m.R, t_world
        )
        frame.spin(spin_rate, self.dt)
        # 4. redundancy resolution of the relative twist (world axes)
        res = self.redundancy.resolve(m.J_rel, t_world, q, m.R_w_wp)
        # 5. safety, a blocked tool; else the velocity limits and the move's own stop
        m_min, stop = self._safety(q, res, m)
        stop = stop or self._blocked(v_tan, m.force_n)
        qd_cmd = res.qd
        if stop is None:
            qd_cmd = self.limiter.limit(q, qd_cmd, near_limits=m_min < DAMPER_ZONE)
            stop = self._stop_conditions(m, spin_rate)
        self.progress.time_s += self.dt
        if stop is not None and stop.outcome != "completed":
            qd_cmd = np.zeros(12)
            self.limiter.stopped()
        return self._report(qd_cmd, stop, m, t_cmd, res)

    # --- pieces of the tick --------------------------------------------------------------
    def _measure(self, q: np.ndarray, qd: np.ndarray, wrench_raw: np.ndarray) -> Measurement:
        """Stage 1 (`task_frame.measure`) at q: the frame's pose, J_rel, the measured twist and
        wrench."""
        frame = self.frame
        self.kin.update(q)
        R_w_tp, p_w_tp, R_w_wp, p_w_wp, J_tp, J_wp = self._attachment_frames()
        est = self.estimator
        return measure(
            frame, R_w_tp, p_w_tp, J_tp, R_w_wp, p_w_wp, J_wp, qd, wrench_raw, est.tick_bias(),
            (est.mass_kg, est.com_m), self._p_tp_sensor, self.move.contact_threshold_n,
        )  # fmt: skip

    def _attachment_frames(self):
        """Tool point and workpiece: poses (world) and Jacobians (None: the workpiece is fixed).
        The rotations and positions are the kinematics' views (valid until its next `update`:
        this tick's own)."""
        kin = self.kin
        if self._holder_on_arm:
            R_w_wp, p_w_wp = kin.rotation("workpiece"), kin.position("workpiece")
            J_wp = kin.jacobian("workpiece")
        else:
            if self._T_w_wp_fixed is None:  # clamped on the table: it never moves
                self._T_w_wp_fixed = kin.pose("workpiece").copy()
            T_w_wp, J_wp = self._T_w_wp_fixed, None
            R_w_wp, p_w_wp = T_w_wp[:3, :3], T_w_wp[:3, 3]
        return (
            kin.rotation(_TOOL_POINT), kin.position(_TOOL_POINT), R_w_wp, p_w_wp,
            kin.jacobian(_TOOL_POINT), J_wp,
        )  # fmt: skip

    def _track(self, w: np.ndarray, m: Measurement, v_tan: float) -> None:
        """Adds the tracker's turn to ω, w (3,), in place (in contact, while the tool moves);
        keeps the contact-point filter and the stall watch running (`tracking.track_stage`).
        v_tan: commanded tangential speed [m/s]."""
        tracker, stall, cp = self.tracker, self.stall, self.contact_point
        tracker.make_room()
        stall_out = np.zeros(3)
        code = track_stage(
            cp.flags, cp.deflection_wp_m, cp.point_wp_m, *self._stall_arrays, *tracker.arrays,
            self.override.state, m.R_w_wp, m.R, m.wrench, m.p_tp_wp, m.contact, m.force_n, v_tan,
            self.move.compliance_m_n, -9.81 * self.estimator.mass_kg, self.move.max_rate_rad_s,
            self.dt, w, stall_out,
        )  # fmt: skip
        self._stall_state = None
        if code != TRACK_NO_CONTACT and stall is not None:
            self._stall_state = StallState(bool(stall_out[0]), bool(stall_out[1]), stall_out[2])

    def _safety(self, q: np.ndarray, res, m: Measurement):
        """The arms' condition at q, then the run-ending checks; (smallest joint
        margin, stop or None)."""
        keep = self.conditions if self.mode == "single" else None  # the part arm stands still
        self.conditions, m_min = self.monitor.conditions(q, keep)
        stop = self.safety.check(
            self._limits, qd_cmd=res.qd, force_n=m.force_n, q=q, margin_min=m_min,
            conditions=self.conditions, sigma_min=res.sigma_min, contact=self.contact_watch,
            contact_now=m.contact,
        )  # fmt: skip
        return m_min, stop

    def _blocked(self, v_tan: float, force_n: float) -> Stop | None:
        """The stall watch's verdict of this tick (`_track` ran it): the tool is blocked."""
        st = self._stall_state
        if st is None or not st.blocked:
            return None
        return Stop(
            "blocked",
            f"the tool stopped along the tangent (contact point at {st.speed_m_s * 1e3:.1f} "
            f"mm/s, {abs(v_tan) * 1e3:.0f} mm/s commanded) with the force risen to "
            f"{force_n:.1f} N; the frame was held",
        )

    def _stop_conditions(self, m: Measurement, spin_rate: float) -> Stop | None:
        """Progress over the workpiece (distance along the velocity-controlled directions, angle
        with the frame spin), then the rule."""
        pr, dt = self.progress, self.dt
        tw = m.twist.tolist()
        w = tw[3:]
        axis = self.frame.z_tool_in_task
        wf = [w[i] + spin_rate * axis[i] for i in range(3)]  # tool rotation + frame spin
        travel = math.sqrt(sum(tw[i] * tw[i] for i in self.move.travel_axes))
        advance(pr, travel, math.sqrt(wf[0] ** 2 + wf[1] ** 2 + wf[2] ** 2), dt)
        # the task origin in the workpiece frame
        p_wp = (
            m.p_tp_wp.tolist()
            if m.at_tool_point
            else rotate_back(m.R_w_wp.tolist(), (m.p - m.p_w_wp).tolist())
        )
        chk = check_stop(
            self.move.stop, force_n=m.force_n, contact=m.contact, progress=pr,
            p_task_wp=p_wp, dt=dt,
        )  # fmt: skip
        return None if chk.outcome is None else Stop(chk.outcome, chk.reason)

    def _report(self, qd_cmd, stop, m: Measurement, t_cmd, res) -> TickReport:
        rep = TickReport(
            qd_cmd=qd_cmd,
            outcome=None if stop is None else stop.outcome,
            reason="" if stop is None else stop.reason,
            wrench_task=m.wrench,
            twist_cmd_task=t_cmd,
            twist_meas_task=m.twist,
            R_world_task=m.R,
            p_world_task=m.p,
            conditions=self.conditions,
            damping=res.damping,
            sigma_min=res.sigma_min,
            task_residual=res.task_residual,
            motion_share=res.motion_share,
            tracking_angle_error_rad=self.tracker.angle_error_rad if self.tracker else 0.0,
            feed_force_n=self.feed.force_n if self.feed else 0.0,
            speed_override=self.override.value,
            contact=m.contact,
            force_n=m.force_n,
        )
        self.last_report = rep
        return rep

    def idle_report(self) -> TickReport:
        """The report of a controller that has not ticked in this move yet: zero command and
        figures, the arms' condition at the move's start."""
        return TickReport(
            _ZERO12, None, "", _ZERO6, _ZERO6, _ZERO6, np.eye(3), np.zeros(3),
            self.conditions, 0.0, 0.0, 0.0, (0.0, 0.0), 0.0, 0.0, 1.0, False, 0.0,
        )  # fmt: skip

    def _halt(self, stop: Stop) -> TickReport:
        """A tick that cannot run (non-finite input): zero command, the last figures kept."""
        last = self.last_report or self.idle_report()
        rep = last._replace(qd_cmd=np.zeros(12), outcome=stop.outcome, reason=stop.reason)
        self.last_report = rep
        return rep
