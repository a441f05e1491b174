"""The control tick, the cell's physics, a plain two-arm model's and the whole run, side by side.

For `ring_3d_dual` (two arms, relative mode, every null-space objective on, 3-D tracking) and
`disc_single`, in one process:

- first, the one-time load (or, once per install, the compilation) of the numba kernels;
- the run itself, headless: wall time per control period (read, tick, command, telemetry,
  physics — everything) and the real-time factor;
- the controller tick (read → command, the hot path) from the run's own telemetry: median,
  mean, p99 [µs];
- the bare physics of one control period (`MujocoCell.physics_period`: the period's `mj_step`
  calls, the very ones the cell makes, nothing else) timed on the states the run goes through
  while in contact: every `CAPTURE_EVERY` periods in contact the run pauses, a copy of the
  cell's `MjData` is stepped one period `REPEATS` times (each from a fresh copy), and the run
  goes on; the pauses are taken out of the run's own time;
- beside each of those, interleaved with it, the same period of a **plain two-arm MuJoCo
  model** built here from `scenes/arms.py`: the same two arms (links, masses, armature, joint
  damping, position servos with the cell's gains, the same integrator and 1 ms step), no
  workpiece, no table, no tool, no history buffers, no clearance gap; the two arms' links
  collide with each other only. It is posed at the cell's joint positions and velocities and
  servo references of that moment and stepped as many times as the cell's period (four at
  4 ms). What the cell's physics costs beyond it is the cell's own: tool, compliance,
  workpiece contacts, arm collisions and clearance pairs, sensors. Timed interleaved, a shared
  machine slowing down or speeding up mid-run moves all three alike, and their ratios hold.

Ratios, like with like: tick median / physics median (`med/med`), tick mean / physics mean
(`mean/mean`: a mean is sensitive to pre-emption on a shared machine, so it is divided by a
mean), tick p99 / physics median, whole-run period / physics median, physics / plain model
(median over median). On a shared machine the whole-run period also counts the time other
processes held the cores; `cpu/ph` (the run's CPU time per period over the physics median)
does not.

Last, **the whole run end to end**: `duet run PRESET` in a fresh process, timed from before the
process is started to the loop's first period, to its result line (printed once metrics.json
is written) and to its exit,
beside the loop's own wall time (`metrics.json` `wall_time_s`), on a warm install: the kernels
compiled, and the payload identified by a first, untimed run into the same throw-away
`$DUET_CONFIG_DIR` (as a second `duet run` of a cell finds it). `END_TO_END_RUNS` timed runs,
median.

The targets (issue 30): physics in contact ≤ 1.5 × the plain model; whole-run period ≤ 1.5 ×
the physics; `duet run disc_single` to metrics ≤ 1.3 × its loop; tick mean ≤ 0.5 × physics.
The machine's load average is printed before and after: quote it with the figures.

Run: `.venv/bin/python benchmarks/bench_control.py [PRESET ...]` (or `make bench`);
`--no-end-to-end` skips the fresh-process runs.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from scenes.arms import DEFAULT_LAYOUT
from scenes.cell_mjcf import PART_ARM_BIT, TOOL_ARM_BIT, _arm_xml, servo_gains
from server.cell.mujoco_cell import MujocoCell
from server.session.loop import Session
from server.session.setup import prepare
from server.session.warmup import compile_hot_path
from task_library.storage import load

PRESETS = ("ring_3d_dual", "disc_single")
CAPTURE_EVERY = 50  # periods between captured in-contact states
REPEATS = 5  # periods of physics timed per captured state (each model)
END_TO_END_RUNS = 3
REPO = Path(__file__).resolve().parents[1]


def plain_two_arm_model() -> mujoco.MjModel:
    """The cell's two arms alone (`scenes/arms.py` through the cell's own arm generator):
    links, masses, armature and damping, position servos with the cell's gains; no workpiece,
    table, tool or sensors, no history buffers, margin and gap 0; the arms' links collide with
    the other arm's only (as in the cell)."""
    lay = DEFAULT_LAYOUT
    arms = [
        _arm_xml(lay.tool_arm, lay.tool_arm_base, "", TOOL_ARM_BIT, PART_ARM_BIT, 0.0),
        _arm_xml(lay.part_arm, lay.part_arm_base, "", PART_ARM_BIT, TOOL_ARM_BIT, 0.0),
    ]
    actuators = []
    for arm in (lay.tool_arm, lay.part_arm):
        for i, j in enumerate(arm.joints):
            kp, kv = servo_gains(i)
            actuators.append(
                f'<position name="{arm.name}/{j.name}" joint="{arm.name}/{j.name}" kp="{kp}" '
                f'kv="{kv}" inheritrange="1"/>'
            )
    xml = f"""<mujoco model="plain_two_arms">
  <compiler angle="radian" autolimits="true" inertiafromgeom="auto"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" gravity="0 0 -9.81"/>
  <worldbody>{"".join(arms)}</worldbody>
  <actuator>{"".join(actuators)}</actuator>
</mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


class PlainPeriod:
    """The plain model posed at a cell's state: the arms' joints and servo references by name."""

    def __init__(self, cell: MujocoCell, model: mujoco.MjModel) -> None:
        self.model, self.steps = model, cell._substeps
        cm = cell.model
        names = [model.joint(j).name for j in range(model.njnt)]
        self.q_src = np.array([cm.jnt_qposadr[cm.joint(n).id] for n in names])
        self.v_src = np.array([cm.jnt_dofadr[cm.joint(n).id] for n in names])
        self.q_dst = np.array([model.jnt_qposadr[j] for j in range(model.njnt)])
        self.v_dst = np.array([model.jnt_dofadr[j] for j in range(model.njnt)])
        acts = [model.actuator(a).name for a in range(model.nu)]
        self.u_src = np.array([cm.actuator(n).id for n in acts])
        self.state = mujoco.MjData(model)
        self.scratch = mujoco.MjData(model)

    def pose(self, d: mujoco.MjData) -> None:
        s = self.state
        mujoco.mj_resetData(self.model, s)
        s.qpos[self.q_dst] = d.qpos[self.q_src]
        s.qvel[self.v_dst] = d.qvel[self.v_src]
        s.ctrl[:] = d.ctrl[self.u_src]
        mujoco.mj_forward(self.model, s)

    def time_us(self) -> float:
        mujoco.mj_copyData(self.scratch, self.model, self.state)
        t0 = time.perf_counter()
        mujoco.mj_step(self.model, self.scratch, self.steps)
        return (time.perf_counter() - t0) * 1e6


def _cell_period_us(cell: MujocoCell, state: mujoco.MjData, scratch: mujoco.MjData) -> float:
    """One control period's physics (`MujocoCell.physics_period`) from a fresh copy of `state`."""
    mujoco.mj_copyData(scratch, cell.model, state)
    t0 = time.perf_counter()
    cell.physics_period(scratch)
    return (time.perf_counter() - t0) * 1e6


def bench(name: str, plain_model: mujoco.MjModel) -> dict[str, float]:
    session = Session(prepare(load(name)))
    cell = session.run.cell
    scratch = mujoco.MjData(cell.model)
    plain = PlainPeriod(cell, plain_model)
    physics: list[float] = []
    plain_us: list[float] = []
    periods = 0
    paused_wall = paused_cpu = 0.0  # the physics timings' own time, out of the run's
    t0, c0 = time.perf_counter(), time.process_time()
    session.begin()
    while not session.state.done:
        session.step()
        periods += 1
        if periods % CAPTURE_EVERY == 0 and cell.truth().contact:
            p0, q0 = time.perf_counter(), time.process_time()
            plain.pose(cell.data)
            for _ in range(REPEATS):  # interleaved: the cell's period, the plain model's
                physics.append(_cell_period_us(cell, cell.data, scratch))
                plain_us.append(plain.time_us())
            paused_wall += time.perf_counter() - p0
            paused_cpu += time.process_time() - q0
    wall = time.perf_counter() - t0 - paused_wall
    cpu = time.process_time() - c0 - paused_cpu
    tel = session.telemetry
    tick = tel["tick_us"]
    sim = float(tel["time_s"][-1] - tel["time_s"][0]) + cell.control_period_s
    return {
        "tick_median_us": float(np.median(tick)),
        "tick_mean_us": float(np.mean(tick)),
        "tick_p99_us": float(np.percentile(tick, 99)),
        "physics_median_us": statistics.median(physics),
        "physics_mean_us": statistics.fmean(physics),
        "plain_median_us": statistics.median(plain_us),
        "plain_mean_us": statistics.fmean(plain_us),
        "states": len(physics) // REPEATS,
        "period_us": wall / periods * 1e6,
        # CPU time per period: what the run costs when other processes take turns on the cores
        "period_cpu_us": cpu / periods * 1e6,
        "realtime_factor": sim / wall,
    }


# `duet run` as its console script runs it (`server.cli.main`), with one line added: the wall
# clock when the loop's first period begins (`Session.begin`), printed for the benchmark
_DUET_RUN = r"""
import sys, time
from server.session import loop
begin = loop.Session.begin
def first_period(self):
    print("FIRST_PERIOD", time.time(), flush=True)
    begin(self)
loop.Session.begin = first_period
from server.cli import main
sys.exit(main(sys.argv[1:]))
"""


def end_to_end(name: str, config_dir: Path, out: Path) -> dict[str, float]:
    """`duet run NAME` in a fresh process: seconds to its first period, to its result line
    (metrics.json written just before it) and to its exit, and the loop's own wall time from
    its metrics.json."""
    env = {**os.environ, "DUET_CONFIG_DIR": str(config_dir), "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-c", _DUET_RUN, "run", name, "--quiet", "--out", str(out)]
    start, t0 = time.time(), time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, text=True)
    to_first = to_metrics = None
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("FIRST_PERIOD "):
            to_first = float(line.split()[1]) - start
        elif to_metrics is None and line.startswith("outcome "):
            to_metrics = time.perf_counter() - t0
    _, status, usage = os.wait4(proc.pid, 0)  # the child's own CPU time, too
    to_exit = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode not in (0, 1) or to_metrics is None or to_first is None:
        raise RuntimeError(f"duet run {name} failed with exit code {proc.returncode}")
    loop_s = json.loads((out / "metrics.json").read_text())["wall_time_s"]
    return {"to_first_s": to_first, "to_metrics_s": to_metrics, "to_exit_s": to_exit,
            "loop_s": loop_s, "cpu_s": usage.ru_utime + usage.ru_stime}  # fmt: skip


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cores"


def main(argv: list[str]) -> None:
    e2e = "--no-end-to-end" not in argv
    names = [a for a in argv if not a.startswith("--")] or list(PRESETS)
    print(_load())
    # the numba kernels load from their cache (or compile, once per install) on first use: a
    # one-time cost per process, timed here and kept out of the per-period figures
    print(f"compiled hot path ready in {compile_hot_path():.1f} s (once per process)")
    plain_model = plain_two_arm_model()
    print(
        f"plain two-arm model: {plain_model.njnt} joints, {plain_model.ngeom} geoms, "
        f"{plain_model.nu} position servos (scenes/arms.py; no workpiece, table or tool)"
    )
    print(
        f"{'preset':<14}{'tick med':>9}{'mean':>7}{'p99':>7}{'phys med':>9}{'mean':>7}"
        f"{'plain med':>10}{'mean':>6}{'period':>8}{'med/med':>8}{'mean/mean':>10}"
        f"{'p99/ph':>7}{'run/ph':>7}{'ph/plain':>9}{'RTF':>6}{'cpu/ph':>7}"
    )
    for name in names:
        r = bench(name, plain_model)
        ph, pm = r["physics_median_us"], r["physics_mean_us"]
        print(
            f"{name:<14}{r['tick_median_us']:>9.1f}{r['tick_mean_us']:>7.1f}"
            f"{r['tick_p99_us']:>7.1f}{ph:>9.1f}{pm:>7.1f}{r['plain_median_us']:>10.1f}"
            f"{r['plain_mean_us']:>6.1f}{r['period_us']:>8.1f}"
            f"{r['tick_median_us'] / ph:>8.2f}{r['tick_mean_us'] / pm:>10.2f}"
            f"{r['tick_p99_us'] / ph:>7.2f}{r['period_us'] / ph:>7.2f}"
            f"{ph / r['plain_median_us']:>9.2f}{r['realtime_factor']:>6.1f}"
            f"{r['period_cpu_us'] / ph:>7.2f}"
        )
    print(
        "µs per control period; phys: the cell's bare mj_step period on the run's in-contact "
        f"states ({REPEATS} per state), plain: the plain two-arm model's period on the same "
        "states, interleaved; period: whole-run wall time per control period; RTF: sim time / "
        "wall time; cpu/ph: the run's CPU time per period / physics median"
    )
    if e2e:
        print(f"\nwhole run end to end (`duet run PRESET`, fresh process, warm install; median "
              f"of {END_TO_END_RUNS} after an untimed run that stores the identification)")  # fmt: skip
        print(
            f"{'preset':<14}{'1st period':>11}{'to metrics':>11}{'to exit':>9}{'loop':>7}"
            f"{'metrics/loop':>13}{'exit/loop':>10}{'CPU to exit':>12}"
        )
        with tempfile.TemporaryDirectory(prefix="duet_bench_") as tmp:
            for name in names:
                cfg, out = Path(tmp) / "config", Path(tmp) / name
                end_to_end(name, cfg, out)  # stores the payload identification, loads caches
                runs = [end_to_end(name, cfg, out) for _ in range(END_TO_END_RUNS)]
                med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
                print(
                    f"{name:<14}{med['to_first_s']:>10.2f}s"
                    f"{med['to_metrics_s']:>10.2f}s{med['to_exit_s']:>8.2f}s"
                    f"{med['loop_s']:>6.2f}s{med['to_metrics_s'] / med['loop_s']:>13.2f}"
                    f"{med['to_exit_s'] / med['loop_s']:>10.2f}{med['cpu_s']:>11.2f}s"
                )
        print("1st period: process start to the loop's first period; to metrics: to its result "
              "line (metrics.json written); to exit: the telemetry file and the report too; "
              "loop: the run's own wall time (metrics.json); CPU to exit: the process's CPU time "
              "(user + system), which other tenants of the cores do not inflate")  # fmt: skip
    print(_load())


if __name__ == "__main__":
    main(sys.argv[1:])
