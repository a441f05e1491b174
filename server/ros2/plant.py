"""`duet plant PRESET`: the preset's realistic MuJoCo cell served over ros2_control's topics.

Exactly the interface `Ros2Cell` drives (the cell file's topics): `sensor_msgs/JointState` of
both arms in a shuffled name order and the tool's `geometry_msgs/WrenchStamped` (frame_id: the
sensor frame) every period, stamped with the cell's clock; one `std_msgs/Float64MultiArray` per
arm's velocity controller in. Like a forward_command_controller it rejects a command whose
length is not its joint count (counted) and otherwise holds the last command.

Lock-step (the default): one period is run per complete command set (a command for each arm),
on simulated time, so a run over ROS 2 reproduces the in-process run. `--realtime`: a period
every control period of wall time, whatever arrives. The command timeout (what a real driver
should have): no command for N periods — counted in realtime, N periods' worth of wall time in
lock-step — and the held command is zeroed; in lock-step the plant then runs on the wall clock
until the arms are at rest, and waits. SIGINT/SIGTERM stop it cleanly.

`--out DIR` writes `plant.json` (periods, commands received/rejected, timeouts and the truth
figures: coverage and the contact force's error against the setpoint) and `truth.npz` (each
period's time, joints, held command and the cell's truth), which `server.ros2.scoring` joins with
a run's telemetry to score it with the very metrics code of an in-process run.

`server.ros2.env.ensure()` must have run in this process before this module is imported.
"""

from __future__ import annotations

import faulthandler
import json
import signal
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from scenes.errors import DuetError
from server.ros2.cell_file import CellFile
from server.ros2.ros2_cell import QOS, make_executor, set_stamp
from server.ros2.truth_figures import plant_truth_figures
from task_library.schema import Preset

REST_QD_RAD_S = 1e-3  # the arms count as at rest below this joint speed (every joint)
IDLE_REPUBLISH_S = 0.1  # waiting in lock-step: the last state again (late joiners see one)


def preset_cell(preset: Preset, base_dir: Path | None = None):
    """The preset's realistic cell, reset to its start exactly as an in-process run starts
    (`Session.begin`): (cell, the PreparedRun)."""
    from server.session.setup import prepare

    run = prepare(preset, base_dir=base_dir)
    run.cell.reset(run.q_start)
    return run.cell, run


class _Start(DuetError):
    pass


def calibration_plant_cell(spec):
    """The calibration's simulated cell (the sphere in the part arm's gripper), reset to the
    pose the routine starts from, exactly as an in-process calibration does."""
    from server.session.calibration import CalibrationRoutine

    routine = CalibrationRoutine(spec)
    cell = routine.cell
    start: list[np.ndarray] = []

    def grab(q, **_kw):
        start.append(np.array(q, dtype=float))
        raise _Start

    cell.reset = grab  # the routine computes its start pose, then resets the cell to it
    try:
        next(routine.events())
    except _Start:
        pass
    del cell.reset
    if not start:
        raise ValueError("the calibration routine did not start")
    cell.reset(start[0])
    return cell


class Plant:
    def __init__(
        self,
        cell,
        cell_file: CellFile,
        *,
        name: str,
        run=None,
        realtime: bool = False,
        command_timeout_periods: int = 2500,
        shuffle_seed: int = 0,
        log=print,
    ) -> None:
        """cell: a MujocoCell standing where the run starts; run: its PreparedRun (for the
        truth figures) or None."""
        if abs(cell_file.control_period_s - cell.control_period_s) > 1e-12:
            raise ValueError(
                f"control_period_ms: the cell file says {cell_file.control_period_ms:g} ms, the "
                f"cell's period is {cell.control_period_s * 1e3:g} ms (cell.control_period_ms)"
            )
        self.name = name
        self.log = log
        self.run = run
        self.cell = cell
        if list(self.cell.joint_names) != list(cell_file.joint_names):
            # Duet's plant names its joints as MuJoCo does; the cell file maps them by name
            names = dict(zip(self.cell.joint_names, cell_file.joint_names, strict=True))
        else:
            names = {n: n for n in self.cell.joint_names}
        self.cfg = cell_file
        self.realtime = realtime
        self.timeout_periods = int(command_timeout_periods)
        self.period_s = self.cell.control_period_s
        self.period_ns = round(self.period_s * 1e9)
        self.held = np.zeros(12)
        self._fresh = [False, False]
        self.received = 0
        self.rejected = 0
        self.command_sets = 0
        self.timeouts = 0
        self.timeout_stops: list[dict] = []
        self.periods = 0
        self.collision: str | None = None
        self._stopping = False
        self._rows: list[np.ndarray] = []
        self._context = rclpy.Context()
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("duet_plant", context=self._context)
        rng = np.random.default_rng(shuffle_seed)
        # one publisher per joint_states topic, its joints in a shuffled order
        self._js: list[tuple[object, JointState, np.ndarray]] = []
        by_topic: dict[str, list[int]] = {}
        for k, arm in enumerate(cell_file.arms):
            by_topic.setdefault(arm.joint_states, []).extend(range(6 * k, 6 * k + 6))
        for topic, cols in by_topic.items():
            perm = np.array(cols)[rng.permutation(len(cols))]
            msg = JointState()
            msg.name = [names[self.cell.joint_names[i]] for i in perm]
            pub = self.node.create_publisher(JointState, topic, QOS)
            self._js.append((pub, msg, perm))
        self._wrench_pub = self.node.create_publisher(WrenchStamped, cell_file.wrench.topic, QOS)
        self._wrench_msg = WrenchStamped()
        self._wrench_msg.header.frame_id = cell_file.wrench.frame_id
        for k, arm in enumerate(cell_file.arms):
            self.node.create_subscription(
                Float64MultiArray, arm.commands_topic, lambda m, k=k: self._on_command(k, m), QOS
            )
        self._executor = make_executor(self._context)
        self._executor.add_node(self.node)
        self._last_command_s = time.monotonic()
        self._last_command_period = 0
        self._timed_out = False
        self._record()

    # --- commands in ------------------------------------------------------------------------
    def _on_command(self, arm: int, msg: Float64MultiArray) -> None:
        data = msg.data
        if len(data) != 6:
            self.rejected += 1
            if self.rejected <= 5:
                self.log(
                    f"rejected a command of {len(data)} values on "
                    f"{self.cfg.arms[arm].commands_topic} (expected 6); holding the last one"
                )
            return
        self.held[6 * arm : 6 * arm + 6] = np.frombuffer(data, dtype=np.float64)
        self._fresh[arm] = True
        self.received += 1
        self._last_command_s = time.monotonic()
        self._last_command_period = self.periods
        if self._timed_out:
            self._timed_out = False
            self.log("commands again: the timeout's stop is over")

    # --- one period ---------------------------------------------------------------------------
    def _publish(self) -> None:
        r = self.cell.latest()
        t_ns = round(r.time_s * 1e9)
        w = self._wrench_msg
        set_stamp(w.header, t_ns)
        f, m = w.wrench.force, w.wrench.torque
        f.x, f.y, f.z, m.x, m.y, m.z = (float(v) for v in r.wrench_sensor)
        self._wrench_pub.publish(w)  # the wrench first: a joint state means "the period is in"
        for pub, msg, perm in self._js:
            set_stamp(msg.header, t_ns)
            msg.position = r.q_rad[perm].tolist()
            msg.velocity = r.qd_rad_s[perm].tolist()
            pub.publish(msg)
        self._last_publish_s = time.monotonic()

    def _record(self) -> None:
        r = self.cell.latest()
        truth = self.cell.truth().values
        self._rows.append(
            np.concatenate([[r.time_s], r.q_rad, r.qd_rad_s, self.held, truth]).astype(np.float64)
        )

    def _step(self) -> None:
        self.cell.cycle(self.held)
        self.periods += 1
        if self.periods % 1000 == 0:
            self.log(f"period {self.periods} (t = {self.cell.latest().time_s:.2f} s)")
        hit = self.cell.collision()
        if hit is not None and self.collision is None:
            self.collision = f"{hit.body_a} ({hit.geom_a}) touched {hit.body_b} ({hit.geom_b})"
            self.log(f"collision: {self.collision}; the arms are braked")
        self._record()
        self._publish()

    def _command_timeout(self) -> None:
        self.timeouts += 1
        self.held[:] = 0.0
        self._timed_out = True
        # a half command set (one arm's came, the other's never will) is void once stopped:
        # left fresh, it read as "commands again" and ended the run to rest after one period
        # (seen when the run was killed between the two arms' commands, beside a CPU hog)
        self._fresh = [False, False]
        without = self.periods - self._last_command_period
        wall = time.monotonic() - self._last_command_s
        self.log(
            f"command timeout: no command for {self.timeout_periods} periods; the arms are stopped"
        )
        self.timeout_stops.append(
            {
                "period": self.periods,
                "periods_without_command": without,  # lock-step: the wall time says it
                "wall_s_without_command": round(wall, 4),
                "periods_to_rest": None,
            }
        )

    def _at_rest(self) -> bool:
        return float(np.max(np.abs(self.cell.latest().qd_rad_s))) < REST_QD_RAD_S

    def request_stop(self, *_args) -> None:
        self._stopping = True

    # --- the loops ----------------------------------------------------------------------------
    def serve(self) -> None:
        self._publish()
        self.log(
            f"plant {self.name!r} serving ({'realtime' if self.realtime else 'lock-step'}, "
            f"period {self.period_s * 1e3:g} ms, command timeout {self.timeout_periods} periods)"
        )
        try:
            if self.realtime:
                self._serve_realtime()
            else:
                self._serve_lockstep()
        finally:
            self._executor.shutdown(timeout_sec=0.5)
            self.node.destroy_node()
            self._context.try_shutdown()

    def _spin(self, timeout_s: float) -> None:
        self._executor.spin_once(timeout_sec=max(0.0, timeout_s))

    def _serve_lockstep(self) -> None:
        timeout_s = self.timeout_periods * self.period_s
        while not self._stopping:
            self._spin(0.01)
            if all(self._fresh):
                self._fresh = [False, False]
                self.command_sets += 1
                self._step()
                continue
            now = time.monotonic()
            if not self._timed_out and now - self._last_command_s > timeout_s and self.command_sets:
                self._command_timeout()
                self._run_to_rest()
            elif now - self._last_publish_s > IDLE_REPUBLISH_S:
                self._publish()

    def _run_to_rest(self) -> None:
        """After a timeout in lock-step: periods on the wall clock, zero commanded, until the
        arms are at rest (as a robot's own cycle goes on)."""
        stop = self.timeout_stops[-1]
        k = 0
        next_t = time.monotonic()
        while not self._stopping and self._timed_out:
            self._step()
            k += 1
            if self._at_rest() and k >= 2:
                stop["periods_to_rest"] = k
                self.log(f"at rest {k} periods after the timeout")
                return
            next_t += self.period_s
            self._spin(next_t - time.monotonic())
            if any(self._fresh):  # commands again
                return

    def _serve_realtime(self) -> None:
        next_t = time.monotonic()
        while not self._stopping:
            while True:
                left = next_t - time.monotonic()
                if left <= 0:
                    break
                self._spin(left)
            if any(self._fresh):
                self.command_sets += 1
                self._fresh = [False, False]
            self._step()
            stop = self.timeout_stops[-1] if self.timeout_stops else None
            if stop is not None and self._timed_out and stop["periods_to_rest"] is None:
                if self._at_rest():
                    stop["periods_to_rest"] = self.periods - stop["period"]
                    self.log(f"at rest {stop['periods_to_rest']} periods after the timeout")
            if (
                not self._timed_out
                and self.received
                and self.periods - self._last_command_period > self.timeout_periods
            ):
                self._command_timeout()
            next_t += self.period_s
            if time.monotonic() - next_t > 10 * self.period_s:
                next_t = time.monotonic()  # overrun: no catching up in a burst

    # --- results ------------------------------------------------------------------------------
    def truth_rows(self) -> np.ndarray:
        return np.array(self._rows)

    def summary(self) -> dict:
        rows = self.truth_rows()
        return {
            "preset": self.name,
            "sync": "realtime" if self.realtime else "lockstep",
            "control_period_ms": self.period_s * 1e3,
            "periods_stepped": self.periods,
            # lock-step: each command set runs one period; the rest ran after a timeout
            "command_sets": self.command_sets,
            "periods_after_timeouts": self.periods - self.command_sets
            if not self.realtime
            else None,
            "commands_received": self.received,
            "commands_rejected": self.rejected,
            "command_timeout_periods": self.timeout_periods,
            "command_timeouts": self.timeouts,
            "timeout_stops": self.timeout_stops,
            "collision": self.collision,
            "sim_time_s": float(rows[-1, 0] - rows[0, 0]) if len(rows) else 0.0,
            "truth": (
                plant_truth_figures(self.run, rows[:, 37:], rows[:, 0])
                if self.run is not None
                else None
            ),
        }

    def write(self, out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        rows = self.truth_rows()
        np.savez_compressed(
            out / "truth.npz",
            time_s=rows[:, 0],
            q_rad=rows[:, 1:13],
            qd_rad_s=rows[:, 13:25],
            qd_cmd_held=rows[:, 25:37],
            truth=rows[:, 37:],
        )
        (out / "plant.json").write_text(json.dumps(self.summary(), indent=2), encoding="utf-8")


def serve_plant(
    preset: Preset | None,
    cell_file: CellFile,
    *,
    realtime: bool,
    command_timeout_periods: int,
    out_dir: Path | None,
    base_dir: Path | None = None,
    calibration=None,
) -> int:
    """Serve the preset's cell, or with `calibration` (a CalibrationSpec) the calibration's."""

    def log(msg: str) -> None:
        print(f"[plant] {msg}", file=sys.stderr, flush=True)

    if calibration is not None:
        cell, run, name = calibration_plant_cell(calibration), None, "calibration"
    else:
        cell, run = preset_cell(preset, base_dir)
        name = preset.name
    plant = Plant(
        cell,
        cell_file,
        name=name,
        run=run,
        realtime=realtime,
        command_timeout_periods=command_timeout_periods,
        log=log,
    )
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # where it is, on demand
    signal.signal(signal.SIGINT, plant.request_stop)
    signal.signal(signal.SIGTERM, plant.request_stop)
    try:
        plant.serve()
    finally:
        s = plant.summary()
        log(
            f"stopped: {s['periods_stepped']} periods, {s['commands_received']} commands "
            f"received, {s['commands_rejected']} rejected, {s['command_timeouts']} timeouts"
        )
        if out_dir is not None:
            plant.write(out_dir)
            log(f"wrote {out_dir}/plant.json, truth.npz")
    return 0
