"""The workbench on a robot's cell, driven as an operator would in headless Chromium.

The robot is the simulated plant behind only `RobotCell`'s calls (`MeasuredOnlyCell`): no truth,
not `simulated`, so the workbench treats it as a robot. The operator sees it is one, Run refuses
while it stands away from the task's start, Move to start brings it there, Run runs the task;
what the controller then ran is checked in the run's telemetry and metrics.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from browser_helpers import body_text, chromium, click_button, free_port, open_workbench, wait_until
from measured_cell import MeasuredOnlyCell

from server.cell.joint_move import SAFE_SPEED_RAD_S
from server.cell.mujoco_cell import MujocoCell
from server.serve import start_workbench
from server.session.setup import cell_config, resolve_workpiece
from task_library.overrides import apply_overrides
from task_library.storage import load, save_user_preset

pytestmark = pytest.mark.browser

NAME = "disc_robot"


def test_an_operator_moves_the_robot_to_the_start_and_runs_the_task(tmp_path, monkeypatch):
    monkeypatch.setenv("DUET_USER_PRESETS", str(tmp_path / "user_presets"))
    preset = apply_overrides(
        load("disc_single"),
        [f"name={NAME}", "cell.payload_model=nominal", "moves.track.max_duration_s=4"],
    )
    save_user_preset(preset)
    plant = MujocoCell(cell_config(preset, resolve_workpiece(preset)))
    cell = MeasuredOnlyCell(plant)
    q_home = plant.read().q_rad
    wb, live = start_workbench(NAME, port=free_port(), out_root=tmp_path / "runs", cell=cell)
    try:
        with chromium(tmp_path / "profile") as ctx:
            page = open_workbench(ctx, wb.url)
            wait_until(page, lambda: "MeasuredOnlyCell" in body_text(page), 20, "the robot's line")
            assert page.get_by_role("button", name="Move to start", exact=True).is_visible()
            assert cell.periods == 0  # opening the page moved nothing
            np.testing.assert_array_equal(plant.read().q_rad, q_home)

            click_button(page, "Run")
            wait_until(page, lambda: "from the task's start" in body_text(page), 20, "refusal")
            assert cell.periods == 0 and live.snapshot().state == "idle"

            click_button(page, "Move to start")
            wait_until(page, lambda: cell.periods > 0, 60, "the move under way")
            # a snapshot made after the move began (later than the one current now) that says
            # it is over: the snapshot current when the click landed may predate the move
            seq = live.snapshot().seq
            wait_until(page, lambda: (s := live.snapshot()).seq > seq and not s.robot_moving,
                       120, "the move to the start")  # fmt: skip
            q_start = live._loaded.session.run.q_start
            assert np.max(np.abs(plant.read().q_rad - q_start)) < np.deg2rad(0.05)
            assert np.abs(np.array(cell.commands)).max() <= SAFE_SPEED_RAD_S + 1e-12

            click_button(page, "Run")
            wait_until(page, lambda: live.snapshot().metrics is not None, 180, "the run's end")
    finally:
        wb.close()
        live.close()
    snap = live.snapshot()
    m = json.loads((Path(snap.report_path).parent / "metrics.json").read_text())
    assert m["preset"] == NAME and m["ground_truth"] is False
    assert [mv["name"] for mv in m["moves"]][:2] == ["approach", "track"]
    # the run started where the robot stood, at the task's start: its first telemetry row
    tel = live._loaded.session.telemetry
    assert np.max(np.abs(tel["q_rad"][0] - q_start)) < np.deg2rad(0.05)
    assert m["tracking"]["contact_ratio"] > 0.9
    assert np.all(cell.commands[-1] == 0.0)  # the robot was left with zeros
