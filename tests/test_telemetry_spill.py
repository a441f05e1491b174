"""Telemetry past its memory budget lives in memory-mapped temporary files, not in RAM, and
reads back exactly as in-memory telemetry does."""

from __future__ import annotations

import numpy as np

from server.session.telemetry import COLUMNS, ROW_BYTES, Telemetry


def _fill(tel: Telemetry, rows: int) -> None:
    for i in range(rows):
        tel.append({"time_s": i * 0.004, "q_rad": np.arange(12) + i, "tick_us": float(i % 7)})


def test_past_the_budget_columns_move_to_disk_and_read_back_the_same(tmp_path):
    budget_rows = 100
    spilled = Telemetry(capacity=16, memory_budget_bytes=budget_rows * ROW_BYTES)
    in_ram = Telemetry(capacity=16)
    _fill(spilled, 1000)
    _fill(in_ram, 1000)
    assert spilled.on_disk and not in_ram.on_disk
    assert all(isinstance(a, np.memmap) for a in spilled.cols.values())
    for key in COLUMNS:
        np.testing.assert_array_equal(spilled[key], in_ram[key])
    spilled.write_csv(tmp_path / "a.csv")
    in_ram.write_csv(tmp_path / "b.csv")
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


def test_within_the_budget_it_stays_in_ram():
    tel = Telemetry(capacity=16, memory_budget_bytes=10_000 * ROW_BYTES)
    _fill(tel, 500)
    assert not tel.on_disk and not any(isinstance(a, np.memmap) for a in tel.cols.values())
