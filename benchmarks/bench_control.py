"""The control tick, MuJoCo's bare physics and the whole run, measured side by side in one run.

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
  goes on; the pauses are taken out of the run's own time. The two are so timed in the same
  stretch of the run, interleaved: a shared machine slowing down or speeding up mid-run moves
  both alike, and their ratio holds (timed one after the other, it moved by ±0.3 here).

On a shared machine the whole-run period also counts the time other processes held the cores;
`cpu/ph` (the run's CPU time per period over the physics) does not.

The ratios are what to compare between machines (the absolute figures move with the load of
these shared machines): tick mean / physics, tick p99 / physics, whole-run period / physics.
The targets: tick mean ≤ 0.5, p99 ≤ 1.5, whole period ≤ 2 × the physics.

Run: `.venv/bin/python benchmarks/bench_control.py [PRESET ...]` (or `make bench`).
"""

from __future__ import annotations

import os
import statistics
import sys
import time

import mujoco
import numpy as np

from server.cell.mujoco_cell import MujocoCell
from server.session.loop import Session
from server.session.setup import prepare
from server.session.warmup import compile_hot_path
from task_library.storage import load

PRESETS = ("ring_3d_dual", "disc_single")
CAPTURE_EVERY = 50  # periods between captured in-contact states
REPEATS = 5  # periods of physics timed per captured state


def _physics_period_us(
    cell: MujocoCell, state: mujoco.MjData, scratch: mujoco.MjData
) -> list[float]:
    """Times of one control period's physics (`MujocoCell.physics_period`: the period's mj_step
    calls as the cell makes them, nothing else) from `state`, each from a fresh copy [µs]."""
    model = cell.model
    out = []
    for _ in range(REPEATS):
        mujoco.mj_copyData(scratch, model, state)
        t0 = time.perf_counter()
        cell.physics_period(scratch)
        out.append((time.perf_counter() - t0) * 1e6)
    return out


def bench(name: str) -> dict[str, float]:
    session = Session(prepare(load(name)))
    cell = session.run.cell
    scratch = mujoco.MjData(cell.model)
    physics: list[float] = []
    periods = 0
    paused_wall = paused_cpu = 0.0  # the physics timings' own time, out of the run's
    t0, c0 = time.perf_counter(), time.process_time()
    session.begin()
    while not session.state.done:
        session.step()
        periods += 1
        if periods % CAPTURE_EVERY == 0 and cell.truth().contact:
            p0, q0 = time.perf_counter(), time.process_time()
            physics += _physics_period_us(cell, cell.data, scratch)
            paused_wall += time.perf_counter() - p0
            paused_cpu += time.process_time() - q0
    wall = time.perf_counter() - t0 - paused_wall
    cpu = time.process_time() - c0 - paused_cpu
    tel = session.telemetry
    tick = tel["tick_us"]
    sim = float(tel["time_s"][-1] - tel["time_s"][0]) + cell.control_period_s
    ph = statistics.median(physics)
    period_us = wall / periods * 1e6
    return {
        "tick_median_us": float(np.median(tick)),
        "tick_mean_us": float(np.mean(tick)),
        "tick_p99_us": float(np.percentile(tick, 99)),
        "physics_period_us": ph,
        "states": len(physics) // REPEATS,
        "period_us": period_us,
        # CPU time per period: what the run costs when other processes take turns on the cores
        "period_cpu_us": cpu / periods * 1e6,
        "realtime_factor": sim / wall,
        "physics_rtf": cell.control_period_s * 1e6 / ph,
    }


def main(argv: list[str]) -> None:
    names = argv or list(PRESETS)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (`uptime`)")
    # the numba kernels load from their cache (or compile, once per install) on first use: a
    # one-time cost per process, timed here and kept out of the per-period figures
    print(f"compiled hot path ready in {compile_hot_path():.1f} s (once per process)")
    print(
        f"{'preset':<14}{'tick med':>9}{'mean':>7}{'p99':>7}{'physics':>9}{'period':>8}"
        f"{'mean/ph':>9}{'p99/ph':>8}{'run/ph':>8}{'RTF':>6}{'phys RTF':>9}{'cpu/ph':>8}"
    )
    for name in names:
        r = bench(name)
        ph = r["physics_period_us"]
        print(
            f"{name:<14}{r['tick_median_us']:>9.1f}{r['tick_mean_us']:>7.1f}{r['tick_p99_us']:>7.1f}"
            f"{ph:>9.1f}{r['period_us']:>8.1f}{r['tick_mean_us'] / ph:>9.2f}"
            f"{r['tick_p99_us'] / ph:>8.2f}{r['period_us'] / ph:>8.2f}"
            f"{r['realtime_factor']:>6.1f}{r['physics_rtf']:>9.1f}{r['period_cpu_us'] / ph:>8.2f}"
        )
    print(
        "µs; physics: one control period of bare mj_step on the run's in-contact states; "
        "period: whole-run wall time per control period; RTF: sim time / wall time; "
        "cpu/ph: the run's CPU time per period / physics (robust to other processes' load)"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
