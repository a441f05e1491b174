"""The simulated cell: compiles and steps without warnings, servo and sensor behave."""

from __future__ import annotations

import numpy as np
import pytest

from scenes.arms import Pose
from scenes.cell_mjcf import CellOptions
from server.cell.mujoco_cell import CellConfig, MujocoCell, ServoOptions
from server.control.ik import solve_frame_ik
from server.control.kinematics import DualArmModel

DOWN = np.diag([1.0, -1.0, -1.0])  # tool z pointing down (world −z)


def _place_tool(cell: MujocoCell, kin: DualArmModel, p_world: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = DOWN
    T[:3, 3] = p_world
    res = solve_frame_ik(kin, "tool_arm/tool_point", T, kin.home())
    assert res.converged, res
    cell.reset(res.q)
    return res.q


@pytest.mark.parametrize("holder", ["table", "part_arm"])
def test_steps_without_warnings(plate, holder):
    cell = MujocoCell(CellConfig(plate, CellOptions(holder=holder)))
    rng = np.random.default_rng(0)
    for _ in range(250):  # 1 s with small random joint velocities
        cell.command(rng.normal(0.0, 0.05, 12))
        cell.step()
    assert cell.warnings() == {}
    assert np.all(np.isfinite(cell.read().q_rad))


def test_servo_tracks_velocity_commands(plate):
    cell = MujocoCell(CellConfig(plate, servo=ServoOptions(delay_samples=1, lag_s=0.004)))
    q0 = cell.read().q_rad
    qd = np.full(12, 0.05)
    for _ in range(250):
        cell.command(qd)
        cell.step()
    r = cell.read()
    # 1 s at 0.05 rad/s, minus about one sample of delay and the lag
    moved = r.q_rad - q0
    assert np.allclose(moved, 0.05 * (1.0 - 0.004 - 0.004), atol=2e-3)
    assert np.allclose(r.qd_rad_s, qd, atol=2e-3)


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_a_command_acts_after_the_servo_delay_and_a_brake_drops_those_in_flight(plate, delay):
    cell = MujocoCell(CellConfig(plate, servo=ServoOptions(delay_samples=delay)))
    sent = [np.full(12, 0.01 * (k + 1)) for k in range(8)]
    for k, qd in enumerate(sent):
        cell.command(qd)
        cell.step()
        acting = cell._servo_state[0]  # the period's velocity target
        expected = sent[k - delay] if k >= delay else np.zeros(12)
        np.testing.assert_array_equal(acting, expected)
    cell.brake()
    for _ in range(delay):  # what was in flight is dropped: the servo holds
        cell.command(np.full(12, 0.5))
        cell.step()
        np.testing.assert_array_equal(cell._servo_state[0], 0.0)


def test_velocity_limits_are_enforced(plate):
    cell = MujocoCell(CellConfig(plate))
    for _ in range(50):
        cell.command(np.full(12, 100.0))
        cell.step()
    vmax = np.deg2rad([120, 115, 120, 190, 180, 260, 100, 100, 100, 160, 150, 220])
    assert np.all(np.abs(cell.read().qd_rad_s) <= vmax * 1.02)


def test_sensor_reads_spring_force_when_pressed_2mm(plate):
    """Stylus pressed 2 mm into a flat face at 5 N/mm: bias-removed sensor = spring force ± 5 %."""
    k = 5000.0
    cell = MujocoCell(CellConfig(plate, CellOptions(compliance_n_m=k)))
    kin = DualArmModel(tool=cell.config.cell.tool_spec)
    top = kin.forward(kin.home(), "workpiece")[:3, 3] + np.array([0.0, 0.0, 0.04])
    r_tip = cell.config.cell.tool_spec.tip_radius_m
    q_free = _place_tool(cell, kin, top + [0.0, 0.0, r_tip + 0.01])  # 10 mm above: no contact
    for _ in range(50):
        cell.command(np.zeros(12))
        cell.step()
    bias = cell.read().wrench_sensor.copy()  # tool weight on the sensor
    rest = cell.truth()
    # the tool sags on its springs under its own weight: aim the *sagging* tip 2 mm deep
    sag_world_m = rest.tool_point_world_m - kin.forward(q_free, "tool_arm/tool_point")[:3, 3]
    _place_tool(cell, kin, top + [0.0, 0.0, r_tip - 0.002] - sag_world_m)
    for _ in range(100):
        cell.command(np.zeros(12))
        cell.step()
    pressed = cell.truth()
    assert pressed.contact
    f = cell.read().wrench_sensor[:3] - bias[:3]  # the contact force, bias removed
    spring = k * abs(pressed.compliance_deflection_m[2] - rest.compliance_deflection_m[2])
    assert abs(np.linalg.norm(f) - spring) <= 0.05 * spring
    assert abs(np.linalg.norm(f) - k * 0.002) <= 0.05 * k * 0.002


def test_sensor_noise_has_the_requested_rms(plate):
    cell = MujocoCell(CellConfig(plate, servo=ServoOptions(sensor_noise_n=0.5, seed=3)))
    samples = []
    for _ in range(400):
        cell.command(np.zeros(12))
        cell.step()
        samples.append(cell.read().wrench_sensor[:3])
    std = np.std(np.array(samples), axis=0)
    assert np.allclose(std, 0.5, rtol=0.15)


def test_bad_commands_are_refused(plate):
    cell = MujocoCell(CellConfig(plate))
    with pytest.raises(ValueError, match="12 finite"):
        cell.command(np.full(12, np.nan))
    with pytest.raises(ValueError, match="12 finite"):
        cell.command(np.zeros(6))
    # a refused command loses nothing: those in flight act as sent (the servo's delay is 1)
    a, b, c = (np.full(12, v) for v in (0.01, 0.02, 0.03))
    cell.command(a)
    cell.step()
    cell.command(b)
    bad = b.copy()
    bad[5] = np.inf
    with pytest.raises(ValueError, match="12 finite"):
        cell.command(bad)
    cell.step()
    np.testing.assert_array_equal(cell._servo_state[0], a)
    cell.command(c)
    cell.step()
    np.testing.assert_array_equal(cell._servo_state[0], b)


def test_workpiece_on_part_arm_moves_with_it(plate):
    cell = MujocoCell(CellConfig(plate, CellOptions(holder="part_arm", workpiece_in_holder=Pose())))
    p0 = cell.truth().T_world_workpiece[:3, 3].copy()
    for _ in range(100):
        cell.command(np.r_[np.zeros(6), 0.2, np.zeros(5)])
        cell.step()
    assert np.linalg.norm(cell.truth().T_world_workpiece[:3, 3] - p0) > 0.05


def test_a_reading_owns_its_arrays_and_reading_again_changes_nothing(plate):
    cell = MujocoCell(CellConfig(plate))
    cell.step()
    a, b = cell.read(), cell.read()
    for x, y in zip(a[1:], b[1:], strict=True):
        np.testing.assert_array_equal(x, y)
    a.q_rad[:] = 0.0  # a caller's edit stays in its own reading
    assert cell.read().q_rad.tolist() == b.q_rad.tolist() != a.q_rad.tolist()


def test_a_cycle_is_a_command_and_a_step_and_a_refused_one_loses_nothing(plate):
    """`cycle` (the loop's call: the command pushed by the servo's compiled period) runs the
    very periods `command` + `step` run, for the loop's own command arrays and for any other
    (a list, a read-only array: converted like `command`); a refused command raises and runs no
    period, the commands in flight kept."""
    cells = [MujocoCell(CellConfig(plate)) for _ in range(2)]
    rng = np.random.default_rng(3)
    frozen = np.full(12, 0.01)
    frozen.flags.writeable = False
    commands = [rng.uniform(-0.2, 0.2, 12) for _ in range(5)] + [frozen, [0.02] * 12]
    for qd in commands:
        cells[0].command(qd)
        cells[0].step()
        cells[1].cycle(qd)
        a, b = cells[0].read(), cells[1].latest()
        assert a.time_s == b.time_s
        for x, y in zip(a[1:], b[1:], strict=True):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(cells[0].data.qpos, cells[1].data.qpos)
    cell = cells[1]
    time_s, state = cell.latest().time_s, cell._servo_state.copy()
    bad = np.zeros(12)
    bad[3] = np.nan
    for qd in (bad, np.zeros(6)):
        with pytest.raises(ValueError, match="12 finite"):
            cell.cycle(qd)
    assert cell.latest().time_s == time_s  # no period ran
    np.testing.assert_array_equal(cell._servo_state, state)
    cells[0].command(np.zeros(12))
    cells[0].step()
    cell.cycle(np.zeros(12))
    np.testing.assert_array_equal(cells[0].data.qpos, cell.data.qpos)


def test_the_latest_reading_is_the_periods_own_and_never_written_again(plate):
    cell = MujocoCell(CellConfig(plate))
    cell.cycle(np.full(12, 0.05))
    first = cell.latest()
    q = first.q_rad.copy()
    assert cell.latest() is first  # handed out as it is, no copy
    np.testing.assert_array_equal(cell.read().q_rad, q)
    for _ in range(3):
        cell.cycle(np.full(12, 0.05))
    np.testing.assert_array_equal(first.q_rad, q)  # later periods have buffers of their own
    assert not np.array_equal(cell.latest().q_rad, q)


def test_the_clearance_monitor_reports_what_the_compiled_period_measured(plate):
    """The monitor's minimum and current clearances (the live panel's, the metrics') are the ones
    the cell's compiled period writes, across resets: after a reset, too, they follow the truth."""
    cell = MujocoCell(CellConfig(plate))
    kin = DualArmModel(tool=cell.config.cell.tool_spec)
    top = kin.forward(kin.home(), "workpiece")[:3, 3] + np.array([0.0, 0.0, 0.04])
    r_tip = cell.config.cell.tool_spec.tip_radius_m
    for gap_m in (0.020, 0.004):  # the tool tip 20 mm, then 4 mm above the plate
        q = _place_tool(cell, kin, top + [0.0, 0.0, r_tip + gap_m])
        at_reset = cell.clearance.now_m.copy()
        lift = np.zeros(12)
        lift[1] = -0.05  # the tool arm's shoulder: the tool rises, its clearances change
        for _ in range(30):
            cell.cycle(lift)
        now = cell.clearance.now_m
        assert not np.array_equal(now, at_reset)
        np.testing.assert_array_equal(now, cell.truth().clearance_m)
        assert (cell.clearance.min_m <= now).all()
        assert now.min() < cell.clearance.margin_m  # the tip near the plate: measured
        cell.reset(q)  # the minima start again: one scan, at the reset pose
        np.testing.assert_array_equal(cell.clearance.min_m, cell.clearance.now_m)
        np.testing.assert_array_equal(cell.clearance.now_m, cell.truth().clearance_m)
