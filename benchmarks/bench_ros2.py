"""A lock-stepped run over ROS 2 next to the same run in process.

Runs `duet plant PRESET` and `duet run PRESET --cell ros2` (two processes, rclpy + Fast DDS from
the PyPI wheels, shared-memory transport, in a private network namespace: `server/ros2/netns.py`)
and the same preset in process, and prints:
  * the round trip of one period over ROS 2: from the run's command published to the arrival of
    the period the plant ran on it (joint states + wrench), median and p99 [ms];
  * the real-time factor (simulated time / wall time of the loop) of both runs;
  * that no UDP socket was open while they ran.

Needs root (unshare -n) and `make ros2`. Run: `.venv/bin/python benchmarks/bench_ros2.py
[PRESET]` (default disc_single; ~2 min on this machine). It stores an accepted payload
identification in a temporary DUET_CONFIG_DIR first, so both runs use the same payload.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from server.ros2 import netns  # noqa: E402


def main() -> int:
    preset_name = sys.argv[1] if len(sys.argv) > 1 else "disc_single"
    why = netns.available()
    if why:
        print(f"bench_ros2: skipped ({why})")
        return 0
    from server.session import identification as ident
    from server.session.runner import run_preset
    from task_library.storage import load

    with tempfile.TemporaryDirectory(prefix="bench_ros2_") as tmp:
        tmp_path = Path(tmp)
        os.environ["DUET_CONFIG_DIR"] = str(tmp_path / "config")
        preset = load(preset_name)
        ident.save_identification(ident.store_key(preset), ident.identify(preset))
        ref, _ = run_preset(preset, tmp_path / "in_process")
        out = tmp_path / "ros2"
        argv = netns.wrap(
            [sys.executable, "-m", "server.ros2.netns", "pair", preset_name, "--out", str(out)]
        )
        env = netns.ros_environment()
        subprocess.run(argv, env=env, cwd=ROOT, check=True, timeout=1800)
        res = json.loads((out / "scenario.json").read_text())
        run = json.loads((out / "run" / "metrics.json").read_text())
        link = json.loads((out / "run" / "ros2.json").read_text())
        plant = json.loads((out / "plant" / "plant.json").read_text())
    rt = link["round_trip"]
    print(f"bench_ros2: {preset_name}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} (1 min) at the "
          "start: the round trip waits for both processes to get a core")  # fmt: skip
    print(
        f"  round trip per period over ROS 2 (lock-step, {rt['periods']} periods): median "
        f"{rt['median_ms']:.2f} ms, p99 {rt['p99_ms']:.2f} ms, max {rt['max_ms']:.1f} ms"
    )
    print(
        f"  real-time factor: in process {ref['realtime_factor']:.2f}, over ROS 2 "
        f"{run['realtime_factor']:.2f} (sim {run['sim_time_s']:.1f} s; run outcome "
        f"{run['outcome']})"
    )
    print(
        f"  plant: {plant['periods_stepped']} periods, {plant['commands_received']} commands, "
        f"{plant['commands_rejected']} rejected; run sent {link['commands_sent']} command sets"
    )
    print(f"  UDP sockets open during the run: {len(res['udp_sockets'] or [])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
