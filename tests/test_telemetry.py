"""Telemetry rows: the loop writes one flat row per tick; each value lands in its named column."""

from __future__ import annotations

import numpy as np
import pytest

from server.cell import truth as tr
from server.cell.truth import Truth
from server.control import control_pass as cp
from server.session.loop import Session
from server.session.setup import prepare
from server.session.telemetry import COLUMNS, SPANS, WIDTH, Telemetry, write_tick_row
from task_library.storage import load


def test_a_row_lands_in_its_named_columns():
    session = Session(prepare(load("disc_single")))
    session.begin()
    ctl = session.run.controller
    reports, readings = [], []
    tick = ctl.tick

    def spy(q, qd, w):
        readings.append((q.copy(), w.copy()))
        reports.append(tick(q, qd, w))
        return reports[-1]

    ctl.tick = spy
    for _ in range(3):
        session.step()
    tel, rep = session.telemetry, reports[-1]
    assert tel.n == 3
    np.testing.assert_array_equal(tel["q_rad"][-1], readings[-1][0])
    np.testing.assert_array_equal(tel["qd_cmd_rad_s"][-1], rep.qd_cmd)
    np.testing.assert_array_equal(tel["wrench_task"][-1], rep.wrench_task)
    np.testing.assert_array_equal(tel["twist_cmd_task"][-1], rep.twist_cmd_task)
    np.testing.assert_array_equal(tel["twist_meas_task"][-1], rep.twist_meas_task)
    np.testing.assert_array_equal(tel["task_origin_world_m"][-1], rep.p_world_task)
    np.testing.assert_array_equal(tel["task_R_world"][-1], rep.R_world_task.ravel())
    np.testing.assert_array_equal(tel["setpoint"][-1], session.run.moves[0].setpoint)
    np.testing.assert_array_equal(tel["force_mask"][-1], session.run.moves[0].force_mask)
    c = rep.conditions
    assert tel["manipulability"][-1].tolist() == [
        c.tool_arm.manipulability,
        c.part_arm.manipulability,
    ]
    assert tel["shoulder_m"][-1].tolist() == [c.tool_arm.shoulder_m, c.part_arm.shoulder_m]
    assert tel["arm_twist_along_relative"][-1].tolist() == list(rep.motion_share)
    assert tel["speed_override"][-1] == rep.speed_override
    assert tel["time_s"].tolist() == pytest.approx([0.0, 0.004, 0.008])
    assert tel["tick_us"][-1] > 0.0
    T = session.run.cell.truth().T_world_workpiece  # the workpiece is clamped: it never moves
    assert tel["T_world_workpiece_true"][-1].tolist() == pytest.approx(
        T[:3, :3].ravel().tolist() + T[:3, 3].tolist(), abs=1e-12
    )


def test_the_row_writer_fills_exactly_one_row_in_column_order():
    """Every value of a row has its own position: with every input numbered apart (the tick's
    report values 1000 + their index, the truth's 2000 + theirs), each column reads back its own
    inputs."""
    q, qd, setpoint = np.arange(1.0, 13.0), np.arange(13.0, 25.0), np.arange(25.0, 31.0)
    tick = 1000.0 + np.arange(cp.OUT_WIDTH)
    truth = Truth(2000.0 + np.arange(tr.CLEARANCE + 6))
    mask = np.array([True, False, True, False, False, True])
    row = np.full(WIDTH + 1, -1.0)
    assert write_tick_row(row, -2.0, -3.0, q, qd, tick, setpoint, mask, truth.values, 99.0) == WIDTH
    T_wp = truth.T_world_workpiece
    assert row[WIDTH] == -1.0  # nothing past the row
    col = {k: row[a:b].tolist() for k, (a, b) in SPANS.items()}
    c = cp.CONDITIONS  # ArmCondition order: wrist, elbow, shoulder, manipulability, margin
    expected = {
        "time_s": [-2.0], "move_index": [-3.0], "q_rad": q.tolist(), "qd_cmd_rad_s": qd.tolist(),
        "wrench_task": tick[cp.OUT_WRENCH].tolist(), "setpoint": setpoint.tolist(),
        "force_mask": mask.astype(float).tolist(),
        "twist_cmd_task": tick[cp.OUT_TWIST_CMD].tolist(),
        "twist_meas_task": tick[cp.OUT_TWIST_MEAS].tolist(),
        "task_origin_world_m": tick[cp.OUT_P].tolist(), "task_R_world": tick[cp.OUT_R].tolist(),
        "tool_point_true_world_m": truth.tool_point_world_m.tolist(),
        "T_world_workpiece_true": T_wp[:3, :3].ravel().tolist() + T_wp[:3, 3].tolist(),
        "contact_true": [truth.values[tr.CONTACT]],
        "contact_force_true_n": [truth.contact_force_n],
        "contact_force_true_world_n": truth.contact_force_world_n.tolist(),
        "manipulability": [tick[c + 3], tick[c + 8]], "min_joint_margin": [tick[c + 4], tick[c + 9]],
        "wrist": [tick[c], tick[c + 5]], "elbow": [tick[c + 1], tick[c + 6]],
        "shoulder_m": [tick[c + 2], tick[c + 7]], "damping": [tick[cp.DAMPING]],
        "task_residual": [tick[cp.TASK_RESIDUAL]],
        "arm_twist_along_relative": [tick[cp.SHARE_TOOL], tick[cp.SHARE_PART]],
        "tracking_angle_error_rad": [tick[cp.ANGLE_ERROR]],
        "cutting_force_true_world_n": truth.cutting_force_world_n.tolist(),
        "clearance_true_m": truth.clearance_m.tolist(),
        "speed_override": [tick[cp.SPEED_OVERRIDE]], "feed_force_n": [tick[cp.FEED_FORCE]],
        "tick_us": [99.0],
    }  # fmt: skip
    assert set(expected) == set(COLUMNS)
    for name, values in expected.items():
        assert col[name] == values, name


def test_rows_grow_past_the_capacity_and_keep_their_values():
    tel = Telemetry(capacity=2)
    for i in range(5):
        tel.append_values([float(i)] * WIDTH)
    assert tel.n == 5 and tel["time_s"].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert tel["q_rad"].shape == (5, COLUMNS["q_rad"])
    with pytest.raises(ValueError):  # a row of the wrong width is refused
        tel.append_values([0.0] * (WIDTH - 1))
