"""The simulated cell: MuJoCo contact physics behind the `RobotCell` interface.

The inner servo behaves like an industrial joint controller: the velocity command of each control
period is (optionally) delayed by whole samples, passed through a first-order lag, clipped to the
joint velocity limits and integrated into a position reference that a stiff position servo tracks
(MuJoCo `position` actuators, with velocity feed-forward ctrl = q_ref + kv/kp·q̇_ref so that a
constant velocity is tracked without the steady lag kv/kp·q̇). The controls of a period's physics
steps go into the actuators' history buffers and each step's sensor values come back from the
sensors' (`server/cell/history.py`), so that a period is MuJoCo's own loop.

Ground truth (contact, true tool position) is exposed through `truth()` for metrics only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numba
import numpy as np

from scenes.arms import ARM_NAMES, JOINT_NAMES
from scenes.cell_mjcf import BURR_BODY, BURR_PARKED_M, CellOptions, build_cell_xml, servo_gains
from scenes.workpiece import Workpiece
from server.cell.clearance import ClearanceMonitor, scan_contacts
from server.cell.cutting import BurrMap, CuttingParams, CuttingProcess
from server.cell.ft_sensor import FTSensor, FTSensorOptions, lowpass_drift_read
from server.cell.geometry import GeomInfo
from server.cell.history import (
    buffer_addresses,
    fill_controls,
    gather_samples,
    restamp,
    schedule_controls,
)
from server.cell.robot_cell import CellReading, Collision, RobotCell
from server.cell.truth import CLEARANCE, DEFLECTION, FORCE_WORLD, Truth, truth_into
from server.compiled_record import Record, record


@numba.njit(cache=True)
def servo_controls(qd_cmd, vmax, servo_map, state, lower, upper, kv_over_kp, ctrl_rows):
    """One period of the servo (`MujocoCell._servo_map_rows`) in one compiled pass: the velocity
    target clipped to ±vmax into state[0], each step's position control (the reference clipped
    to [lower, upper] plus the velocity feed-forward kv/kp·q̇) into ctrl_rows (N, 12), and the
    next period's start (q̇_N, q_ref,N) into state[1:]. state (3, 12): target, q̇₀, q_ref,₀."""
    n = ctrl_rows.shape[0]
    for j in range(state.shape[1]):
        target = min(max(qd_cmd[j], -vmax[j]), vmax[j])
        qd0, q0 = state[1, j], state[2, j]
        qd_k = qd0
        q_k = q0
        for k in range(n):
            a, b = servo_map[k], servo_map[n + k]
            qd_k = a[0] * target + a[1] * qd0 + a[2] * q0
            q_k = min(max(b[0] * target + b[1] * qd0 + b[2] * q0, lower[j]), upper[j])
            ctrl_rows[k, j] = kv_over_kp[j] * qd_k + q_k
        state[0, j], state[1, j], state[2, j] = target, qd_k, q_k


@numba.njit(cache=True)
def push_command(commands, newest, qd):
    """qd (12,) into the command ring (delay + 1, 12) after its newest slot (newest[0]), when
    every value is finite; returns whether it was."""
    for j in range(qd.shape[0]):
        if not math.isfinite(qd[j]):
            return False
    i = (newest[0] + 1) % commands.shape[0]
    commands[i] = qd
    newest[0] = i
    return True


def _command_array(qd_rad_s) -> np.ndarray:
    """A joint velocity command as the compiled push takes it: (12,) float64, writeable and
    contiguous (one compiled signature); refused (`_bad_command`) when it has another shape."""
    qd = np.asarray(qd_rad_s, dtype=float)
    if not (qd.flags.writeable and qd.flags.c_contiguous):
        qd = qd.copy()
    if qd.shape != (12,):
        raise _bad_command(qd)
    return qd


def _bad_command(qd: np.ndarray) -> ValueError:
    return ValueError(f"joint velocity command must be 12 finite values, got {qd!r}")


@numba.njit(cache=True)
def servo_schedule(servo, qd, push):
    """`servo_controls` for the coming period on the command sent `delay` periods ago (the
    ring's oldest slot), its rows scheduled step by step in the actuators' history buffers
    (N + 1 samples each, `schedule_controls`); first, when `push`, qd sent (`push_command`).
    Returns False, nothing done, when qd is not finite. servo: a `Record` of (commands, newest,
    vmax, servo_map, state, lower, upper, kv_over_kp, ctrl_rows, history, adr, ctrl)."""
    commands, newest, vmax, servo_map, state, lower, upper, kv_over_kp, ctrl_rows, history, adr, \
        ctrl = servo.items  # fmt: skip
    if push and not push_command(commands, newest, qd):
        return False
    qd_cmd = commands[(newest[0] + 1) % commands.shape[0]]
    servo_controls(qd_cmd, vmax, servo_map, state, lower, upper, kv_over_kp, ctrl_rows)
    schedule_controls(history, adr, ctrl_rows.shape[0] + 1, ctrl_rows, ctrl)
    return True


@numba.njit(cache=True)
def period_mean(rows, mean):
    """The period's mean of each sensor column (rows (N, W) → mean (W,)); returns how many steps
    found a contact (any `found` column, 6, 10, …, above zero)."""
    n, width = rows.shape
    inv_n = 1.0 / n
    found = 0
    for k in range(n):
        hit = False
        for c in range(6, width, 4):
            hit = hit or rows[k, c] > 0.0
        found += hit
    for j in range(width):
        acc = 0.0
        for k in range(n):
            acc += rows[k, j] * inv_n
        mean[j] = acc
    return found


@dataclass(frozen=True)
class ServoOptions:
    control_period_s: float = 0.004
    delay_samples: int = 1  # like RSI/EGM: a command acts one period after it is sent
    lag_s: float = 0.004  # first-order lag of the velocity loop
    sensor_noise_n: float = 0.0  # extra RMS per force component; torque noise = this × 0.02 m
    seed: int = 0
    ft_sensor: FTSensorOptions = field(default_factory=FTSensorOptions.ideal)
    # (12,) encoder zero errors [rad]: the reported angle is the true one plus this
    joint_offset_rad: tuple[float, ...] = ()


@dataclass(frozen=True)
class CellConfig:
    workpiece: Workpiece
    cell: CellOptions = field(default_factory=CellOptions)
    servo: ServoOptions = field(default_factory=ServoOptions)
    # the burr cutter's process (spindle on); used when the tool is the burr cutter and the
    # workpiece has a seam (its burr map)
    cutting: CuttingParams | None = None


@numba.njit(cache=True)
def _reading_into(buf, qpos, qadr, q_offset, qvel, dadr, wrench):
    """buf (30,): the encoder angles (joint positions + their zero errors), the joint
    velocities, the F/T wrench."""
    for j in range(12):
        buf[j] = qpos[qadr[j]] + q_offset[j]
        buf[12 + j] = qvel[dadr[j]]
    buf[24:30] = wrench


@numba.njit(cache=True)
def period_outputs(
    reading, qpos, qadr, q_offset, qvel, dadr, wrench,
    truth, tip, wp_R, wp_p, contact, force, compliance_qadr, cut, clearance,
):  # fmt: skip
    """The period's reading (`_reading_into`) and its truth (`truth_into`) in one pass."""
    _reading_into(reading, qpos, qadr, q_offset, qvel, dadr, wrench)
    truth_into(truth, tip, wp_R, wp_p, contact, force, qpos, compliance_qadr, cut, clearance)


@numba.njit(cache=True)
def sense_period(
    sense, drift_normals, noise_normals, extra_noise, contact_geom, contact_dist, reading, truth
):  # fmt: skip
    """The end of a control period in one compiled pass, of the cell's own kernels: each step's
    sensor values from the sensors' history buffers (`gather_samples`; sensors (3, S): their
    buffers' addresses, widths, first columns) and their mean (`period_mean`); the F/T sensor's
    period (`lowpass_drift_read`) plus the extra white noise; the clearance scan
    (`scan_contacts`); the reading (`_reading_into`; joint_adr (2, 12): qpos, qvel addresses)
    and the truth (`truth_into`), its contact force the tip's on the part (and the burr: the
    sensor rows' last four columns, when there are 14). Returns the scan's verdict. sense: a
    `Record` of what stays from period to period (`MujocoCell._sense_record`); the normals, the
    extra noise and the contact list's views are this period's, reading and truth its outputs."""
    history, sensors, rows, mean, ft, clearance, state = sense.items
    ft_filtered, ft_decay_n, ft_weights, ft_bias, ft_drift_step, ft_noise = ft
    geom_class, pair_kind, margin, clearance_now, clearance_min = clearance
    qpos, joint_adr, q_offset, qvel, tip, wp_R, wp_p, compliance_qadr, cut = state
    n = rows.shape[0]
    gather_samples(history, sensors[0], sensors[1], sensors[2], n, rows)
    found = period_mean(rows, mean)
    wrench = np.empty(6)
    lowpass_drift_read(
        ft_filtered, ft_decay_n, ft_weights, ft_bias, ft_drift_step, ft_noise, rows[:, :6],
        drift_normals, noise_normals, wrench,
    )  # fmt: skip
    for j in range(6):
        wrench[j] += extra_noise[j]
    force = mean[7:10].copy()
    if mean.shape[0] == 14:  # the burr is part of the workpiece: one contact force
        force += mean[11:14]
    hit = scan_contacts(
        contact_geom, contact_dist, geom_class, pair_kind, margin, clearance_now, clearance_min
    )  # fmt: skip
    _reading_into(reading, qpos, joint_adr[0], q_offset, qvel, joint_adr[1], wrench)
    truth_into(
        truth, tip, wp_R, wp_p, 2 * found >= n, force, qpos, compliance_qadr, cut, clearance_now
    )  # fmt: skip
    return hit


class MujocoCell(RobotCell):
    """The simulated cell: the plant of every in-process run (truth, clearance, cutting)."""

    simulated = True

    def __init__(self, config: CellConfig) -> None:
        self.config = config
        servo = config.servo
        self._substeps = max(1, round(servo.control_period_s / config.cell.timestep_s))
        self.xml = build_cell_xml(config.workpiece, config.cell, steps_per_period=self._substeps)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.joint_names = tuple(f"{a}/{j}" for a in ARM_NAMES for j in JOINT_NAMES)
        jids = [m.joint(n).id for n in self.joint_names]
        self._qadr = np.array([m.jnt_qposadr[j] for j in jids])
        self._dadr = np.array([m.jnt_dofadr[j] for j in jids])
        self._joint_adr = np.stack([self._qadr, self._dadr]).astype(np.int64)
        self._act = np.array([m.actuator(n).id for n in self.joint_names])
        self._lower = m.jnt_range[jids, 0].copy()
        self._upper = m.jnt_range[jids, 1].copy()
        kp_kv = np.array([servo_gains(i % 6) for i in range(12)])
        self._kv_over_kp = kp_kv[:, 1] / kp_kv[:, 0]
        lay = config.cell.layout
        self._vmax = np.array(
            [j.max_velocity_rad_s for a in (lay.tool_arm, lay.part_arm) for j in a.joints]
        )
        self._force_adr = m.sensor_adr[m.sensor("tool_arm/ft_force").id]
        self._torque_adr = m.sensor_adr[m.sensor("tool_arm/ft_torque").id]
        self._tool_site = m.site("tool_arm/tool_point").id
        self._wp_body = m.body("workpiece").id
        self._tip_geom = m.geom("tool_arm/tool_tip").id
        self._truth_adr = m.sensor_adr[m.sensor("truth/tip_on_workpiece").id]
        if self._torque_adr != self._force_adr + 3:
            raise RuntimeError("the F/T torque sensor must follow the force sensor (one read)")
        # views into MjData (its buffers never move): no attribute look-ups per period
        self._qpos, self._qvel = self.data.qpos, self.data.qvel
        self._wp_xmat = self.data.xmat[self._wp_body].reshape(3, 3)
        self._wp_xpos = self.data.xpos[self._wp_body]
        self._tip_xpos = self.data.site_xpos[self._tool_site]
        self._compliance_qadr = np.array(
            [m.jnt_qposadr[m.joint(f"tool_arm/compliance_{a}").id] for a in "xyz"]
        )
        self.control_period_s = servo.control_period_s
        if abs(self._substeps * m.opt.timestep - servo.control_period_s) > 1e-9:
            raise ValueError(
                f"control_period_s={servo.control_period_s} must be a multiple of the physics "
                f"timestep {m.opt.timestep}"
            )
        self._rng = np.random.default_rng(servo.seed)
        self._no_noise = np.zeros(6)
        self._noisy = servo.sensor_noise_n > 0
        self.ft = FTSensor(servo.ft_sensor)
        self._q_offset = (
            np.asarray(servo.joint_offset_rad, dtype=float)
            if len(servo.joint_offset_rad)
            else np.zeros(12)
        )
        self.clearance = ClearanceMonitor(m, margin_m=config.cell.clearance_margin_m)
        self._truth_width = CLEARANCE + len(self.clearance.now_m)
        self._truth_force = np.zeros(3)
        # The servo's state at the start of a period, one row each: the clipped velocity target
        # of the period, the lagged velocity q̇₀, the position reference q_ref,₀ [rad/s, rad]
        self._servo_state = np.zeros((3, 12))
        _, self._qd_servo, self._q_ref = self._servo_state  # views of its rows
        self._servo_map = self._servo_map_rows(servo.lag_s, m.opt.timestep, self._substeps)
        self._ctrl_rows = np.zeros((self._substeps, 12))  # position actuator controls per step
        if not np.array_equal(self._act, np.arange(12)):
            raise RuntimeError("actuators must be declared in joint order")
        # the controls per step and the sensors' values per step pass through MuJoCo's history
        # buffers (server/cell/history.py): a period is one MuJoCo loop, not N Python steps
        self._history = self.data.history  # a view (its buffer never moves)
        self._act_history = buffer_addresses(
            m.actuator_historyadr, m.actuator_history, self._act, self._substeps + 1, "actuators"
        )
        # the commands in flight: sent, not yet acting (the servo's delay), in a ring
        self._commands = np.zeros((servo.delay_samples + 1, 12))
        self._newest_command = np.zeros(1, dtype=np.int64)
        # F/T force, torque, the truth contact sensor and, with a burr, the burr's contact
        # sensor follow one another in sensordata, and so in the period's sensor rows
        if self._truth_adr != self._force_adr + 6:
            raise RuntimeError("the truth contact sensor must follow the F/T sensor")
        burr_sensor = [s for s in range(m.nsensor) if m.sensor(s).name == "truth/tip_on_burr"]
        self._sensor_width = 10
        if burr_sensor:
            if m.sensor_adr[burr_sensor[0]] != self._truth_adr + 4:
                raise RuntimeError("the burr contact sensor must follow the tip's")
            self._sensor_width = 14
        # (N, 10 | 14) sensors after each step: F/T (6), tip on the part: found, net force (4)
        # [, tip on the burr: found, net force (4)]
        self._sensor_rows = np.zeros((self._substeps, self._sensor_width))
        self._sensor_mean = np.zeros(self._sensor_width)
        sensor_ids = np.array(
            [m.sensor(s).id for s in ("tool_arm/ft_force", "tool_arm/ft_torque")]
            + [m.sensor("truth/tip_on_workpiece").id]
            + burr_sensor
        )
        # (3, S): each sensor's buffer address, width and first column in the period's rows
        self._sensors = np.stack(
            [
                buffer_addresses(
                    m.sensor_historyadr, m.sensor_history, sensor_ids, self._substeps, "sensors"
                ),
                m.sensor_dim[sensor_ids],
                m.sensor_adr[sensor_ids] - self._force_adr,
            ]
        ).astype(np.int64)
        self._ctrl = self.data.ctrl
        # the servo's period kernel's arrays as one compiled record (`server.compiled_record`:
        # one object to unbox per call, not a dozen arrays); all edited in place
        self._servo = record(
            (
                self._commands, self._newest_command, self._vmax, self._servo_map,
                self._servo_state, self._lower, self._upper, self._kv_over_kp, self._ctrl_rows,
                self._history, self._act_history, self._ctrl,
            )
        )  # fmt: skip
        self._timestep = m.opt.timestep
        self._ft_view = self.data.sensordata[self._force_adr : self._force_adr + 6]  # f, then m
        self._burr_force_world = np.zeros(3)
        # The arm geoms' gap only lists near pairs as inactive contacts (no force) for the
        # clearance scan, which reads the contact list once per period, after the last step. It
        # is on for that step only: the other steps' forces are the same without it and their
        # contact lists are never read, and the near pairs (the tool's stem a few mm from the
        # part, an arm near the table) cost more collision tests than the contact itself.
        self._geom_gap = m.geom_gap  # a view into the model (its buffers never move either)
        self._gap_on = m.geom_gap.copy()
        self._gap_off = np.zeros_like(self._gap_on)
        self._gap_toggles = bool(self._gap_on.any()) and self._substeps > 1
        self.process: CuttingProcess | None = None
        self._cut_world = np.zeros(3)
        if config.cutting is not None and config.cell.tool_spec.kind == "burr":
            if config.workpiece.seam is not None:
                self.process = CuttingProcess(
                    BurrMap(config.workpiece.seam),
                    config.cutting,
                    config.cell.tool_spec.tip_radius_m,
                )
                if not burr_sensor:
                    raise RuntimeError("the burr cutter's cell has no burr contact")
                self._burr_body = m.body(BURR_BODY).id
                self._tool_body = m.body("tool_arm/tool").id
                self._ft_site = m.site("tool_arm/ft_site").id
                self._tip_in_sensor = np.array(config.cell.tool_spec.tool_point_in_sensor.xyz_m)
                self._step_times = np.arange(1, self._substeps + 1) * m.opt.timestep
        self.reset(np.concatenate([lay.tool_arm.home_rad, lay.part_arm.home_rad]))

    # --- RobotCell -------------------------------------------------------------------------
    def reset(self, q_rad: np.ndarray, *, settle_s: float = 0.2) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, 0)
        # q_rad is in encoder angles; the joints stand at q − offset
        q = np.clip(np.asarray(q_rad, dtype=float) - self._q_offset, self._lower, self._upper)
        d.qpos[self._qadr] = q
        d.ctrl[self._act] = q
        fill_controls(self._history, self._act_history, self._substeps + 1, d.ctrl)
        self._q_ref[:] = q
        self._qd_servo[:] = 0.0
        self._commands[:] = 0.0
        mujoco.mj_forward(m, d)
        settle = max(0, round(settle_s / m.opt.timestep))
        if settle:
            self._steps_gap_last(d, settle)
        d.time = 0.0
        # the buffers' samples re-stamped to the reset clock (MuJoCo pushes them in time order)
        restamp(self._history, self._act_history, self._substeps + 1, 0.0, self._timestep)
        restamp(self._history, self._sensors[0], self._substeps, 0.0, self._timestep)
        self.ft.reset()
        self.ft.sample(self._ft_view, m.opt.timestep)  # it copies
        wrench = self.ft.reading(self._ft_view) + self._extra_noise()
        self._sense = self._sense_record()
        self.clearance.reset()
        self.clearance.scan(d)
        if self.process is not None:
            self.process.reset()
            self._cut_world[:] = 0.0
            self._burr_force_world = np.zeros(3)
            self._place_burr(None)
        self._truth_force = np.zeros(3)  # no period has run since: no contact measured yet
        reading, truth = np.empty(30), np.empty(self._truth_width)
        period_outputs(
            reading, self._qpos, self._qadr, self._q_offset, self._qvel, self._dadr, wrench,
            truth, self._tip_xpos, self._wp_xmat, self._wp_xpos, False, self._truth_force,
            self._compliance_qadr, self._cut_world, self.clearance.now_m,
        )  # fmt: skip
        self._publish(reading, truth)

    def _sense_record(self) -> Record:
        """`sense_period`'s arrays that stay from period to period (edited in place, or views
        into MjData) as one compiled record; made at reset, with the F/T sensor's period model
        (which shares the sensor's state arrays, made anew at its reset)."""
        cl = self.clearance
        ft = self.ft.period_model(self._substeps, self._timestep, self.control_period_s)
        return record(
            (
                self._history, self._sensors, self._sensor_rows, self._sensor_mean, tuple(ft),
                (cl.geom_class, cl.pair_kind, cl.margin_m, cl.now_m, cl.min_m),
                (
                    self._qpos, self._joint_adr, self._q_offset, self._qvel, self._tip_xpos,
                    self._wp_xmat, self._wp_xpos, self._compliance_qadr, self._cut_world,
                ),
            )
        )  # fmt: skip

    def read(self) -> CellReading:
        """The latest sample. Pure: reading twice gives the same values (the sensor's noise is
        drawn once per period, in `step`), so a progress display cannot change a run. Each
        reading owns its arrays (one copy of the period's, which `step` made once)."""
        buf = self._reading_values.copy()  # q, q̇, wrench are views of it
        return CellReading(self._time_s, buf[:12], buf[12:24], buf[24:])

    def latest(self) -> CellReading:
        """The period's own reading, not a copy: its arrays are views of a buffer of this
        period alone, which the cell never writes again (and nor may the caller)."""
        return self._reading

    def cycle(self, qd_rad_s: np.ndarray) -> None:
        """`command` and `step` in one: the command pushed by the servo's period kernel."""
        qd = _command_array(qd_rad_s)
        if not servo_schedule(self._servo, qd, True):
            raise _bad_command(qd)
        self._period()

    def _publish(self, reading: np.ndarray, truth: np.ndarray) -> None:
        """The period's reading (30,) and truth, made once as it ends: `read` copies the one
        (`latest` hands it out as it is), `truth` hands out the other, read-only (each period has
        a new buffer, so a truth handed out earlier keeps its values)."""
        self._reading_values = reading
        self._time_s = float(self.data.time)
        self._reading = CellReading(self._time_s, reading[:12], reading[12:24], reading[24:])
        truth.setflags(write=False)
        self._truth = Truth(truth)

    def _extra_noise(self) -> np.ndarray:
        """(6,) this period's extra white noise on the F/T reading (`sensor_noise_n`) [N, N·m]."""
        if not self._noisy:
            return self._no_noise
        noise = self.config.servo.sensor_noise_n
        extra = np.empty(6)
        extra[:3] = self._rng.normal(0.0, noise, 3)
        extra[3:] = self._rng.normal(0.0, noise * 0.02, 3)
        return extra

    def collision(self) -> Collision | None:
        return self.clearance.collision

    def brake(self) -> None:
        """A collision stop: the servo holds where the joints are now, every queued command and
        the velocity loop's state dropped (what a robot's own collision reaction does)."""
        self._q_ref[:] = self.data.qpos[self._qadr]
        self._qd_servo[:] = 0.0
        self._commands[:] = 0.0

    def command(self, qd_rad_s: np.ndarray) -> None:
        """Sends the joint velocities (12,) [rad/s]: they act `delay_samples` periods later. The
        values are copied (the caller may reuse its array)."""
        qd = _command_array(qd_rad_s)
        if not push_command(self._commands, self._newest_command, qd):
            raise _bad_command(qd)

    @staticmethod
    def _servo_map_rows(lag_s: float, dt_s: float, n: int) -> np.ndarray:
        """(2N, 3): the servo over one period as one linear map of its state rows (target, q̇₀,
        q_ref,₀). Per physics step k = 1…N the lagged velocity is q̇ₖ = target + cᵏ (q̇₀ − target),
        c = 1 − α (the exact discrete first-order lag), and the reference
        q_ref,ₖ = q_ref,₀ + dt Σⱼ≤ₖ q̇ⱼ: rows 0…N−1 give q̇ₖ, rows N…2N−1 give q_ref,ₖ."""
        alpha = dt_s / (lag_s + dt_s)
        decay = (1.0 - alpha) ** np.arange(1, n + 1)  # (N,) cᵏ
        qd = np.column_stack([1.0 - decay, decay, np.zeros(n)])
        q = np.column_stack([dt_s * np.cumsum(1.0 - decay), dt_s * np.cumsum(decay), np.ones(n)])
        return np.vstack([qd, q])

    def step(self) -> None:
        """One control period: the servo's controls for each physics step from one compiled
        pass over its state (`servo_controls`: the lag, the integrated reference clipped to the
        joint range, the velocity feed-forward), scheduled in the actuators' history buffers;
        MuJoCo's N steps; each step's sensor values from the sensors' history buffers."""
        servo_schedule(self._servo, self._ctrl_rows[0], False)  # (the command: sent before)
        self._period()

    def _period(self) -> None:
        """The period's physics once its controls are scheduled, and what it measured."""
        d = self.data
        if self.process is None:
            self.physics_period(d)
        else:
            self._cutting_period(self._cutting_wrenches())
        # each step's sensors, the F/T reading, the clearances, the reading and the truth (the
        # contact force is the period's mean: one physics step alone aliases contact micro-motion)
        mean = self._sensor_mean  # F/T, found, net force (3) [, on the burr: same]
        outputs = np.empty(30 + self._truth_width)  # this period's own: handed out
        reading, truth = outputs[:30], outputs[30:]
        drift, noise = self.ft.draw_normals()
        extra = self._extra_noise()
        con, cl = d.contact, self.clearance
        hit = sense_period(self._sense, drift, noise, extra, con.geom, con.dist, reading, truth)
        self._publish(reading, truth)
        if self.process is not None:  # the next period's cut takes this one's contact forces
            self._truth_force = truth[FORCE_WORLD:DEFLECTION]
            self._burr_force_world = mean[11:14].copy()
        if hit >= 0 and cl.note_collision(d, hit):
            self.brake()

    def physics_period(self, d: mujoco.MjData) -> None:
        """One control period of MuJoCo physics on `d`: N steps with the controls its history
        buffers hold, the arm geoms' gap on for the last step only. The whole of the cell's
        physics when nothing is cut (and what the benchmarks time)."""
        self._steps_gap_last(d, self._substeps)

    def _steps_gap_last(self, d: mujoco.MjData, steps: int) -> None:
        """`steps` physics steps on `d`, the arm geoms' gap on for the last one only (the
        clearance scan reads that step's contacts)."""
        m = self.model
        if self._gap_toggles and steps > 1:
            self._geom_gap[:] = self._gap_off
            mujoco.mj_step(m, d, steps - 1)
            self._geom_gap[:] = self._gap_on
            steps = 1
        mujoco.mj_step(m, d, steps)

    def _cutting_period(self, cut: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        """`physics_period` with the cutting wrenches (tool, workpiece, ripple per step) applied,
        one step at a time: the ripple changes them at every step."""
        m, d, n, gap = self.model, self.data, self._substeps, self._geom_gap
        if self._gap_toggles:
            gap[:] = self._gap_off
        for k in range(n):
            d.xfrc_applied[self._tool_body] = cut[0] * cut[2][k]
            d.xfrc_applied[self._wp_body] = cut[1] * cut[2][k]
            if k == n - 1 and self._gap_toggles:
                gap[:] = self._gap_on  # the clearance scan reads this step's contacts
            mujoco.mj_step(m, d)

    def _cutting_wrenches(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cut for the period that just ended; (tool wrench, workpiece wrench, ripple per step)
        to apply during the next one: the cutting force at the tool point and its reaction on
        the workpiece, as MuJoCo body wrenches (force, torque about the body's centre of mass)."""
        d = self.data
        R_w_wp = d.xmat[self._wp_body].reshape(3, 3)
        p_tip = d.site_xpos[self._tool_site]
        o_wp = d.xpos[self._wp_body]
        # the tool point where the robot holds it: the sensor frame carried rigidly to the tip
        R_s = d.site_xmat[self._ft_site].reshape(3, 3)
        p_mount = d.site_xpos[self._ft_site] + R_s @ self._tip_in_sensor
        # last period's mean contact forces on the cutter (the sensors give the tip's on them)
        f_w = R_w_wp @ self.process.update(
            (p_tip - o_wp) @ R_w_wp,
            (p_mount - o_wp) @ R_w_wp,
            -self._truth_force @ R_w_wp,  # the part's (and the burr's) push on the tool
            -self._burr_force_world @ R_w_wp,
            self.control_period_s,
        )
        self._place_burr(self.process.support_pose)
        ripple = self.process.ripple(d.time + self._step_times)
        self._cut_world[:] = f_w * float(ripple.mean())
        # body wrenches [f; (p − c) × f] (mju_cross: np.cross costs ~30× more on 3-vectors)
        tool, wp = np.empty(6), np.empty(6)
        tool[:3], wp[:3] = f_w, -f_w
        mujoco.mju_cross(tool[3:], p_tip - d.xipos[self._tool_body], tool[:3])
        mujoco.mju_cross(wp[3:], p_tip - d.xipos[self._wp_body], wp[:3])
        return tool, wp, ripple

    def _place_burr(self, pose: tuple[np.ndarray, np.ndarray] | None) -> None:
        """Put the uncut burr's support under the cutter (workpiece frame), or park it."""
        m, b = self.model, self._burr_body
        if pose is None:
            m.body_pos[b] = BURR_PARKED_M
            m.body_quat[b] = (1.0, 0.0, 0.0, 0.0)
            return
        origin, R = pose
        m.body_pos[b] = origin
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
        m.body_quat[b] = q

    def truth(self) -> Truth:
        """Ground truth over the last control period (contact force averaged over its steps)."""
        return self._truth

    def geometry(self) -> list[GeomInfo]:
        """Every visible geom as plain data (for a viewer that must not import mujoco)."""
        m = self.model
        out = []
        for g in range(m.ngeom):
            if m.geom_rgba[g][3] == 0:
                continue
            kind = mujoco.mjtGeom(m.geom_type[g]).name.removeprefix("mjGEOM_").lower()
            verts = faces = None
            if kind == "mesh":
                mid = m.geom_dataid[g]
                va, vn = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
                fa, fn = m.mesh_faceadr[mid], m.mesh_facenum[mid]
                verts = m.mesh_vert[va : va + vn].copy()
                faces = m.mesh_face[fa : fa + fn].copy()
            out.append(
                GeomInfo(
                    name=m.geom(g).name or f"geom{g}",
                    body=m.body(m.geom_bodyid[g]).name,
                    kind=kind,
                    size=m.geom_size[g].copy(),
                    pos=m.geom_pos[g].copy(),
                    quat_wxyz=m.geom_quat[g].copy(),
                    rgba=m.geom_rgba[g].copy(),
                    vertices=verts,
                    faces=faces,
                )
            )
        return out

    def pose_arms(self, q_rad: np.ndarray) -> None:
        """Show the arms at q_rad (12,) without stepping: the body poses of a model that draws
        a robot's measured joints (`body_poses`); the physics' state is not for stepping after."""
        self.data.qpos[self._qadr] = q_rad
        mujoco.mj_kinematics(self.model, self.data)

    def body_names(self) -> list[str]:
        return [self.model.body(b).name for b in range(self.model.nbody)]

    def body_poses(self) -> np.ndarray:
        """(nbody, 7): world position [m] and orientation quaternion (w, x, y, z) of every body."""
        return np.hstack([self.data.xpos, self.data.xquat])

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far, by name (empty when clean)."""
        return {
            mujoco.mjtWarning(i).name: int(w.number)
            for i, w in enumerate(self.data.warning)
            if w.number
        }
