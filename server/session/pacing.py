"""The one pacing rule for loops that run a simulated cell at a chosen speed × real time.

Simulated time may not run ahead of wall time × speed: `ahead_s` says by how much wall time the
loop is early (> 0: wait that long before the next period). A loop that has fallen far behind
(a slow machine, a debugger) does not try to catch up: beyond `max_catch_up_s` the reference
is moved to now. The reference restarts when simulated time goes back (a reset) or on `restart`
(after a pause).
"""

from __future__ import annotations

import time

# Behind wall time by less than this, a loop ticks back to back until it has caught up: on a
# shared 2-core machine with a browser rendering WebGL in software the loop thread is sometimes
# not scheduled for 0.1-0.3 s (seen: 297 ms; with a 0.25 s limit such a gap was lost for good,
# real-time factor 0.87). A longer lag (a really slow machine, a debugger) is dropped rather than
# replayed as a fast-forward.
MAX_CATCH_UP_S = 1.0
MAX_WAIT_S = 0.01  # longest single wait: commands and stop requests are seen at least this often


class Pacer:
    def __init__(self, speed: float = 1.0, *, max_catch_up_s: float = MAX_CATCH_UP_S) -> None:
        self.speed = speed
        self.max_catch_up_s = max_catch_up_s
        self._ref: tuple[float, float] | None = None  # (wall, sim) [s]

    def restart(self) -> None:
        self._ref = None

    def ahead_s(self, sim_time_s: float, now_s: float | None = None) -> float:
        """Wall seconds the loop is ahead of its schedule (≤ 0: late or on time, run now)."""
        now = time.perf_counter() if now_s is None else now_s
        if self._ref is None or sim_time_s < self._ref[1]:
            self._ref = (now, sim_time_s)
        wall0, sim0 = self._ref
        ahead = (sim_time_s - sim0) / self.speed - (now - wall0)
        if ahead < -self.max_catch_up_s:  # far behind: do not try to catch up
            self._ref = (now, sim_time_s)
        return ahead

    def wait(self, sim_time_s: float) -> bool:
        """Sleep (at most MAX_WAIT_S) if ahead; True when it slept (the period is not due)."""
        ahead = self.ahead_s(sim_time_s)
        if ahead > 0.0:
            time.sleep(min(ahead, MAX_WAIT_S))
            return True
        return False
