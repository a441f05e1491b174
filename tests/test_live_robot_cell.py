"""The live session on a robot's cell: nothing moves until the operator asks, Run waits for the
robot to stand at the task's start, Move to start brings it there at a safe speed, and the run
is judged on what was measured.

The robot is the simulated plant behind only `RobotCell`'s calls (`MeasuredOnlyCell`: no truth,
not `simulated`), so the loop treats it as a robot: unpaced, never reset by a load. Nothing here
measures wall time; the polls' limits only guard against a hang.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from measured_cell import MeasuredOnlyCell

from server.cell.joint_move import SAFE_SPEED_RAD_S
from server.cell.mujoco_cell import MujocoCell
from server.session.live import LiveSession, MoveToStart, Run
from server.session.setup import cell_config, resolve_workpiece
from task_library.overrides import apply_overrides
from task_library.storage import load

pytestmark = pytest.mark.slow


def _poll(live: LiveSession, until, what: str, timeout_s: float = 300.0):
    t0 = time.perf_counter()
    while not until(snap := live.snapshot()):
        assert time.perf_counter() - t0 < timeout_s, f"hung waiting for {what}: {snap.state}"
        time.sleep(0.01)
    return snap


def test_a_robot_moves_only_when_asked_and_runs_from_the_start(tmp_path) -> None:
    preset = apply_overrides(
        load("disc_single"), ["cell.payload_model=nominal", "moves.track.max_duration_s=3"]
    )
    plant = MujocoCell(cell_config(preset, resolve_workpiece(preset)))
    cell = MeasuredOnlyCell(plant)
    q_home = plant.read().q_rad
    live = LiveSession(preset, out_root=tmp_path, cell=cell)
    live.start()
    try:
        time.sleep(0.2)  # the loop idles: a robot is only read, never commanded
        assert cell.periods == 0 and not cell.commands
        np.testing.assert_array_equal(plant.read().q_rad, q_home)  # loading moved nothing
        snap = live.snapshot()
        # drawn where it stands: the model's tool flange at the plant's
        names = list(snap.body_names)
        k = names.index("tool_arm/flange_body")
        np.testing.assert_allclose(snap.body_poses[k, :3], plant.body_poses()[k, :3], atol=2e-3)

        live.submit(Run())
        snap = _poll(live, lambda s: s.last_error is not None, "Run's refusal")
        assert "from the task's start" in snap.last_error and "Move to start" in snap.last_error
        assert snap.state == "idle" and cell.periods == 0

        live.submit(MoveToStart())
        _poll(live, lambda s: cell.periods > 0 and live._joint_move is None, "the move")
        q_start = live._loaded.session.run.q_start
        assert np.max(np.abs(plant.read().q_rad - q_start)) < np.deg2rad(0.05)
        speeds = np.abs(np.array(cell.commands))
        assert speeds.max() <= SAFE_SPEED_RAD_S + 1e-12  # never faster than the safe speed
        assert np.all(cell.commands[-1] == 0.0)  # and stopped with zeros

        live.submit(Run())
        snap = _poll(live, lambda s: s.metrics is not None, "the run's metrics")
    finally:
        live.close()
    m = snap.metrics
    assert m["ground_truth"] is False and snap.last_error is None
    assert [mv["name"] for mv in m["moves"]][:2] == ["approach", "track"]
    assert m["tracking"]["contact_ratio"] > 0.9  # it tracked the rim, by its own measurement
    assert np.all(cell.commands[-1] == 0.0)
    assert np.isnan(snap.clearance_now_mm[0])  # no clearance scan on a robot
