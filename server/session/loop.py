"""The one control loop: plant ↔ controller, move sequencing, stop handling, telemetry.

`Session.step()` is one control period. Headless runs call it as fast as they can
(`run_headless`); the live workbench calls the same `step()` from its own thread, paced to real
time (`server/session/live.py`). The loop is the single writer of the controller and the cell.

A move ends when its stop condition holds (outcome `completed`, next move) or when the safety
monitor or the time limit ends it; the run then stops in a controlled way: zero joint velocity
commanded for `STOP_SETTLE_S` so that the servo comes to rest, recorded in telemetry.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from server.cell.robot_cell import CellLinkLost
from server.cell.truth import WIDTH as TRUTH_WIDTH
from server.session.setup import PreparedRun
from server.session.telemetry import Telemetry, write_tick_row

STOP_SETTLE_S = 0.1
# a move that begins with less than this estimated contact force begins with a tare (the
# sensor's offset drifts); ramped so that the force loop sees no step
RETARE_FREE_BELOW_N = 1.0
RETARE_RAMP_S = 0.2
# the command while the arms settle after a stop (writable, like every tick's own command: a
# read-only array is another type to the compiled telemetry writer, compiled anew at a run's end)
_ZERO12 = np.zeros(12)
# a cell without ground truth (a robot) records NaN where a simulator records its truth: the
# metrics then judge the run from what was measured, and say so
_NO_TRUTH = np.full(TRUTH_WIDTH, np.nan)


@dataclass
class MoveRecord:
    name: str
    outcome: str
    reason: str
    start_s: float
    end_s: float

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


@dataclass
class RunState:
    outcome: str | None = None
    reason: str = ""
    move_index: int = 0
    moves: list[MoveRecord] = field(default_factory=list)
    done: bool = False


class Session:
    def __init__(self, run: PreparedRun) -> None:
        self.run = run
        self.telemetry = Telemetry()
        self.state = RunState()
        self.total_max_s = sum(m.spec.max_duration_s for m in run.moves)
        self._move_start_s = 0.0
        self._settle_left = 0
        self.wall_time_s = 0.0
        self.started = False
        self.has_truth = run.cell.truth() is not None

    # --- lifecycle -------------------------------------------------------------------------
    def begin(self) -> None:
        r = self.run
        self.started = True
        if not r.reachable:
            self._finish("unreachable", r.unreachable_reason)
            return
        r.cell.reset(r.q_start)
        reading = r.cell.read()
        r.controller.tare(reading.wrench_sensor, reading.q_rad)
        self._start_first_move()

    def begin_here(self) -> None:
        """Run the moves from where the cell stands, the controller tared by the caller: a
        routine on a cell of its own (the base calibration's touches) drives its moves through
        this loop, between moves of its own."""
        self.started = True
        self._start_first_move()

    def _start_first_move(self) -> None:
        reading = self.run.cell.read()
        self.run.controller.start_move(self.run.moves[0], reading.q_rad)
        self._move_start_s = reading.time_s

    def abort(self, reason: str) -> None:
        """End the current move now with outcome `aborted`, then stop in a controlled way."""
        if self.state.done or self._settle_left > 0 or not self.started:
            return
        move = self.run.moves[self.state.move_index]
        now = self.run.cell.read().time_s
        self.state.moves.append(MoveRecord(move.name, "aborted", reason, self._move_start_s, now))
        self.state.outcome = "aborted"
        self.state.reason = reason
        self._settle_left = max(1, round(STOP_SETTLE_S / self.run.cell.control_period_s))

    def _finish(self, outcome: str, reason: str) -> None:
        self.state.outcome = outcome
        self.state.reason = reason
        self.state.done = True

    @property
    def progress(self) -> float:
        """0–1, by moves done and time in the current move against its limit."""
        if self.state.done:
            return 1.0
        n = len(self.run.moves)
        i = self.state.move_index
        t = self.run.cell.read().time_s - self._move_start_s
        frac = min(1.0, t / self.run.moves[i].spec.max_duration_s)
        return (i + frac) / n

    # --- one control period ----------------------------------------------------------------
    def step(self) -> None:
        if self.state.done:
            return
        r = self.run
        ctl = r.controller
        reading = r.cell.latest()  # (read only: not a copy)
        t0 = time.perf_counter()
        if self._settle_left > 0:
            report = None
        else:
            report = ctl.tick(reading.q_rad, reading.qd_rad_s, reading.wrench_sensor)
        tick_us = (time.perf_counter() - t0) * 1e6
        qd_cmd = _ZERO12 if report is None else report.qd_cmd
        self._record(reading, qd_cmd, report, tick_us)
        try:
            r.cell.cycle(qd_cmd)  # the command sent, the period run
        except CellLinkLost as e:
            self._link_lost(str(e))
            return
        hit = r.cell.collision()
        if hit is not None and self._settle_left == 0:
            # the cell's collision detection stopped the arms; the run ends like any stop
            move = r.moves[self.state.move_index]
            now = r.cell.read().time_s
            reason = f"{hit.body_a} ({hit.geom_a}) touched {hit.body_b} ({hit.geom_b})"
            self.state.moves.append(
                MoveRecord(move.name, "collision", reason, self._move_start_s, now)
            )
            self.state.outcome = "collision"
            self.state.reason = reason
            self._settle_left = max(1, round(STOP_SETTLE_S / r.cell.control_period_s))
            return
        if self._settle_left > 0:
            self._settle_left -= 1
            if self._settle_left == 0:
                self.state.done = True
            return
        if report is None or report.outcome is None:
            return
        move = r.moves[self.state.move_index]
        now = r.cell.read().time_s
        self.state.moves.append(
            MoveRecord(move.name, report.outcome, report.reason, self._move_start_s, now)
        )
        if report.outcome == "completed" and self.state.move_index + 1 < len(r.moves):
            self.state.move_index += 1
            self._move_start_s = now
            reading = r.cell.read()
            ctl.retare_if_free(
                reading.wrench_sensor,
                reading.q_rad,
                free_below_n=RETARE_FREE_BELOW_N,
                ramp_s=RETARE_RAMP_S,
            )
            ctl.start_move(r.moves[self.state.move_index], reading.q_rad)
            return
        self.state.outcome = report.outcome
        self.state.reason = report.reason
        self._settle_left = max(1, round(STOP_SETTLE_S / r.cell.control_period_s))

    def _link_lost(self, reason: str) -> None:
        """The cell's link broke: no period can be settled over it; zeros are sent (the cell's
        `stop`) and the run ends now with outcome `link_lost`."""
        if self.state.outcome is None or self._settle_left == 0:
            move = self.run.moves[self.state.move_index]
            now = float(self.telemetry["time_s"][-1]) if self.telemetry.n else self._move_start_s
            self.state.moves.append(
                MoveRecord(move.name, "link_lost", reason, self._move_start_s, now)
            )
            self.state.outcome, self.state.reason = "link_lost", reason
        self._settle_left = 0
        self.state.done = True
        self.run.cell.stop()

    def _record(self, reading, qd_cmd, report, tick_us: float) -> None:
        """One telemetry row: the tick's report (while settling: the last one, command zero)."""
        if report is None:
            report = self.run.controller.last_report or self.run.controller.idle_report()
        move = self.run.moves[self.state.move_index]
        write_tick_row(
            self.telemetry.next_row(), reading.time_s, float(self.state.move_index),
            reading.q_rad, qd_cmd, report.values, move.setpoint, move.force_mask,
            truth.values if (truth := self.run.cell.truth()) is not None else _NO_TRUTH, tick_us,
        )  # fmt: skip

    # --- headless --------------------------------------------------------------------------
    def run_headless(self, progress: Callable[[float], None] | None = None) -> RunState:
        t0 = time.perf_counter()
        try:
            if not self.started:
                self.begin()
            k = 0
            while not self.state.done:
                self.step()
                k += 1
                if progress is not None and k % 250 == 0:
                    progress(self.progress)
        except CellLinkLost as e:  # a reading lost outside a period (the start, a re-tare)
            self._link_lost(str(e))
        finally:
            self.run.cell.stop()  # every end of a run, errors included, leaves zeros commanded
        self.wall_time_s += time.perf_counter() - t0
        if progress is not None:
            progress(1.0)
        return self.state
