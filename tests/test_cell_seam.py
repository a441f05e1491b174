"""The loop on a cell that has only what a robot has (`RobotCell`'s calls, no simulator truth):
a whole run, its metrics judged on what was measured, a broken link, the payload identified on
that cell. The plant behind it is the same MuJoCo cell, so the run can be held against the
in-process one, tick for tick."""

from __future__ import annotations

import numpy as np
import pytest
from measured_cell import MeasuredOnlyCell

from server.cell import truth
from server.cell.clearance import KIND_NAMES
from server.cell.mujoco_cell import MujocoCell
from server.session.calibration import CalibrationRoutine, calibration_cell
from server.session.identification import identify, plant_payload
from server.session.loop import Session
from server.session.metrics import compute_metrics
from server.session.runner import run_preset
from server.session.setup import cell_config, prepare, resolve_workpiece
from task_library.calibration import CalibrationSpec, validate_calibration
from task_library.overrides import apply_overrides, apply_to_data
from task_library.storage import load


def test_truth_layout_counts_every_clearance_kind() -> None:
    assert truth.N_CLEARANCE_KINDS == len(KIND_NAMES)


def _nominal_disc():
    # the catalogue payload on both sides: no identification run moves either plant first, so
    # the two plants see the same commands from the same state
    return apply_overrides(load("disc_single"), ["cell.payload_model=nominal"])


def _plant(preset) -> MujocoCell:
    return MujocoCell(cell_config(preset, resolve_workpiece(preset)))


@pytest.mark.slow
def test_disc_single_runs_on_a_cell_without_truth_and_is_judged_on_what_was_measured() -> None:
    preset = _nominal_disc()
    sim_metrics, sim = run_preset(preset)
    cell = MeasuredOnlyCell(_plant(preset))
    metrics, session = run_preset(preset, cell=cell)
    assert not session.has_truth and sim.has_truth
    assert metrics["ground_truth"] is False and sim_metrics["ground_truth"] is True
    assert metrics["outcome"] == "completed", metrics["reason"]
    # the same plant, the same commands: every measured column of every tick is the same
    assert session.telemetry.n == sim.telemetry.n
    for col in ("q_rad", "qd_cmd_rad_s", "wrench_task", "task_R_world"):
        np.testing.assert_array_equal(session.telemetry[col], sim.telemetry[col])
    assert np.isnan(session.telemetry["contact_force_true_n"]).all()  # no truth was recorded
    t, s = metrics["tracking"], sim_metrics["tracking"]
    assert t["force_source"] == "F/T sensor (measured)"
    # without truth the force error is the F/T estimate's, which the in-process run also reports
    # (the same telemetry: the same number)
    assert t["force_error_rms_n"] == s["measured_force_error_rms_n"]
    assert t["measured_force_error_rms_n"] == s["measured_force_error_rms_n"]
    assert t["ticks"] == s["ticks"]  # the same tracking phase, from the measured contact
    # the tool point from the joints, the model and f/K_c covers the rim as the truth did
    assert t["coverage"] >= s["coverage"] - 0.01
    # the task normal against the seam's, with the part's pose from the model: the truth's
    # orientation error differs by the model's own error only (measured: 0.26° against 0.17°)
    assert abs(t["orientation_error_rms_deg"] - s["orientation_error_rms_deg"]) < 0.15
    assert "clearance" not in metrics and "clearance" in sim_metrics  # a simulator's figure
    assert metrics["arms"]["tool_arm"]["min_clearance_mm"] is None
    assert np.all(cell.commands[-1] == 0.0)  # the run ended with zeros sent


@pytest.mark.slow
def test_a_lost_link_ends_the_run_with_link_lost_and_zeros_sent() -> None:
    preset = _nominal_disc()
    cell = MeasuredOnlyCell(_plant(preset), link_lost_after=300)
    run = prepare(preset, cell=cell)
    session = Session(run)
    state = session.run_headless()
    assert state.outcome == "link_lost", state
    assert "older than two periods" in state.reason
    assert state.moves[-1].outcome == "link_lost"
    assert cell.periods == 300
    assert np.all(cell.commands[-1] == 0.0)
    m = compute_metrics(session, preset_name=preset.name)
    assert m["outcome"] == "link_lost"


@pytest.mark.slow
def test_the_payload_is_identified_on_the_cell_it_is_given() -> None:
    preset = load("disc_single")
    plant = _plant(preset)
    cell = MeasuredOnlyCell(plant)
    res = identify(preset, cell=cell)
    assert cell.periods > 0  # the routine drove the cell it was given
    assert res.truth_mass_kg is None and res.to_json()["truth"] is None  # a robot has no truth
    m_true, c_true = plant_payload(plant)
    assert res.estimate.mass_kg == pytest.approx(m_true, rel=0.02)
    assert np.linalg.norm(res.estimate.com_in_sensor_m - c_true) < 2e-3


@pytest.mark.slow
def test_the_base_calibration_touches_with_the_cell_it_is_given() -> None:
    """The touch routine on a cell with no truth (the simulated calibration cell behind only
    `RobotCell`'s calls): it finds the same base pose as on the simulated cell itself, tick for
    tick the same plant, and has no truth to report."""
    spec = validate_calibration(
        apply_to_data(
            CalibrationSpec().model_dump(mode="json"),
            ["cell.part_arm_base_offset.xyz_mm=[3.0, 4.0, 0.0]"],
        )
    )
    sim = CalibrationRoutine(spec).run()
    cell = MeasuredOnlyCell(calibration_cell(spec))
    result = CalibrationRoutine(spec, cell=cell).run()
    assert cell.periods > 1000  # the routine's moves and touches drove the given cell
    assert result.T_true is None and result.error_vs_truth is None
    np.testing.assert_allclose(result.fit.T, sim.fit.T, atol=1e-12)
    assert sim.error_vs_truth[0] < 1.5  # mm: and that pose is the true one, as the sim says
