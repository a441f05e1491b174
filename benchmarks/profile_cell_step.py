"""Where the cell's physics goes: MuJoCo's own timers per stage, on the states of a real run.

For each preset (default `ring_3d_dual`, `disc_single`, `deburr_dual`): the run goes headless,
and every `CAPTURE_EVERY` periods in contact a copy of the cell's `MjData` is kept. Each kept
state is then stepped one control period (`MujocoCell.physics_period`: the cell's own steps, the
arm geoms' gap on for the last) `REPEATS` times from a fresh copy, and MuJoCo's timers
(`MjData.timer`, seconds, per stage) are read before and after: µs per control period of each
stage, the median over the states. Beside the cell as it is, the same states on *copies* of its
model with one thing changed — nothing here changes the cell itself:

- `no gap`: the arm geoms' gap 0 in every step (the clearance scan would see no near pairs);
- `no arm collisions`: the arms' and the holder's geoms collide with nothing (contype and
  conaffinity 0; the tool tip still touches the part and the table);
- `no arm collisions, no gap`: both;

and the plain two-arm model of `bench_control.py` posed at the same states.

It also counts the contacts the last step lists (`ncon`) and how many of them are active (in
the constraint: `efc`), by kind of pair, and the geoms that can collide. The output is for
item 1 of issue 30 (the collision model's cost): what the contacts the task needs cost, and what
the rest costs.

Run: `.venv/bin/python benchmarks/profile_cell_step.py [PRESET ...]`.
"""

from __future__ import annotations

import copy
import os
import statistics
import sys
from collections import Counter

import mujoco
import numpy as np
from bench_control import (
    PlainPeriod,  # this folder's: the same plain model
    plain_two_arm_model,  # this folder: the same plain model
)

from server.cell.mujoco_cell import MujocoCell
from server.session.loop import Session
from server.session.setup import prepare
from server.session.warmup import compile_hot_path
from task_library.storage import load

PRESETS = ("ring_3d_dual", "disc_single", "deburr_dual")
CAPTURE_EVERY = 50
MAX_STATES = 60
REPEATS = 3
STAGES = ("step", "forward", "position", "velocity", "actuation", "constraint", "advance",
          "pos_kinematics", "pos_inertia", "pos_collision", "pos_make", "pos_project",
          "col_broadphase", "col_narrowphase")  # fmt: skip
T = {name: i for i, name in enumerate(mujoco.mjTIMERSTRING)}


def _kind(m: mujoco.MjModel, g: int) -> str:
    name = m.geom(g).name or f"geom{g}"
    if name.startswith("workpiece") or m.geom_bodyid[g] == m.body("workpiece").id:
        return "workpiece"
    if name == "tool_arm/tool_tip":
        return "tip"
    for prefix in ("tool_arm/", "part_arm/", "table/"):
        if name.startswith(prefix):
            return prefix[:-1]
    return name


def _variant(cell: MujocoCell, *, gap: bool, arms: bool) -> tuple[mujoco.MjModel, callable]:
    """A copy of the cell's model (and how to step a period on it) with the gap and/or the arm
    collisions taken away."""
    m = copy.copy(cell.model)
    n = cell._substeps
    if not arms:
        for g in range(m.ngeom):
            name = m.geom(g).name
            if name.startswith(("tool_arm/", "part_arm/")) and name != "tool_arm/tool_tip":
                m.geom_contype[g] = 0
                m.geom_conaffinity[g] = 0
    if not gap:
        m.geom_gap[:] = 0.0

        def period(d: mujoco.MjData) -> None:
            mujoco.mj_step(m, d, n)

        return m, period
    on = m.geom_gap.copy()

    def period_gap(d: mujoco.MjData) -> None:  # as the cell: the gap on for the last step only
        m.geom_gap[:] = 0.0
        mujoco.mj_step(m, d, n - 1)
        m.geom_gap[:] = on
        mujoco.mj_step(m, d, 1)

    return m, period_gap


def _profile_all(cases: dict[str, tuple]) -> dict[str, dict]:
    """Per case (model, period, its states): the median over states of µs per control period
    per stage, and the contacts the last step lists. The cases take turns state by state (a
    shared machine's load moves all alike)."""
    acc = {k: {s: [] for s in STAGES} for k in cases}
    ncon = {k: [] for k in cases}
    nactive = {k: [] for k in cases}
    pairs = {k: Counter() for k in cases}
    scratch = {k: mujoco.MjData(c[0]) for k, c in cases.items()}
    n_states = min(len(c[2]) for c in cases.values())
    for i in range(n_states):
        for k, (model, period, states) in cases.items():
            d, sums = scratch[k], dict.fromkeys(STAGES, 0.0)
            for _ in range(REPEATS):
                mujoco.mj_copyData(d, model, states[i])
                before = [d.timer[T[s]].duration for s in STAGES]
                period(d)
                for s, b in zip(STAGES, before, strict=True):
                    sums[s] += (d.timer[T[s]].duration - b) / REPEATS * 1e6
            for s in STAGES:
                acc[k][s].append(sums[s])
            ncon[k].append(d.ncon)
            active = 0
            for c in d.contact[: d.ncon]:
                a, b = sorted((_kind(model, c.geom[0]), _kind(model, c.geom[1])))
                on = c.efc_address >= 0
                active += on
                pairs[k][(a, b, "active" if on else "listed")] += 1
            nactive[k].append(active)
    out = {}
    for k in cases:
        r: dict = {s: statistics.median(v) for s, v in acc[k].items()}
        r["ncon"] = statistics.fmean(ncon[k])
        r["nactive"] = statistics.fmean(nactive[k])
        r["pairs"] = {p: v / n_states for p, v in pairs[k].most_common()}
        out[k] = r
    return out


def capture(name: str) -> tuple[MujocoCell, list[mujoco.MjData]]:
    session = Session(prepare(load(name)))
    cell = session.run.cell
    states: list[mujoco.MjData] = []
    periods = 0
    session.begin()
    while not session.state.done:
        session.step()
        periods += 1
        if periods % CAPTURE_EVERY == 0 and cell.truth().contact and len(states) < MAX_STATES:
            d = mujoco.MjData(cell.model)
            mujoco.mj_copyData(d, cell.model, cell.data)
            states.append(d)
    return cell, states


def main(argv: list[str]) -> None:
    names = argv or list(PRESETS)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; MuJoCo "
          f"{mujoco.__version__}")  # fmt: skip
    compile_hot_path()
    plain_model = plain_two_arm_model()
    for name in names:
        cell, states = capture(name)
        m = cell.model
        colliding = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
        kinds = Counter(_kind(m, g) for g in colliding)
        types = Counter(mujoco.mjtGeom(m.geom_type[g]).name[7:] for g in colliding)
        print(f"\n{name}: {len(states)} in-contact states, {REPEATS} periods each; "
              f"{cell._substeps} steps per period; {len(colliding)} geoms can collide "
              f"({dict(kinds)}; {dict(types)}); {m.nexclude} excluded body pairs")  # fmt: skip
        plain = PlainPeriod(cell, plain_model)
        plain_states = []
        for st in states:
            plain.pose(st)
            d = mujoco.MjData(plain_model)
            mujoco.mj_copyData(d, plain_model, plain.state)
            plain_states.append(d)
        n = cell._substeps
        cases = {
            "cell as it is": (m, cell.physics_period, states),
            "no gap": (*_variant(cell, gap=False, arms=True), states),
            "no arm collisions": (*_variant(cell, gap=True, arms=False), states),
            "no arm collisions, no gap": (*_variant(cell, gap=False, arms=False), states),
            "plain two-arm model": (
                plain_model,
                lambda d, n=n: mujoco.mj_step(plain_model, d, n),
                plain_states,
            ),
        }
        results = _profile_all(cases)
        cols = ("step", "position", "pos_kinematics", "pos_inertia", "pos_collision",
                "col_broadphase", "col_narrowphase", "pos_make", "pos_project", "velocity",
                "actuation", "constraint", "advance")  # fmt: skip
        print(f"{'µs per period':<26}" + "".join(f"{c.replace('pos_', '').replace('col_', '')[:9]:>10}" for c in cols) + f"{'ncon':>6}{'active':>7}")  # fmt: skip
        for label, r in results.items():
            print(f"{label:<26}" + "".join(f"{r[c]:>10.1f}" for c in cols)
                  + f"{r['ncon']:>6.1f}{r['nactive']:>7.1f}")  # fmt: skip
        print("contacts per state of the cell as it is (last step of the period):")
        for (a, b, how), k in results["cell as it is"]["pairs"].items():
            print(f"  {a:>10} ↔ {b:<10} {how:<7} {k:6.1f}")
    print(f"\nload average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main(sys.argv[1:])
