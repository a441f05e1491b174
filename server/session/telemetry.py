"""Telemetry: one row per control tick, stored column-wise in preallocated numpy arrays.

Columns and their widths are declared once in `COLUMNS`; the CSV header expands vector columns
as `name_0, name_1, …`. Units: SI (m, rad, N, N·m, s), times in s, tick cost in µs.
"""

from __future__ import annotations

import csv
import tempfile
from pathlib import Path

import numba
import numpy as np

from server.cell import truth as tr
from server.control import control_pass as cp

COLUMNS: dict[str, int] = {
    "time_s": 1,
    "move_index": 1,
    "q_rad": 12,
    "qd_cmd_rad_s": 12,
    "wrench_task": 6,  # measured contact wrench, tool on workpiece, task frame [N, N·m]
    "setpoint": 6,  # per direction: m/s | rad/s | N | N·m
    "force_mask": 6,
    "twist_cmd_task": 6,
    "twist_meas_task": 6,
    "task_origin_world_m": 3,
    "task_R_world": 9,
    "tool_point_true_world_m": 3,  # simulation truth (compliance deflection included)
    "T_world_workpiece_true": 12,  # rotation (9, row-major) + position (3)
    "contact_true": 1,
    "contact_force_true_n": 1,  # magnitude
    "contact_force_true_world_n": 3,
    "manipulability": 2,  # tool_arm, part_arm
    "min_joint_margin": 2,
    "wrist": 2,
    "elbow": 2,
    "shoulder_m": 2,
    "damping": 1,
    "task_residual": 1,
    "arm_twist_along_relative": 2,  # each arm's twist · the relative twist [m²/s²] (motion share)
    "tracking_angle_error_rad": 1,
    "cutting_force_true_world_n": 3,  # the process's cutting force on the tool (deburring)
    # simulation truth: clearance per pair kind (server/cell/clearance.py KIND_NAMES), ≤ margin
    "clearance_true_m": tr.N_CLEARANCE_KINDS,
    "speed_override": 1,  # the controller's slow-down on contours tighter than its turn rate
    "feed_force_n": 1,  # the controller's filtered force resisting the feed (0: no adaptation)
    "tick_us": 1,
}


ROW_BYTES = 8 * sum(COLUMNS.values())  # one row of float64
# Telemetry kept in RAM up to this; past it the columns live in memory-mapped temporary files
# (already unlinked, so nothing is left behind) and the kernel pages them out as it needs. 64 MiB
# is ~4.3 min of ticks at 4 ms; the schema caps a run at 300 000 rows (~300 MiB on disk).
MEMORY_BUDGET_BYTES = 64 * 2**20


WIDTH = sum(COLUMNS.values())
# [start, stop) of each column in a row
SPANS: dict[str, tuple[int, int]] = {}
_start = 0
for _k, _w in COLUMNS.items():
    SPANS[_k] = (_start, _start + _w)
    _start += _w


@numba.njit(cache=True)
def _put(row, i, a):
    for x in a.flat:
        row[i] = x
        i += 1
    return i


@numba.njit(cache=True)
def write_tick_row(row, time_s, move_index, q, qd_cmd, tick, setpoint, force_mask, truth, tick_us):
    """One control period's row, in `COLUMNS` order, in one compiled pass (a list of the same
    130 floats costs ~10× more in the loop); returns the number of values written (`WIDTH`).
    tick: the tick's report values (`TickReport.values`, laid out by `control_pass`); truth:
    the period's truth values (`Truth.values`, laid out by `truth`)."""
    row[0], row[1] = time_s, move_index
    i = _put(row, 2, q)
    i = _put(row, i, qd_cmd)
    i = _put(row, i, tick[cp.WRENCH : cp.WRENCH + 6])
    i = _put(row, i, setpoint)
    for b in force_mask:
        row[i] = 1.0 if b else 0.0
        i += 1
    i = _put(row, i, tick[cp.TWIST_CMD : cp.TWIST_CMD + 6])
    i = _put(row, i, tick[cp.TWIST_MEAS : cp.TWIST_MEAS + 6])
    i = _put(row, i, tick[cp.P_TASK : cp.P_TASK + 3])
    i = _put(row, i, tick[cp.R_TASK : cp.R_TASK + 9])
    i = _put(row, i, truth[tr.TOOL_POINT : tr.TOOL_POINT + 3])
    for r in range(3):  # the workpiece's rotation, row-major, then its position
        for c in range(3):
            row[i] = truth[tr.T_WORKPIECE + 4 * r + c]
            i += 1
    for r in range(3):
        row[i] = truth[tr.T_WORKPIECE + 4 * r + 3]
        i += 1
    row[i], row[i + 1] = truth[tr.CONTACT], truth[tr.FORCE_N]
    i = _put(row, i + 2, truth[tr.FORCE_WORLD : tr.DEFLECTION])
    # the arms' figures, per figure (tool arm, part arm): manipulability, joint margin, wrist,
    # elbow, shoulder (`ArmCondition`'s order: wrist, elbow, shoulder, manipulability, margin)
    for field in (3, 4, 0, 1, 2):
        row[i], row[i + 1] = tick[cp.CONDITIONS + field], tick[cp.CONDITIONS + 5 + field]
        i += 2
    for k in (cp.DAMPING, cp.TASK_RESIDUAL, cp.SHARE_TOOL, cp.SHARE_PART, cp.ANGLE_ERROR):
        row[i] = tick[k]
        i += 1
    i = _put(row, i, truth[tr.CUTTING : tr.CLEARANCE])
    i = _put(row, i, truth[tr.CLEARANCE :])
    row[i], row[i + 1], row[i + 2] = tick[cp.SPEED_OVERRIDE], tick[cp.FEED_FORCE], tick_us
    return i + 3


def _rows(rows: int, on_disk: bool) -> np.ndarray:
    if not on_disk:
        return np.zeros((rows, WIDTH))
    return np.memmap(tempfile.TemporaryFile(), dtype=np.float64, mode="w+", shape=(rows, WIDTH))


class Telemetry:
    """Rows in one preallocated (capacity, WIDTH) array; `cols[name]` is a (capacity, width)
    view of it. The loop writes each tick's row in place (`next_row` and `write_tick_row`); a
    flat list of WIDTH values goes in with one assignment (`append_values`)."""

    def __init__(self, capacity: int = 4096, *, memory_budget_bytes: int = MEMORY_BUDGET_BYTES):
        self.n = 0
        self._cap = capacity
        self._budget = memory_budget_bytes
        self.on_disk = capacity * ROW_BYTES > memory_budget_bytes
        self._data = _rows(capacity, self.on_disk)
        self._views()

    def _views(self) -> None:
        self.cols = {k: self._data[:, a:b] for k, (a, b) in SPANS.items()}

    def _grow(self) -> None:
        self._cap *= 2
        self.on_disk = self.on_disk or self._cap * ROW_BYTES > self._budget
        data = _rows(self._cap, self.on_disk)
        data[: self.n] = self._data[: self.n]
        self._data = data
        self._views()

    def append_values(self, values: list[float]) -> None:
        """One row: WIDTH floats in `COLUMNS` order."""
        if self.n == self._cap:
            self._grow()
        self._data[self.n] = values
        self.n += 1

    def next_row(self) -> np.ndarray:
        """(WIDTH,) the next row, to be written in place (it counts as appended)."""
        if self.n == self._cap:
            self._grow()
        self.n += 1
        return self._data[self.n - 1]

    def append(self, row: dict[str, object]) -> None:
        """One row by column name (columns left out are 0)."""
        if self.n == self._cap:
            self._grow()
        i = self.n
        for k, v in row.items():
            self.cols[k][i] = v
        self.n += 1

    def __getitem__(self, key: str) -> np.ndarray:
        a = self.cols[key][: self.n]
        return a[:, 0] if a.shape[1] == 1 else a

    def write_csv(self, path: Path) -> None:
        header = []
        for k, w in COLUMNS.items():
            header += [k] if w == 1 else [f"{k}_{i}" for i in range(w)]
        data = self._data[: self.n]
        # each row formatted in one `%` operation: the same text as csv.writer of
        # f"{x:.6g}" per value (and its \r\n line ends), in less than half the time
        row = ",".join(["%.6g"] * data.shape[1]) + "\r\n"
        with open(path, "w", newline="") as f:
            csv.writer(f).writerow(header)
            for s in range(0, len(data), 4096):
                f.write("".join([row % tuple(r) for r in data[s : s + 4096].tolist()]))


def tool_points_in_workpiece(tel: Telemetry, mask: np.ndarray) -> np.ndarray:
    """(n, 3) true tool point in the true workpiece frame at the ticks in mask: Rᵀ (p − o)."""
    T = tel["T_world_workpiece_true"][mask]
    p = tel["tool_point_true_world_m"][mask]
    return np.einsum("nji,nj->ni", T[:, :9].reshape(-1, 3, 3), p - T[:, 9:])
