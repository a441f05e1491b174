"""The live session's loop thread: a finished run is published at once, its files follow.

Real MuJoCo runs through `LiveSession` (no browser). `speed` is set high so the loop ticks as fast
as it can; no outcome here depends on how fast the machine is (the waits only guard against a
hang, and the results' writer is held back until the test has seen the loop publish meanwhile).
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import server.session.live as live_module
from server.session.live import LiveSession, Run, SetWeights
from task_library.storage import load

FAST = 50.0  # × real time: the loop is never held back by pacing


def _poll(live: LiveSession, until, timeout_s: float, what: str) -> list:
    """Snapshots seen every 5 ms until `until(snapshot)`; fails after `timeout_s`."""
    seen, t0 = [], time.perf_counter()
    while True:
        snap = live.snapshot()
        if not seen or snap.seq != seen[-1].seq:
            seen.append(snap)
        if until(snap):
            return seen
        assert time.perf_counter() - t0 < timeout_s, f"timed out waiting for {what}"
        time.sleep(0.005)


def test_a_run_that_stops_on_a_limit_is_done_at_once_while_its_results_are_written(
    tmp_path, monkeypatch
):
    """ring_3d_dual with the weights pushed to 0.2 : 1.8 mid-track runs into a joint limit; the
    snapshot must say `done` (and keep refreshing) while metrics and report are written, instead
    of saying `running` with the simulated time frozen until the files are on disk.

    The writer waits until this test has seen two snapshots saying `writing_results` (or 60 s):
    the writing lasts as long as the check needs on any machine, where a fast one could write
    the files (1-4 s here) between two of the loop's snapshots (30 Hz)."""
    release = threading.Event()
    write = live_module._write_results

    def held_back(*args):
        release.wait(60.0)  # not set: the loop published nothing new while writing (fails below)
        return write(*args)

    monkeypatch.setattr(live_module, "_write_results", held_back)
    writing_seqs: set[int] = set()

    def metrics_in(s) -> bool:
        if s.writing_results:
            writing_seqs.add(s.seq)
            if len(writing_seqs) >= 2:
                release.set()
        return s.metrics is not None

    live = LiveSession(load("ring_3d_dual"), out_root=tmp_path, speed=FAST)
    live.start()
    try:
        live.submit(Run())
        _poll(live, lambda s: s.move_name == "track", 120, "the track move")
        live.submit(SetWeights(0.2, 1.8))
        seen = _poll(live, metrics_in, 240, "the run's metrics")
    finally:
        release.set()
        live.close()
    done = [s for s in seen if s.state == "done"]
    assert done, "no snapshot said done"
    first_done = done[0]
    assert first_done.metrics is None and first_done.writing_results, (
        "the run was published as done only once its files were written"
    )
    writing = [s for s in seen if s.writing_results]
    assert len({s.seq for s in writing}) >= 2, "snapshots stopped while the results were written"
    assert all(s.state == "done" for s in writing)
    last = seen[-1]
    assert not last.writing_results and last.report_path and Path(last.report_path).is_file()
    assert last.metrics["outcome"] == last.outcome == first_done.outcome
    assert last.metrics["sim_time_s"] >= first_done.sim_time_s - 1e-9
    assert last.last_error is None


def test_a_live_runs_metrics_have_its_wall_time_and_real_time_factor(tmp_path):
    from task_library.overrides import apply_overrides

    preset = apply_overrides(load("disc_single"), ["moves.track.max_duration_s=1.0"])
    live = LiveSession(preset, out_root=tmp_path, speed=FAST)
    live.start()
    t0 = time.perf_counter()
    try:
        live.submit(Run())
        seen = _poll(live, lambda s: s.metrics is not None, 240, "the run's metrics")
    finally:
        live.close()
    elapsed = time.perf_counter() - t0
    m = seen[-1].metrics
    assert 0.0 < m["wall_time_s"] <= elapsed
    assert m["realtime_factor"] == m["sim_time_s"] / m["wall_time_s"]
    # paced at FAST × real time at most (what a machine faster than that shows); no lower
    # bound: how far below FAST a run stays is the machine's speed, not the session's doing
    assert 0.0 < m["realtime_factor"] <= FAST * 1.05
    on_disk = json.loads((Path(seen[-1].report_path).parent / "metrics.json").read_text())
    assert on_disk["wall_time_s"] == m["wall_time_s"]
    # the Arms panel's clearances are the run's: the snapshot's minimum is the metrics' figure
    for k, arm in enumerate(("tool_arm", "part_arm")):
        assert seen[-1].clearance_min_mm[k] == m["arms"][arm]["min_clearance_mm"]
    assert seen[-1].clearance_margin_mm == m["clearance"]["margin_mm"]


def test_the_arms_panel_says_at_least_at_the_gap_and_flags_close_arms():
    from web_panels.arms_panel import _mm

    assert _mm(50.0, 50.0) == "≥ 50 mm"
    assert _mm(12.34, 50.0) == "12.3 mm"
    assert "⚠" in _mm(3.0, 50.0) and "⚠" not in _mm(5.0, 50.0)
