"""Telemetry rows: the loop writes one flat row per tick; each value lands in its named column."""

from __future__ import annotations

import numpy as np
import pytest

from server.session.loop import Session
from server.session.setup import prepare
from server.session.telemetry import COLUMNS, WIDTH, Telemetry, write_tick_row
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
    """Every value of a row has its own position: written as 0, 1, 2, … each column reads back
    its own span of that count."""
    z = np.zeros
    args = [z(12), z(12), z(6), z(6), np.zeros(6, dtype=bool), z(6), z(6), z(3), z((3, 3)), z(3),
            z((4, 4)), 0.0, 0.0, z(3), *[0.0] * 15, z(3), z(6), 0.0, 0.0, 0.0]  # fmt: skip
    counter = iter(range(1000))  # number the array entries and scalars in the order written
    numbered = []
    for a in args:
        if isinstance(a, np.ndarray) and a.dtype != bool:
            b = np.array([float(next(counter)) for _ in range(a.size)]).reshape(a.shape)
            numbered.append(b)
        else:
            numbered.append(a)
    row = np.full(WIDTH + 1, -1.0)
    assert write_tick_row(row, -2.0, -3.0, *numbered) == WIDTH
    assert row[WIDTH] == -1.0  # nothing past the row
    assert row[:2].tolist() == [-2.0, -3.0]
    assert row[2:14].tolist() == list(range(12))  # q_rad first, then the command


def test_rows_grow_past_the_capacity_and_keep_their_values():
    tel = Telemetry(capacity=2)
    for i in range(5):
        tel.append_values([float(i)] * WIDTH)
    assert tel.n == 5 and tel["time_s"].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert tel["q_rad"].shape == (5, COLUMNS["q_rad"])
    with pytest.raises(ValueError):  # a row of the wrong width is refused
        tel.append_values([0.0] * (WIDTH - 1))
