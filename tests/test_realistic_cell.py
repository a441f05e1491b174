"""The realistic cell: sensor model, payload identification, tare, collisions and clearances."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from scenes.arms import TOOLS, Pose
from server.cell.ft_sensor import (
    GAMMA_RANGE,
    GAMMA_RESOLUTION,
    FTSensor,
    FTSensorOptions,
    lowpass_drift_read,
)
from server.control.payload import PayloadIdentificationError, identify_payload
from server.control.wrench import GRAVITY_WORLD, ContactWrenchEstimator
from server.session import identification as ident
from server.session.runner import run_preset
from server.session.setup import prepare
from task_library.storage import load, validate


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


# --- the sensor ------------------------------------------------------------------------------
def test_sensor_bias_is_drawn_per_seed_within_its_bound_and_the_ideal_sensor_has_none():
    w = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    biases = []
    for seed in range(5):
        s = FTSensor(FTSensorOptions(seed=seed, noise_rms=(0.0,) * 6))
        s.sample(w, 0.001)
        biases.append(s.reading(w) - w)
    biases = np.array(biases)
    assert np.all(np.abs(biases) <= 0.02 * np.array(GAMMA_RANGE) + 1e-12)
    assert np.min(np.abs(biases[0] - biases[1])) > 0  # a different offset every run
    ideal = FTSensor(FTSensorOptions.ideal())
    ideal.sample(w, 0.001)
    ideal.advance(10.0)
    np.testing.assert_array_equal(ideal.reading(w), w)


def test_sensor_noise_is_one_resolution_count_rms():
    s = FTSensor(FTSensorOptions(bias_fraction_of_range=0.0, seed=1))
    w = np.zeros(6)
    s.sample(w, 0.001)
    r = np.array([s.reading(w) for _ in range(4000)])
    np.testing.assert_allclose(r.std(axis=0), GAMMA_RESOLUTION, rtol=0.1)


def test_sensor_offset_drifts_as_a_random_walk():
    opts = FTSensorOptions(noise_rms=(0.0,) * 6, seed=2)
    ends = []
    for seed in range(40):
        s = FTSensor(FTSensorOptions(noise_rms=(0.0,) * 6, seed=seed))
        b0 = s.bias.copy()
        for _ in range(100):
            s.advance(1.0)  # 100 s
        ends.append(s.bias - b0)
    spread = np.std(np.array(ends)[:, 0])
    # σ after 100 s: 0.01 N/√s · 10 √s = 0.1 N
    assert spread == pytest.approx(opts.drift_force_n_sqrt_s * 10.0, rel=0.35)


def test_sensor_bandwidth_lags_a_step_by_its_time_constant():
    s = FTSensor(FTSensorOptions(noise_rms=(0.0,) * 6, bias_fraction_of_range=0.0))
    dt = 1e-4
    s.sample(np.zeros(6), dt)
    step = np.full(6, 10.0)
    tau = 1.0 / (2 * np.pi * 200.0)
    for _ in range(round(tau / dt)):
        s.sample(step, dt)
    assert s.reading(step)[0] == pytest.approx(10.0 * (1 - np.exp(-1)), rel=0.03)


@pytest.mark.parametrize(
    "options",
    [FTSensorOptions(seed=3), FTSensorOptions.ideal(), FTSensorOptions(bandwidth_hz=0.0, seed=4)],
    ids=["realistic", "ideal", "unfiltered"],
)
def test_a_compiled_period_is_the_sensor_step_by_step(options, rng):
    """`period_model` + `lowpass_drift_read` over a period's rows = `sample` per row, then
    `advance`, then `reading` (same normals, in the same order), period after period."""
    n, dt, period = 4, 0.001, 0.004
    by_step, compiled = FTSensor(options), FTSensor(options)
    w0 = rng.normal(size=6)
    by_step.sample(w0, dt)
    compiled.sample(w0, dt)
    model = compiled.period_model(n, dt, period)
    for _ in range(300):  # more normals than one block of the generator holds
        rows = rng.normal(size=(n, 6)) * 20.0
        for row in rows:
            by_step.sample(row, dt)
        by_step.advance(period)
        expected = by_step.reading(rows[-1])
        got = np.empty(6)
        lowpass_drift_read(*model, rows, *compiled.draw_normals(), got)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(compiled.bias, by_step.bias, rtol=1e-12, atol=1e-12)


# --- identification math ---------------------------------------------------------------------
def test_identification_recovers_mass_com_and_offsets_from_noisy_poses(rng):
    m, c = 0.83, np.array([0.004, -0.002, 0.11])
    bias = np.array([1.5, -2.0, 6.0, 0.12, -0.05, 0.2])
    Rs, ws = [], []
    for _ in range(12):
        R = _random_rotation(rng)
        f = -m * (GRAVITY_WORLD @ R)
        w = np.concatenate([f, np.cross(c, f)]) + bias
        w += rng.normal(size=6) * np.array([0.02] * 3 + [0.001] * 3)
        Rs.append(R)
        ws.append(w)
    est = identify_payload(Rs, ws)
    assert abs(est.mass_kg - m) < 4 * est.mass_sigma_kg + 1e-4
    assert np.all(np.abs(est.com_in_sensor_m - c) < 4 * est.com_sigma_m + 1e-5)
    np.testing.assert_allclose(est.bias_wrench, bias, atol=0.05)
    assert est.residual_rms_n == pytest.approx(0.02, rel=0.5)


def test_identification_refuses_poses_that_do_not_turn_gravity():
    R = np.eye(3)
    w = np.array([0.0, 0.0, 7.0, 0.0, 0.0, 0.0])
    with pytest.raises(PayloadIdentificationError, match="turn gravity"):
        identify_payload([R, R, R, R], [w, w, w, w])
    with pytest.raises(PayloadIdentificationError, match="at least 3"):
        identify_payload([R], [w])


def test_a_retare_ramps_the_bias_without_a_step_in_the_estimate():
    est = ContactWrenchEstimator(0.6, np.array([0.0, 0.0, 0.1]))
    R = np.eye(3)
    raw = est.gravity_reading(R)
    est.tare(raw, R)
    drifted = raw + np.array([2.0, 0, 0, 0, 0, 0])
    est.retare(drifted, R, ramp_ticks=50)
    f = [est.contact_wrench(drifted, R)[0] for _ in range(60)]
    assert f[-1] == pytest.approx(0.0, abs=1e-12)
    assert np.max(np.abs(np.diff(np.r_[2.0, f]))) <= 2.0 / 50 + 1e-12


def test_the_identification_store_keeps_other_cells_and_never_overwrites_a_corrupt_file(
    tmp_path,
):
    """The same versioned store as the base calibration's (`server/session/json_store.py`)."""
    from server.control.payload import regressor

    Rs = [_random_rotation(np.random.default_rng(k)) for k in range(4)]
    theta = np.array([0.7, 0.1, -0.2, 0.3, 0.0, 0.0, 0.07, 0.01, 0.02, -0.01])
    est = identify_payload(Rs, [regressor(R) @ theta for R in Rs])
    res = ident.IdentificationResult(est, ((0.0, 0.0, 0.0),), 0.7, np.zeros(3))
    path = tmp_path / "payload.json"
    ident.save_identification("a/stylus", res, path)
    ident.save_identification("b/stylus", res, path)
    assert ident.load_identification("a/stylus", path)["mass_kg"] == est.mass_kg
    assert ident.load_identification("c/stylus", path) is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["payload.json"]  # no temporary left
    path.write_text("{ not json", encoding="utf-8")
    with pytest.raises(ident.IdentificationError, match="not a readable identification file"):
        ident.save_identification("a/stylus", res, path)
    assert path.read_text(encoding="utf-8") == "{ not json"
    path.write_text('{"schema_version": 9, "cells": {}}', encoding="utf-8")
    with pytest.raises(ident.IdentificationError, match="expected schema_version 1"):
        ident.load_identification("a/stylus", path)


# --- identification on the simulated cell ----------------------------------------------------
@pytest.mark.slow
def test_duet_identify_finds_the_plants_payload_within_2_percent_and_2_mm():
    preset = load("ring_3d_dual")  # the realistic default: extra mass, sensor bias, model error
    res = ident.identify(preset)
    e = res.estimate
    catalogue = TOOLS["stylus"].payload_mass_kg
    assert abs(res.truth_mass_kg - catalogue) > 0.1  # the plant is not the catalogue
    assert abs(e.mass_kg - res.truth_mass_kg) <= 0.02 * res.truth_mass_kg
    assert np.linalg.norm(e.com_in_sensor_m - res.truth_com_in_sensor_m) <= 0.002
    assert e.mass_sigma_kg < 0.01 and np.all(e.com_sigma_m < 0.001)
    # the offset it found is the sensor's (drawn from the cell's seed), to within drift + noise
    cell = prepare(preset).cell
    np.testing.assert_allclose(e.bias_wrench[:3], cell.ft.bias[:3], atol=0.2)


@pytest.mark.slow
def test_runs_use_the_stored_identification_and_never_the_plants_constants():
    preset = load("ring_3d_dual")
    nominal = preset.model_copy(
        update={"cell": preset.cell.model_copy(update={"payload_model": "nominal"})}
    )
    run_nominal = prepare(nominal)
    assert run_nominal.payload[0] == pytest.approx(TOOLS["stylus"].payload_mass_kg)
    m_true, _ = ident.plant_payload(run_nominal.cell)
    assert abs(run_nominal.payload[0] - m_true) > 0.1
    res = ident.identify(preset)
    fake = dataclasses.replace(res, estimate=res.estimate._replace(mass_kg=0.7001))
    ident.save_identification(ident.store_key(preset), fake)
    run = prepare(preset)
    assert run.payload[0] == pytest.approx(0.7001)  # the stored value, not the plant's 0.72
    assert "accepted" in run.payload_source
    assert run.controller.estimator.mass_kg == pytest.approx(0.7001)


@pytest.mark.slow
def test_the_workbench_runner_identifies_and_an_accepted_result_is_what_the_next_run_uses():
    """The identification panel's runner (its own thread and cell, unpaced here): the poses
    arrive one by one, the result waits for a decision; a rejected one is not stored, an
    accepted one is the next run's payload."""
    import time

    from server.session.identification_runner import IdentificationRunner

    preset = load("disc_single")
    runner = IdentificationRunner(speed=float("inf"))
    # every view the runner publishes, recorded as it is made: polling would see the poses one
    # by one only if the (unpaced) routine were slow enough next to the poll
    published: list[tuple[str, int]] = []
    make_view = runner._make_view

    def recorded(*args):
        view = make_view(*args)
        published.append((view.state, view.poses_done))
        return view

    runner._make_view = recorded
    for decision in ("reject", "accept"):
        published.clear()
        runner.start(preset, None, ["cell.seed=3"])
        t0 = time.monotonic()
        while runner.view().state == "running":
            assert time.monotonic() - t0 < 300, "the identification hangs"  # a hang guard only
            time.sleep(0.01)
        # progress was published while it ran: a running view after each pose
        running = {n for state, n in published if state == "running"}
        assert running >= set(range(len(ident.POSES_DEG) + 1)), running
        view = runner.view()
        assert view.state == "pending", view.message
        assert view.poses_done == view.poses_total == len(ident.POSES_DEG)
        s = view.summary
        assert abs(s["truth"]["mass_error_fraction"]) < 0.02 and s["truth"]["com_error_mm"] < 2
        getattr(runner, decision)()
        assert runner.view().state == f"{decision}ed"
        if decision == "reject":
            assert ident.load_identification(s["cell"]) is None
    seeded = preset.model_copy(update={"cell": preset.cell.model_copy(update={"seed": 3})})
    run = prepare(seeded)
    assert "accepted" in run.payload_source
    assert run.controller.estimator.mass_kg == s["mass_kg"]
    np.testing.assert_allclose(run.controller.estimator.com_m * 1e3, s["com_in_sensor_mm"])
    runner.close()


# --- collisions and clearances ---------------------------------------------------------------
def _plunge_beside_the_rim() -> dict:
    """disc_single's stylus tilted 60° outwards, its ball 15 mm outside the rim at the top face:
    moving straight down, the ball passes beside the disc but the stem hits the rim's edge."""
    data = load("disc_single").model_dump(mode="json")
    R0 = Pose.from_xyz_rpy((0, 0, 0), np.deg2rad([180.0, 0.0, 90.0])).rotation
    c, s = np.cos(np.deg2rad(60)), np.sin(np.deg2rad(60))
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ R0
    rpy = np.rad2deg(
        [np.arctan2(R[2, 1], R[2, 2]), np.arcsin(-R[2, 0]), np.arctan2(R[1, 0], R[0, 0])]
    )
    data["start"]["tool_in_workpiece"] = {"xyz_mm": [-115.0, 0.0, 30.0], "rpy_deg": list(rpy)}
    down_in_tool = -R[2, :] * 20.0  # world −z at 20 mm/s in tool axes
    data["moves"] = [
        {
            "name": "plunge",
            "directions": {
                "y": {"velocity_mm_s": float(down_in_tool[1])},
                "z": {"velocity_mm_s": float(down_in_tool[2])},
            },
            "stop": {"time_s": 3.0},
            "max_duration_s": 4.0,
        }
    ]
    return data


@pytest.mark.slow
def test_driving_the_tool_into_the_part_ends_in_collision_naming_both_bodies():
    preset = validate(_plunge_beside_the_rim())
    m, session = run_preset(preset)
    assert m["outcome"] == "collision"
    assert "tool_arm/tool" in m["reason"] and "workpiece" in m["reason"]
    assert m["moves"][0]["outcome"] == "collision"
    tel = session.telemetry
    assert tel["contact_true"].max() == 0.0  # the ball never touched: it was the stem
    f = np.linalg.norm(tel["wrench_task"][:, :3], axis=1)
    assert f.max() < preset.moves[0].limits.max_force_n  # stopped long before the force limit
    assert m["clearance"]["tool_to_workpiece_mm"] < 0.0 < m["arms"]["tool_arm"]["min_clearance_mm"]
    # it stopped: the arm stands still after the detection
    qd = tel["qd_cmd_rad_s"][-10:]
    assert np.abs(qd).max() == 0.0


@pytest.mark.slow
def test_the_same_plunge_without_the_tilt_passes_beside_the_part():
    """The check above is not the detector firing on anything: upright, 15 mm outside the rim,
    the same plunge for 0.5 s touches nothing and completes."""
    data = _plunge_beside_the_rim()
    data["start"]["tool_in_workpiece"] = {"xyz_mm": [-120.0, 0.0, 30.0], "rpy_deg": [180, 0, 90]}
    data["moves"][0]["directions"] = {"z": {"velocity_mm_s": 20.0}}
    data["moves"][0]["stop"] = {"time_s": 0.5}
    m, _ = run_preset(validate(data))
    assert m["outcome"] == "completed", m["reason"]
    assert m["clearance"]["tool_to_workpiece_mm"] > 5.0


def test_reading_the_cell_is_pure_so_a_progress_display_cannot_change_a_run(plate):
    from server.cell.mujoco_cell import CellConfig, MujocoCell, ServoOptions

    servo = ServoOptions(ft_sensor=FTSensorOptions(seed=4), sensor_noise_n=0.3, seed=4)
    cell = MujocoCell(CellConfig(plate, servo=servo))
    cell.step()
    a, b = cell.read(), cell.read()
    np.testing.assert_array_equal(a.wrench_sensor, b.wrench_sensor)
    cell.step()
    assert not np.array_equal(cell.read().wrench_sensor, a.wrench_sensor)  # new period: new noise
