"""`Ros2Cell`: a robot cell over ros2_control's standard topics.

Reads `sensor_msgs/JointState` (joint_state_broadcaster: named joints, any order; mapped by
name onto Duet's order) and `geometry_msgs/WrenchStamped` (force_torque_sensor_broadcaster; its
`frame_id` checked), publishes one `std_msgs/Float64MultiArray` per arm to its
`forward_velocity_controller`'s `commands` topic. Topic, joint and controller names, the sensor
frame and the period come from a cell file (`server/ros2/cell_file.py`).

The link is watched: a joint state or wrench more than `link.stale_periods` periods old, a clock
that jumps (lock-step: a stamp that is not the next period's), a publisher that is gone (nothing
within `link.lockstep_timeout_s` after a command) raise `CellLinkLost`, which the loop turns into
outcome `link_lost`; zeros are published first. Every stop, error and exit publishes zeros: a
forward_command_controller holds the last command it got forever (ros2_controllers #95).

`server.ros2.env.ensure()` must have run in this process before this module is imported.
"""

from __future__ import annotations

import atexit
import threading
import time
import weakref

import numpy as np
import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from scenes.arms import DEFAULT_LAYOUT
from scenes.errors import DuetError
from server.cell.joint_move import JointMove
from server.cell.robot_cell import CellLinkLost, CellReading, RobotCell
from server.ros2.cell_file import CellFile

# a driver that publishes nothing for this long is taken for stopped (the workbench's check
# before Run): ros2_control's broadcasters publish every period, Duet's lock-stepped plant
# repeats its last state every 0.1 s while no command comes
IDLE_SILENCE_S = 1.0

QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


def make_executor(context):
    """rclpy's EventsExecutor (its wait and dispatch in C++) where the wheels have it, else the
    SingleThreadedExecutor; DUET_ROS2_EXECUTOR=single forces the latter."""
    import os

    if os.environ.get("DUET_ROS2_EXECUTOR", "events") != "single":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor(context=context)
        except ImportError:
            pass
    return SingleThreadedExecutor(context=context)


class Ros2CellError(DuetError, ValueError):
    """The cell cannot be run as its file describes it (refused before the run)."""


def default_velocity_limits() -> np.ndarray:
    """(12,) the arms' joint velocity limits [rad/s] (scenes/arms.py)."""
    lay = DEFAULT_LAYOUT
    return np.array([j.max_velocity_rad_s for a in (lay.tool_arm, lay.part_arm) for j in a.joints])


def stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def set_stamp(header, t_ns: int) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)


class _JointTopic:
    """One joint_states topic and the arms' joints it carries (columns of Duet's 12)."""

    def __init__(self, topic: str, cols: dict[str, int]) -> None:
        self.topic = topic
        self.cols = cols  # joint name → column in Duet's order
        self.order: tuple[str, ...] = ()  # the names of the last message, as it listed them
        self.index = np.zeros(0, dtype=np.int64)  # their columns
        self.error = ""  # a name problem found in a message (refused)
        self.q = np.zeros(12)
        self.qd = np.zeros(12)
        self.stamp_ns = -1
        self.arrival_s = 0.0
        self.count = 0

    def take(self, msg: JointState, now_s: float) -> None:
        names = tuple(msg.name)
        if names != self.order:
            unknown = [n for n in names if n not in self.cols]
            missing = [n for n in self.cols if n not in names]
            if unknown or missing:
                self.error = (
                    f"{self.topic}: "
                    + (f"unknown joints {unknown} " if unknown else "")
                    + (f"missing joints {missing} " if missing else "")
                    + f"(the cell file names {list(self.cols)})"
                )
                return
            self.order = names
            self.index = np.array([self.cols[n] for n in names], dtype=np.int64)
            self.error = ""
        q = np.frombuffer(msg.position, dtype=np.float64) if len(msg.position) else None
        qd = np.frombuffer(msg.velocity, dtype=np.float64) if len(msg.velocity) else None
        if q is None or len(q) != len(names):
            self.error = f"{self.topic}: {len(msg.position)} positions for {len(names)} joints"
            return
        self.q[self.index] = q
        if qd is not None and len(qd) == len(names):
            self.qd[self.index] = qd
        self.stamp_ns = stamp_ns(msg.header)
        self.arrival_s = now_s
        self.count += 1


_OPEN: weakref.WeakSet[Ros2Cell] = weakref.WeakSet()


@atexit.register
def _close_all() -> None:  # every exit of Duet leaves zeros published
    for cell in list(_OPEN):
        cell.close()


class Ros2Cell(RobotCell):
    """Both arms and the tool's F/T sensor behind a ROS 2 driver (`cell_file`)."""

    def __init__(
        self,
        cell_file: CellFile,
        *,
        velocity_limits: np.ndarray | None = None,
        connect: bool = True,
    ) -> None:
        self.config = cell_file
        self.joint_names = cell_file.joint_names
        self.control_period_s = cell_file.control_period_s
        self._period_ns = round(cell_file.control_period_s * 1e9)
        self._vmax = default_velocity_limits() if velocity_limits is None else velocity_limits
        self._lockstep = cell_file.sync == "lockstep"
        self._stale_s = cell_file.link.stale_periods * cell_file.control_period_s
        self._cond = threading.Condition()
        self._closed = False
        self._lost = ""  # once the link is lost, every later call raises it again
        self._context = rclpy.Context()
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(cell_file.node_name, context=self._context)
        cols = {n: i for i, n in enumerate(self.joint_names)}
        self._topics: dict[str, _JointTopic] = {}
        for arm in cell_file.arms:
            t = self._topics.setdefault(arm.joint_states, _JointTopic(arm.joint_states, {}))
            t.cols.update({n: cols[n] for n in arm.joints})
        for t in self._topics.values():
            self.node.create_subscription(
                JointState, t.topic, lambda m, t=t: self._on_joints(t, m), QOS
            )
        self._wrench = np.zeros(6)
        self._wrench_stamp_ns = -1
        self._wrench_arrival_s = 0.0
        self._wrench_error = ""
        self._wrench_count = 0
        self.node.create_subscription(WrenchStamped, cell_file.wrench.topic, self._on_wrench, QOS)
        self._pubs = [
            self.node.create_publisher(Float64MultiArray, arm.commands_topic, QOS)
            for arm in cell_file.arms
        ]
        self._msgs = [Float64MultiArray() for _ in self._pubs]
        self.commands_sent = 0
        # wall time from a command's publishing to the arrival of the period it produced [s]
        self.round_trips_s: list[float] = []
        self._sent_s = 0.0
        self._executor = make_executor(self._context)
        self._executor.add_node(self.node)
        self._spinner = threading.Thread(target=self._spin, name="ros2-cell", daemon=True)
        self._spinner.start()
        _OPEN.add(self)
        self._t0_ns = 0
        self._stamp_ns = -1  # the stamp of the sample the loop has now
        self._reading: CellReading | None = None
        # at rest (nothing commanded since the last stop): `read` takes the newest sample, as
        # the workbench shows the robot before any run; while commanding, one per `step`
        self._idle = True
        if connect:
            self.connect()

    # --- ROS side (the executor's thread) ---------------------------------------------------
    def _spin(self) -> None:
        try:
            while self._context.ok() and not self._closed:
                self._executor.spin_once(timeout_sec=0.05)
        except Exception as e:  # the context shut down under it (close), or a bug
            if not self._closed:
                self._lost = f"the ROS 2 executor stopped: {type(e).__name__}: {e}"
                import traceback

                traceback.print_exc()

    def _on_joints(self, topic: _JointTopic, msg: JointState) -> None:
        with self._cond:
            topic.take(msg, time.monotonic())
            self._cond.notify_all()

    def _on_wrench(self, msg: WrenchStamped) -> None:
        with self._cond:
            if msg.header.frame_id != self.config.wrench.frame_id:
                self._wrench_error = (
                    f"{self.config.wrench.topic}: frame_id {msg.header.frame_id!r}, the cell file "
                    f"says {self.config.wrench.frame_id!r} (wrench.frame_id)"
                )
            else:
                f, m = msg.wrench.force, msg.wrench.torque
                self._wrench = np.array([f.x, f.y, f.z, m.x, m.y, m.z])
                self._wrench_stamp_ns = stamp_ns(msg.header)
                self._wrench_arrival_s = time.monotonic()
                self._wrench_count += 1
            self._cond.notify_all()

    # --- the link --------------------------------------------------------------------------
    def connect(self) -> None:
        """Wait for the first joint states of every arm and the wrench; refuse (Ros2CellError)
        unknown or missing joint names, a wrong frame_id, or nothing within the timeout."""
        deadline = time.monotonic() + self.config.link.connect_timeout_s
        with self._cond:
            while True:
                errors = [t.error for t in self._topics.values() if t.error]
                if self._wrench_error:
                    errors.append(self._wrench_error)
                if errors:
                    raise Ros2CellError("; ".join(errors))
                waiting = [t.topic for t in self._topics.values() if t.count == 0]
                if self._wrench_count == 0:
                    waiting.append(self.config.wrench.topic)
                if not waiting:
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    raise Ros2CellError(
                        f"nothing received on {waiting} within {self.config.link.connect_timeout_s:g} s"
                        " (link.connect_timeout_s): is the driver (or `duet plant`) running, on "
                        "the same ROS_DOMAIN_ID and DDS transport?"
                    )
                self._cond.wait(min(left, 0.1))
            self._take_sample()
        self._t0_ns = self._stamp_ns

    def _newest_stamp(self) -> int:
        return min(t.stamp_ns for t in self._topics.values())

    def _take_sample(self) -> None:
        """The current joint states and wrench as the loop's reading (under the lock)."""
        q = np.zeros(12)
        qd = np.zeros(12)
        for t in self._topics.values():
            cols = list(t.cols.values())
            q[cols] = t.q[cols]
            qd[cols] = t.qd[cols]
        self._stamp_ns = self._newest_stamp()
        time_s = (self._stamp_ns - self._t0_ns) * 1e-9
        self._reading = CellReading(time_s, q, qd, self._wrench.copy())

    def _fail(self, why: str) -> None:
        self._lost = why
        self.stop()
        raise CellLinkLost(why)

    def _wait_next(self) -> None:
        """Block until the period after the current sample has been measured; check it."""
        if self._lost:
            raise CellLinkLost(self._lost)
        cfg = self.config
        last = self._stamp_ns
        if self._lockstep:
            deadline = time.monotonic() + cfg.link.lockstep_timeout_s
        else:
            deadline = time.monotonic() + self._stale_s
        with self._cond:
            while True:
                errors = [t.error for t in self._topics.values() if t.error]
                if errors or self._wrench_error:
                    self._fail("; ".join([*errors, self._wrench_error]).strip("; "))
                js = self._newest_stamp()
                if js > last and self._wrench_stamp_ns >= js:
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    if js > last:  # joints came, the wrench did not
                        self._fail(
                            f"wrench stale: {cfg.wrench.topic} last stamped "
                            f"{(js - self._wrench_stamp_ns) * 1e-6:.1f} ms before the joint states"
                        )
                    gone = [
                        t.topic
                        for t in self._topics.values()
                        if self.node.count_publishers(t.topic) == 0
                    ]
                    what = f"publisher of {gone} gone" if gone else "no new joint state"
                    waited = cfg.link.lockstep_timeout_s if self._lockstep else self._stale_s
                    self._fail(f"{what} within {waited:g} s of the command (link lost)")
                self._cond.wait(min(left, 0.1))
            step = js - last
            if self._lockstep:
                if abs(step - self._period_ns) > self._period_ns // 10:
                    self._fail(
                        f"clock jump: joint states stamped {step * 1e-6:+.3f} ms after the last, "
                        f"expected one period ({self._period_ns * 1e-6:g} ms)"
                    )
            else:
                now = time.monotonic()
                arrival = min(t.arrival_s for t in self._topics.values())
                if now - arrival > self._stale_s or now - self._wrench_arrival_s > self._stale_s:
                    self._fail(
                        f"stale readings: joint states {1e3 * (now - arrival):.1f} ms, wrench "
                        f"{1e3 * (now - self._wrench_arrival_s):.1f} ms old (limit "
                        f"{self._stale_s * 1e3:g} ms: link.stale_periods)"
                    )
                if step > 50 * self._period_ns:
                    self._fail(f"clock jump: joint states stamped {step * 1e-6:+.1f} ms later")
            if (js - self._wrench_stamp_ns) > self._stale_s * 1e9 or (
                self._wrench_stamp_ns - js
            ) > self._stale_s * 1e9:
                self._fail(
                    f"wrench stale: stamped {(js - self._wrench_stamp_ns) * 1e-6:+.1f} ms from "
                    "the joint states"
                )
            arrived = max(max(t.arrival_s for t in self._topics.values()), self._wrench_arrival_s)
            self.round_trips_s.append(arrived - self._sent_s)
            self._take_sample()

    def _refresh(self) -> None:
        """At rest: the newest joint states and wrench as the reading, if complete and sound."""
        with self._cond:
            if any(t.error or t.count == 0 for t in self._topics.values()) or self._wrench_error:
                return
            js = self._newest_stamp()
            if js > self._stamp_ns and self._wrench_stamp_ns >= js:
                self._take_sample()

    @property
    def label(self) -> str:
        """How the workbench names this cell."""
        c = self.config
        return f"ROS 2 · {c.description or c.node_name} ({c.sync}, {c.control_period_ms:g} ms)"

    def problems(self) -> list[str]:
        """What stops a run now: the link lost, joint names or the wrench's frame refused, or
        joint states / wrench not received for `IDLE_SILENCE_S` (or two periods, if longer)."""
        if self._lost:
            return [f"link lost: {self._lost}"]
        out: list[str] = []
        limit = max(self._stale_s, IDLE_SILENCE_S)
        with self._cond:
            now = time.monotonic()
            for t in self._topics.values():
                if t.error:
                    out.append(t.error)
                elif now - t.arrival_s > limit:
                    out.append(f"{t.topic}: no joint state for {now - t.arrival_s:.1f} s")
            if self._wrench_error:
                out.append(self._wrench_error)
            elif now - self._wrench_arrival_s > limit:
                out.append(
                    f"{self.config.wrench.topic}: no wrench for {now - self._wrench_arrival_s:.1f} s"
                )
        return out

    def round_trip_stats(self) -> dict[str, float | int]:
        """Median and p99 of `round_trips_s` [ms] (lock-step: command out, its period back)."""
        rt = np.array(self.round_trips_s) * 1e3
        if not len(rt):
            return {"periods": 0}
        return {
            "periods": len(rt),
            "median_ms": float(np.median(rt)),
            "p99_ms": float(np.percentile(rt, 99)),
            "max_ms": float(np.max(rt)),
        }

    # --- RobotCell -------------------------------------------------------------------------
    def read(self) -> CellReading:
        if self._lost:
            raise CellLinkLost(self._lost)
        if self._idle:
            self._refresh()
        r = self._reading
        return CellReading(r.time_s, r.q_rad.copy(), r.qd_rad_s.copy(), r.wrench_sensor.copy())

    def latest(self) -> CellReading:
        if self._lost:
            raise CellLinkLost(self._lost)
        return self._reading

    @property
    def t0_ns(self) -> int:
        """The cell's stamp at connect: `read().time_s` counts from it."""
        return self._t0_ns

    def _publish(self, qd: np.ndarray) -> None:
        """One command set (a command per arm); `commands_sent` counts them, zeros included."""
        for k, (pub, msg) in enumerate(zip(self._pubs, self._msgs, strict=True)):
            msg.data = qd[6 * k : 6 * k + 6].tolist()
            pub.publish(msg)
        self.commands_sent += 1

    def command(self, qd_rad_s: np.ndarray) -> None:
        """Publish the joint velocities (12,) [rad/s], each joint clipped to its limit. A value
        that is not finite publishes zeros and raises."""
        if self._lost:
            raise CellLinkLost(self._lost)
        qd = np.asarray(qd_rad_s, dtype=np.float64).reshape(-1)
        if qd.shape != (12,) or not np.all(np.isfinite(qd)):
            self.stop()
            raise ValueError(f"joint velocity command must be 12 finite values, got {qd!r}")
        if self._idle:  # the first command after a rest: from the newest reading
            self._refresh()
            self._idle = False
        self._sent_s = time.monotonic()
        self._publish(np.clip(qd, -self._vmax, self._vmax))

    def step(self) -> None:
        """Wait for the next period's joint states and wrench (lock-step: the period the plant
        ran on the command; realtime: the next one on the wall clock)."""
        self._wait_next()

    def stop(self) -> None:
        """Publish zeros on every arm's controller now (never raises). The cell is then at rest:
        `read` follows the joint states as they stream until the next command."""
        self._idle = True
        if self._closed or not self._context.ok():
            return
        try:
            self._publish(np.zeros(12))
        except Exception:
            pass

    def close(self) -> None:
        """Zeros published and delivered (as far as DDS acknowledges within 1 s), then the node
        and its context shut down."""
        if self._closed:
            return
        self.stop()
        for pub in self._pubs:
            try:
                pub.wait_for_all_acked(rclpy.duration.Duration(seconds=1.0))
            except Exception:
                pass
        self._closed = True
        self._spinner.join(timeout=1.0)
        try:
            self._executor.shutdown(timeout_sec=0.5)
            self.node.destroy_node()
            self._context.try_shutdown()
        except Exception:
            pass
        _OPEN.discard(self)

    def reset(self, q_rad: np.ndarray) -> None:
        """The arms to q at rest: nothing when they stand within `reset.tolerance_deg` of it,
        else the workbench's joint move (`JointMove`: quintic, no joint faster than
        `reset.max_speed_deg_s` or its limit), then `reset.settle_s` at rest."""
        target = np.asarray(q_rad, dtype=float)
        r = self.config.reset
        q0 = self.read().q_rad
        if np.max(np.abs(q0 - target)) <= np.deg2rad(r.tolerance_deg):
            return
        speed = min(np.deg2rad(r.max_speed_deg_s), float(np.min(self._vmax)))
        move = JointMove(q0, target, max_speed_rad_s=speed)
        t0 = self.read().time_s
        while True:
            now = self.read()
            t = now.time_s - t0
            if move.arrived(t, now.q_rad):
                break
            if t > move.duration_s + 10.0:
                off = np.rad2deg(np.max(np.abs(target - now.q_rad)))
                self.stop()
                raise CellLinkLost(
                    f"reset: the arms did not reach the start within 10 s of the move's end "
                    f"(off by {off:.2f}°)"
                )
            self.cycle(move.velocity(t, now.q_rad))
        for _ in range(max(1, round(r.settle_s / self.control_period_s))):
            self.cycle(np.zeros(12))
