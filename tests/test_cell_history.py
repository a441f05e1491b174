"""MuJoCo's history buffers as the servo's per-step controls and the sensors' per-step samples
(`server/cell/history.py`), against the per-step Python loop they replace."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from server.cell.history import (
    buffer_addresses,
    fill_controls,
    gather_samples,
    restamp,
    schedule_controls,
)
from server.cell.mujoco_cell import CellConfig, MujocoCell, ServoOptions

N = 4  # physics steps per period
DT = 0.001


def _model(history: bool) -> mujoco.MjModel:
    """Two slide joints on position servos, sensed by position (1) and actuator force (1) and
    a 3-wide velocimeter; with `history`, the buffers the cell uses."""
    act = f'nsample="{N + 1}" delay="{(N - 0.5) * DT}"' if history else ""
    sen = f'nsample="{N}"' if history else ""
    return mujoco.MjModel.from_xml_string(f"""
<mujoco><option timestep="{DT}"/>
  <worldbody>
    <body name="a"><joint name="ja" type="slide" axis="1 0 0" damping="2"/>
      <geom size=".05" mass="1"/><site name="sa"/></body>
    <body name="b" pos="0 1 0"><joint name="jb" type="slide" axis="0 1 0" damping="2"/>
      <geom size=".05" mass="2"/></body>
  </worldbody>
  <actuator>
    <position name="pa" joint="ja" kp="400" kv="20" {act}/>
    <position name="pb" joint="jb" kp="300" kv="10" {act}/>
  </actuator>
  <sensor>
    <jointpos joint="ja" {sen}/>
    <actuatorfrc actuator="pb" {sen}/>
    <velocimeter site="sa" {sen}/>
  </sensor>
</mujoco>""")


def _buffers(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    act = buffer_addresses(m.actuator_historyadr, m.actuator_history, np.arange(m.nu), N + 1, "a")
    ids = np.arange(m.nsensor)
    sen = buffer_addresses(m.sensor_historyadr, m.sensor_history, ids, N, "s")
    return act, sen, m.sensor_dim.astype(np.int64), m.sensor_adr.astype(np.int64)


def _periods(seed: int, count: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-0.2, 0.2, (N, 2)) for _ in range(count)]


def _per_step_loop(periods: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
    """The reference: each step's control written to `ctrl`, each step's sensors copied."""
    m = _model(history=False)
    d = mujoco.MjData(m)
    sensor_rows = []
    for controls in periods:
        rows = np.empty((N, m.nsensordata))
        for k in range(N):
            d.ctrl[:] = controls[k]
            mujoco.mj_step(m, d)
            rows[k] = d.sensordata
        sensor_rows.append(rows)
    return np.concatenate([d.qpos, d.qvel]), sensor_rows


def test_scheduled_periods_step_and_sense_exactly_as_the_per_step_loop():
    periods = _periods(1, 12)
    state_ref, rows_ref = _per_step_loop(periods)
    m = _model(history=True)
    d = mujoco.MjData(m)
    act, sen, dims, cols = _buffers(m)
    for controls, expected in zip(periods, rows_ref, strict=True):
        schedule_controls(d.history, act, N + 1, controls, d.ctrl)
        for k in range(N):  # the buffer answers each step's time with that step's control
            out = np.empty(1)
            got = mujoco.mj_readCtrl(m, d, 1, d.time + k * DT, out, 0)
            assert (out if got is None else got)[0] == controls[k, 1]
        mujoco.mj_step(m, d, N)  # one MuJoCo loop for the period
        rows = np.full((N, m.nsensordata), np.nan)
        gather_samples(d.history, sen, dims, cols, N, rows)
        np.testing.assert_array_equal(rows, expected)
        np.testing.assert_array_equal(d.ctrl, controls[-1])  # what a copy of the data holds
    np.testing.assert_array_equal(np.concatenate([d.qpos, d.qvel]), state_ref)


def test_restamp_after_the_clock_is_reset_keeps_the_buffers_in_order():
    """The cell settles, then sets its clock back to 0: re-stamped buffers read and record as
    after `mj_resetData`; without it the first samples would land out of order."""
    m = _model(history=True)
    d = mujoco.MjData(m)
    act, sen, dims, cols = _buffers(m)
    hold = np.array([0.05, -0.03])
    d.ctrl[:] = hold
    fill_controls(d.history, act, N + 1, d.ctrl)
    mujoco.mj_step(m, d, 37)  # settling, at the held control
    d.time = 0.0
    restamp(d.history, act, N + 1, 0.0, DT)
    restamp(d.history, sen, N, 0.0, DT)
    fresh = mujoco.MjData(m)  # stamps as MuJoCo's reset leaves them
    for a in np.concatenate([act, sen]):
        nsample = N + 1 if a in act else N
        np.testing.assert_allclose(
            d.history[a + 2 : a + 2 + nsample], fresh.history[a + 2 : a + 2 + nsample]
        )
        assert d.history[a + 1] == fresh.history[a + 1]
    # and a scheduled period from here senses its own steps, in order
    controls = _periods(2, 1)[0]
    schedule_controls(d.history, act, N + 1, controls, d.ctrl)
    expected = np.empty((N, m.nsensordata))
    probe = mujoco.MjData(m)
    mujoco.mj_copyData(probe, m, d)
    for k in range(N):
        mujoco.mj_step(m, probe)
        expected[k] = probe.sensordata
    mujoco.mj_step(m, d, N)
    rows = np.empty((N, m.nsensordata))
    gather_samples(d.history, sen, dims, cols, N, rows)
    np.testing.assert_array_equal(rows, expected)


def test_fill_controls_holds_every_sample():
    m = _model(history=True)
    d = mujoco.MjData(m)
    act, *_ = _buffers(m)
    fill_controls(d.history, act, N + 1, np.array([0.3, -0.1]))
    for t in np.arange(-N, 1) * DT:
        out = np.empty(1)
        got = mujoco.mj_readCtrl(m, d, 0, t, out, 0)
        assert (out if got is None else got)[0] == 0.3


def test_buffer_addresses_name_what_lacks_its_buffer():
    m = _model(history=False)
    with pytest.raises(RuntimeError, match="the actuators need history buffers of 5 samples"):
        buffer_addresses(m.actuator_historyadr, m.actuator_history, np.arange(2), 5, "actuators")
    m = _model(history=True)
    with pytest.raises(RuntimeError, match="the sensors need history buffers of 3 samples"):
        buffer_addresses(m.sensor_historyadr, m.sensor_history, np.arange(3), 3, "sensors")


@pytest.mark.parametrize("period_s", [0.001, 0.004, 0.008])
def test_the_cell_schedules_each_step_of_its_servo(plate, period_s):
    """In the cell itself (1, 4 and 8 physics steps per period): when its period's physics
    starts, the actuators' buffers answer each step's time with that step's servo row, and the
    period's sensor rows are its steps'."""
    servo = ServoOptions(control_period_s=period_s, lag_s=0.004)
    cell = MujocoCell(CellConfig(plate, servo=servo))
    m, d, n = cell.model, cell.data, cell._substeps
    start = mujoco.MjData(m)
    physics = cell.physics_period

    def snapshot_then_step(data: mujoco.MjData) -> None:
        mujoco.mj_copyData(start, m, data)
        physics(data)

    cell.physics_period = snapshot_then_step
    cell.command(np.full(12, 0.2))
    cell.step()
    cell.command(np.full(12, -0.1))
    cell.step()  # the first command acts now (one period late), lagged and integrated
    rows = cell._ctrl_rows.copy()
    if n > 1:
        assert np.ptp(rows[:, 0]) > 0  # the lag and the integration change it at every step
    # the period replayed step by step from its start: the same controls, rows and end state
    a = m.sensor_adr[m.sensor("tool_arm/ft_force").id]
    sensor_rows = np.empty_like(cell._sensor_rows)
    out = np.empty(1)
    cell.physics_period = physics
    for k in range(n):
        for j in range(12):
            got = mujoco.mj_readCtrl(m, start, j, start.time, out, 0)
            assert (out if got is None else got)[0] == rows[k, j]
        m.geom_gap[:] = cell._gap_on if k == n - 1 else 0.0
        mujoco.mj_step(m, start)
        sensor_rows[k] = start.sensordata[a : a + sensor_rows.shape[1]]
    np.testing.assert_array_equal(sensor_rows, cell._sensor_rows)
    np.testing.assert_array_equal(start.qpos, d.qpos)
