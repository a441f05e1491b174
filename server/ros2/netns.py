"""Run ROS 2 processes where DDS cannot reach any network: a private network namespace.

`in_private_network(argv)` runs a command under `unshare -n` (root) with only the loopback
interface, brought up, and the project's DDS settings: Fast DDS's shared-memory transport alone
(`FASTDDS_BUILTIN_TRANSPORTS=SHM`) and a random `ROS_DOMAIN_ID` (shared memory is host-wide: two
tests at once must not hear each other). The tests and the benchmark start `duet plant` and
`duet run --cell ros2` through it, and check with `udp_sockets()` (`ss -uanp` inside the
namespace) that no UDP socket is open while they run.

Test and benchmark tooling: nothing in a run imports it.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from scenes.errors import DuetError
from server.ros2 import env as ros_env

DUET = [sys.executable, "-m", "server.cli"]


class NetnsUnavailable(DuetError, RuntimeError):
    """No private network namespace can be made here (not root, or no unshare)."""


def available() -> str:
    """'' when a private network namespace can be made here, else why not."""
    if os.geteuid() != 0:
        return "unshare -n needs root"
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip (util-linux, iproute2) missing"
    return ""


def ros_environment(domain_id: int | None = None) -> dict[str, str]:
    """The environment of a process in the namespace: the ROS 2 wheels importable, SHM only, a
    random domain (0–101 and 215–232 are the ports' safe range; SHM needs none but keep to it)."""
    env = ros_env.subprocess_environment()
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "SHM"
    env["ROS_DOMAIN_ID"] = str(random.randint(1, 101) if domain_id is None else domain_id)
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def wrap(argv: list[str]) -> list[str]:
    """argv run in a new network namespace with only `lo`, up."""
    why = available()
    if why:
        raise NetnsUnavailable(why)
    script = 'ip link set lo up && exec "$@"'
    return ["unshare", "-n", "--", "sh", "-c", script, "sh", *argv]


def udp_sockets() -> list[str]:
    """The UDP sockets of this network namespace (`ss -uanp`), one line each."""
    out = subprocess.run(["ss", "-uanp"], capture_output=True, text=True, check=True).stdout
    return [line for line in out.splitlines()[1:] if line.strip()]


class Proc:
    """A child process with its stderr+stdout in a file, and a wait for a line in it."""

    def __init__(self, argv: list[str], log: Path, env: dict[str, str], cwd: Path) -> None:
        self.log = log
        self._f = open(log, "w")  # closed in wait
        self.p = subprocess.Popen(argv, stdout=self._f, stderr=subprocess.STDOUT, env=env, cwd=cwd)

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def wait_for(self, needle: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if needle in self.text():
                return True
            if self.p.poll() is not None:
                return needle in self.text()
            time.sleep(0.1)
        return False

    def wait(self, timeout_s: float) -> int:
        try:
            return self.p.wait(timeout=timeout_s)
        finally:
            self._f.close()

    def interrupt(self, timeout_s: float = 60.0) -> int:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
        try:
            return self.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.p.kill()
            return self.wait(10.0)

    def kill9(self) -> None:
        self.p.send_signal(signal.SIGKILL)
        self.p.wait(timeout=10.0)


def project_root() -> Path:
    return Path(__file__).resolve().parents[2]


# --- scenarios, run inside the namespace (`python -m server.ros2.netns SCENARIO …`) ----------
def _pair(a) -> dict:
    """`duet plant` + `duet run --cell ros2` (preset `calibration`: `duet plant --calibration` +
    `duet calibrate --cell ros2`); optionally kill -9 of the run mid-way."""
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    env, root = dict(os.environ), project_root()
    if a.preset == "calibration":  # the base calibration's cell and `duet calibrate`
        plant_argv = [*DUET, "plant", "--calibration"]
        run_argv = [*DUET, "calibrate", "--cell", "ros2", "--out", str(out / "run")]
    else:
        plant_argv = [*DUET, "plant", a.preset]
        run_argv = [*DUET, "run", a.preset, "--cell", "ros2", "--quiet", "--out", str(out / "run")]
    plant_argv += ["--out", str(out / "plant"), *a.plant_arg]
    plant = Proc(plant_argv, out / "plant.log", env, root)
    res: dict = {"udp_sockets": None}
    try:
        if not plant.wait_for("serving", a.timeout):
            raise RuntimeError(f"the plant did not start:\n{plant.text()}")
        t0 = time.monotonic()
        run = Proc([*run_argv, *a.run_arg], out / "run.log", env, root)
        if plant.wait_for("period 1000 ", a.timeout):  # the run is under way: DDS is in use
            res["udp_sockets"] = udp_sockets()
        if a.kill_at_period:
            if not plant.wait_for(f"period {a.kill_at_period} ", a.timeout):
                raise RuntimeError(f"the run did not get to period {a.kill_at_period}")
            run.kill9()
            res["run_rc"] = run.p.returncode
            res["killed"] = True
            plant.wait_for("at rest", 60.0)
        else:
            res["run_rc"] = run.wait(a.timeout)
        res["run_wall_s"] = time.monotonic() - t0
    finally:
        res["plant_rc"] = plant.interrupt()
    return res


def _short(a) -> dict:
    """A realtime plant; this process commands it: a valid command, then a short one."""
    ros_env.ensure(reexec=False)
    import numpy as np
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from server.ros2.cell_file import load_cell_file
    from server.ros2.ros2_cell import QOS

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_cell_file(None)
    plant_argv = [*DUET, "plant", a.preset, "--realtime", "--out", str(out / "plant"), *a.plant_arg]
    plant = Proc(plant_argv, out / "plant.log", dict(os.environ), project_root())
    res: dict = {}
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("duet_short_command_test", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    states: list[tuple[float, dict[str, float]]] = []

    def on_js(m: JointState) -> None:
        states.append((time.monotonic(), dict(zip(m.name, m.velocity, strict=True))))

    node.create_subscription(JointState, cfg.tool_arm.joint_states, on_js, QOS)
    pubs = [node.create_publisher(Float64MultiArray, arm.commands_topic, QOS) for arm in cfg.arms]

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)

    def send(k: int, values: list[float]) -> None:
        pubs[k].publish(Float64MultiArray(data=values))

    try:
        if not plant.wait_for("serving", a.timeout):
            raise RuntimeError(f"the plant did not start:\n{plant.text()}")
        spin(1.0)
        joint = cfg.tool_arm.joints[0]
        v = 0.05  # rad/s on the tool arm's A1, well inside its limit
        deadline = time.monotonic() + a.timeout
        # valid commands until the joint runs at the commanded speed (the plant's first period
        # may compile its kernels when their cache is stale), then 0.3 s more
        while time.monotonic() < deadline:
            send(0, [v, 0, 0, 0, 0, 0])
            send(1, [0.0] * 6)
            spin(0.02)
            if states and abs(states[-1][1][joint] - v) < 0.05 * v:
                break
        for _ in range(15):
            send(0, [v, 0, 0, 0, 0, 0])
            send(1, [0.0] * 6)
            spin(0.02)
        before = [s[1][joint] for s in states[-10:]]
        send(0, [0.0] * 5)  # short: rejected, the last command held until the timeout
        spin(a.after_short_s)
        res.update(
            joint=joint,
            commanded=v,
            velocity_before=float(np.median(before)),
            velocity_at_end=float(abs(states[-1][1][joint])),
            udp_sockets=udp_sockets(),
        )
    finally:
        res["plant_rc"] = plant.interrupt()
        executor.shutdown(timeout_sec=0.5)
        node.destroy_node()
        ctx.try_shutdown()
    return res


def _idle(a) -> dict:
    """A realtime plant and a Ros2Cell in this process, as `duet serve --cell ros2` holds it:
    the joint states stream before any command, `problems()` is empty, `reset` moves the arms
    2° at the safe speed; then the plant stops and `problems()` names the silence."""
    ros_env.ensure(reexec=False)
    import numpy as np

    from server.ros2.cell_file import DEFAULT_CELL_FILE, load_cell_file
    from server.ros2.ros2_cell import IDLE_SILENCE_S, Ros2Cell

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    realtime = out / "realtime.toml"
    text = DEFAULT_CELL_FILE.read_text(encoding="utf-8")
    # realtime, and readings as old as 1 s still fresh: two Python processes on a shared,
    # loaded test machine keep no 8 ms deadline (the link's own checks are tested in lock-step)
    text = text.replace('sync = "lockstep"', 'sync = "realtime"', 1)
    text = text.replace("stale_periods = 2.0", "stale_periods = 250.0", 1)
    realtime.write_text(text, "utf-8")
    plant_argv = [*DUET, "plant", a.preset, "--realtime", "--cell-file", str(realtime)]
    plant = Proc([*plant_argv, *a.plant_arg], out / "plant.log", dict(os.environ), project_root())
    res: dict = {}
    cell = None
    try:
        if not plant.wait_for("serving", a.timeout):
            raise RuntimeError(f"the plant did not start:\n{plant.text()}")
        cell = Ros2Cell(load_cell_file(realtime))
        res["label"] = cell.label
        first = cell.read()
        time.sleep(0.5)
        second = cell.read()
        res["streamed_s"] = second.time_s - first.time_s  # nothing commanded meanwhile
        res["problems_live"] = cell.problems()
        commanded: list[float] = []
        cycle = cell.cycle

        def recorded(qd):
            commanded.append(float(np.max(np.abs(qd))))
            cycle(qd)

        cell.cycle = recorded
        target = second.q_rad.copy()
        target[0] += np.deg2rad(2.0)  # the tool arm's A1
        t0 = time.monotonic()
        cell.reset(target)
        res["reset_wall_s"] = time.monotonic() - t0
        res["reset_max_command_deg_s"] = float(np.rad2deg(max(commanded)))
        res["reset_error_deg"] = float(np.rad2deg(np.max(np.abs(cell.read().q_rad - target))))
        res["udp_sockets"] = udp_sockets()
        res["plant_rc"] = plant.interrupt()
        time.sleep(IDLE_SILENCE_S + 0.5)
        res["problems_after_plant_stopped"] = cell.problems()
    finally:
        if cell is not None:
            cell.close()
        if "plant_rc" not in res:
            res["plant_rc"] = plant.interrupt()
    return res


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json

    p = argparse.ArgumentParser(prog="python -m server.ros2.netns")
    p.add_argument("scenario", choices=["pair", "short", "idle"])
    p.add_argument("preset")
    p.add_argument("--out", required=True)
    p.add_argument("--plant-arg", action="append", default=[])
    p.add_argument("--run-arg", action="append", default=[])
    p.add_argument("--kill-at-period", type=int, default=0)
    p.add_argument("--timeout", type=float, default=600.0)
    p.add_argument("--after-short-s", type=float, default=1.5)
    a = p.parse_args(argv)
    res = {"pair": _pair, "short": _short, "idle": _idle}[a.scenario](a)
    (Path(a.out) / "scenario.json").write_text(json.dumps(res, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
