"""Base calibration math (Kabsch with reflection guard, sphere fit, uncertainty), the store of
accepted calibrations and the plant/controller base poses. Pure and fast: no simulation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scenes.arms import DEFAULT_LAYOUT
from scenes.rotations import rotation_angle, rpy_to_matrix
from server.control.base_calibration import (
    CalibrationError,
    DegenerateCalibrationError,
    fit_rigid_transform,
    fit_sphere_centre,
    kabsch,
    pose_error,
)
from server.session.calibration_store import (
    CalibrationStoreError,
    cell_key,
    load_calibration,
    save_calibration,
    store_path,
)
from server.session.installation import controller_layout, offset_pose, true_layout
from task_library.calibration import CalibrationSpec, validate_calibration
from task_library.schema import BaseOffsetSpec, CellSpec
from task_library.storage import PresetError


def _random_T(rng) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3))
    T[:3, 3] = rng.uniform(-2.0, 2.0, 3)
    return T


def _apply(T, b):
    return b @ T[:3, :3].T + T[:3, 3]


def test_kabsch_recovers_an_exact_transform(rng):
    T = _random_T(rng)
    b = rng.uniform(-0.3, 0.3, (5, 3))
    fit = fit_rigid_transform(_apply(T, b), b)
    dt, dr = pose_error(fit.T, T)
    assert dt < 1e-12 and dr < 1e-12
    assert fit.residual_rms_m < 1e-12
    assert np.linalg.det(fit.R) == pytest.approx(1.0)


def test_reflection_guard_returns_a_rotation_where_plain_svd_reflects(rng):
    # nearly planar points seen through a mirror: the best orthogonal fit is a reflection
    b = np.column_stack([rng.uniform(-0.2, 0.2, (6, 2)), rng.normal(0, 1e-4, 6)])
    a = b * np.array([1.0, 1.0, -1.0])
    H = (b - b.mean(0)).T @ (a - a.mean(0))
    U, _, Vt = np.linalg.svd(H)
    assert np.linalg.det(Vt.T @ U.T) < 0  # the unguarded solution is a reflection
    R, _ = kabsch(a, b)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_noise_shows_in_residuals_and_uncertainty(rng):
    T = _random_T(rng)
    sigma = 1e-4
    b = rng.uniform(-0.15, 0.15, (40, 3))
    a = _apply(T, b) + rng.normal(0, sigma, b.shape)
    fit = fit_rigid_transform(a, b)
    u = fit.uncertainty
    assert 0.7 * sigma < u.point_noise_m < 1.3 * sigma
    # the jackknife and the first-order estimate agree, and the error is within a few σ
    np.testing.assert_allclose(u.jackknife_translation_std_m, u.translation_std_m, rtol=0.6)
    dt, dr = pose_error(fit.T, T)
    assert dt < 4 * np.linalg.norm(u.translation_std_m)
    assert dr < 4 * np.linalg.norm(u.rotation_std_rad)


def test_three_points_have_no_jackknife_but_a_first_order_estimate(rng):
    b = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 0.2, 0.05]])
    fit = fit_rigid_transform(b + rng.normal(0, 1e-4, b.shape), b)
    assert np.all(np.isnan(fit.uncertainty.jackknife_translation_std_m))
    assert np.all(np.isfinite(fit.uncertainty.translation_std_m))


@pytest.mark.parametrize(
    ("b", "words"),
    [
        (np.zeros((0, 3)), "0 common point(s): at least 3"),
        (np.array([[0.0, 0, 0], [0.3, 0, 0]]), "2 common point(s): at least 3"),
        (np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]]), "collinear"),
        (np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0.001, 0], [0.3, 0, 0]]), "collinear"),
        (np.array([[0.5, 0.2, 1.0]] * 3), "collinear"),
    ],
)
def test_degenerate_points_are_refused_with_a_reason(b, words):
    with pytest.raises(
        DegenerateCalibrationError, match=words.replace("(", r"\(").replace(")", r"\)")
    ):
        fit_rigid_transform(b + 1.0, b)


def test_malformed_input_is_refused():
    b = np.eye(3)
    with pytest.raises(CalibrationError, match="3 tool-arm points but 2"):
        fit_rigid_transform(b, b[:2])
    with pytest.raises(CalibrationError, match="finite"):
        fit_rigid_transform(np.full((3, 3), np.nan), b)


def _cap_touches(rng, centre, radius, n, cone_deg, noise=0.0):
    axis = np.array([-1.0, 0.0, 0.0])
    out = [centre + radius * axis]
    for k in range(n - 1):
        az = 2 * np.pi * k / (n - 1)
        c, s = np.cos(np.radians(cone_deg)), np.sin(np.radians(cone_deg))
        d = c * axis + s * np.array([0.0, np.cos(az), np.sin(az)])
        out.append(centre + radius * d)
    return np.array(out) + rng.normal(0, noise, (n, 3))


def test_sphere_fit_finds_the_centre_from_a_cap_of_touches(rng):
    centre = np.array([0.95, -0.1, 1.2])
    pts = _cap_touches(rng, centre, 0.03, 4, 40.0, noise=2e-5)
    fit = fit_sphere_centre(pts, 0.03, centre + [-0.01, 0.01, -0.01])
    assert np.linalg.norm(fit.centre_m - centre) < 1e-4
    assert fit.rms_m < 5e-5


def test_sphere_fit_refuses_touches_from_one_direction(rng):
    centre = np.array([0.95, -0.1, 1.2])
    pts = _cap_touches(rng, centre, 0.03, 4, 1.0)
    with pytest.raises(DegenerateCalibrationError, match="too close together"):
        fit_sphere_centre(pts, 0.03, centre)
    with pytest.raises(DegenerateCalibrationError, match="at least 3"):
        fit_sphere_centre(pts[:2], 0.03, centre)


def test_rotation_angle():
    assert rotation_angle(rpy_to_matrix((0.0, 0.0, 0.3))) == pytest.approx(0.3)
    assert rotation_angle(rpy_to_matrix((0.0, 0.0, np.pi))) == pytest.approx(np.pi)


# --- where the bases stand ------------------------------------------------------------------


def _cell(**offset) -> CellSpec:
    return CellSpec(workpiece="ring_3d", part_arm_base_offset=BaseOffsetSpec(**offset))


def test_offset_moves_only_the_plant_and_random_offsets_have_their_size():
    fixed = offset_pose(BaseOffsetSpec(xyz_mm=(3, 4, 0), rpy_deg=(0, 0, 1)))
    assert np.linalg.norm(fixed.translation) == pytest.approx(0.005)
    assert np.degrees(rotation_angle(fixed.rotation)) == pytest.approx(1.0)
    for seed in range(3):
        rand = offset_pose(BaseOffsetSpec(random_mm=5, random_deg=1, random_seed=seed))
        assert np.linalg.norm(rand.translation) == pytest.approx(0.005)
        assert np.degrees(rotation_angle(rand.rotation)) == pytest.approx(1.0)
    a = offset_pose(BaseOffsetSpec(random_mm=5, random_seed=1)).translation
    b = offset_pose(BaseOffsetSpec(random_mm=5, random_seed=2)).translation
    assert not np.allclose(a, b)
    cell = _cell(xyz_mm=(3, 4, 0))
    true = true_layout(cell).part_arm_base
    # the offset is in the nominal base frame, which is turned 180° about z
    np.testing.assert_allclose(true.translation, [1.9 - 0.003, -0.004, 0.0], atol=1e-12)
    layout, note = controller_layout(cell)
    assert layout == DEFAULT_LAYOUT and "nominal" in note


def test_accepted_calibration_is_used_by_the_controller_of_that_cell_only(tmp_path):
    cell = _cell(xyz_mm=(3, 4, 0))
    T = true_layout(cell).part_arm_base.matrix()
    save_calibration(cell_key(cell), T, {"residual_rms_mm": 0.01})
    layout, note = controller_layout(cell)
    np.testing.assert_allclose(layout.part_arm_base.matrix(), T, atol=1e-12)
    assert "calibration accepted" in note
    other, _ = controller_layout(_cell(xyz_mm=(0, 4, 0)))
    assert other == DEFAULT_LAYOUT
    forced, note = controller_layout(cell.model_copy(update={"part_arm_base_model": "nominal"}))
    assert forced == DEFAULT_LAYOUT and "part_arm_base_model = nominal" in note
    assert cell_key(_cell()) == "duet_cell"


def test_store_write_is_atomic_and_keeps_other_cells(tmp_path):
    path = tmp_path / "cal.json"
    save_calibration("a", np.eye(4), {}, path)
    T = np.eye(4)
    T[:3, 3] = (1.9, 0.0, 0.0)
    save_calibration("b", T, {}, path)
    assert load_calibration("a", path).T_toolbase_partbase.tolist() == np.eye(4).tolist()
    assert load_calibration("b", path).T_toolbase_partbase[0, 3] == 1.9
    assert load_calibration("c", path) is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.json"]  # no temporary left


def test_a_corrupt_store_is_reported_and_never_overwritten(tmp_path, monkeypatch):
    path = store_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("{not json", encoding="utf-8")
    with pytest.raises(CalibrationStoreError, match="not a readable calibration file"):
        save_calibration("duet_cell", np.eye(4), {})
    assert path.read_text(encoding="utf-8") == "{not json"
    layout, note = controller_layout(_cell())
    assert layout == DEFAULT_LAYOUT and "ignored" in note
    bad = {"schema_version": 1, "cells": {"duet_cell": {"T_toolbase_partbase": [[2.0] * 4] * 4,
                                                        "accepted_at": "x"}}}  # fmt: skip
    path.write_text(json.dumps(bad), encoding="utf-8")
    with pytest.raises(CalibrationStoreError, match=r"rotation|4×4"):
        load_calibration("duet_cell")


def test_calibration_settings_validate_like_a_preset():
    spec = CalibrationSpec()
    assert len(spec.poses_deg) >= 3 and spec.cell.holder == "part_arm"
    with pytest.raises(PresetError, match="calibration_sphere"):
        validate_calibration({"cell": {"workpiece": "ring_3d", "holder": "part_arm"}})
    with pytest.raises(PresetError, match="measure_s"):
        validate_calibration({"touches": {"hold_s": 0.1, "measure_s": 0.2}})


# --- the manual path: marks jogged to by both arms' tips --------------------------------------


def _jogged_marks(spec: CalibrationSpec, n: int = 4) -> np.ndarray:
    """What an operator would read off the pendants: each arm's tip on the same marks (the
    sphere's places at the first n poses), on the true cell, through the plant's encoder zeros."""
    from scenes.arms import TOOLS
    from server.control.ik import solve_point_axis_ik
    from server.control.kinematics import DualArmModel
    from server.session.plant_config import pose_from_spec, servo_options

    c = spec.cell
    kin = DualArmModel(
        layout=true_layout(c), tool=TOOLS[c.tool], holder="part_arm",
        workpiece_in_holder=pose_from_spec(c.workpiece_pose),
    )  # fmt: skip
    A, B = kin.arms["tool_arm"].cols, kin.arms["part_arm"].cols
    offsets = np.array(servo_options(c).joint_offset_rad)
    rows = []
    for qp in spec.poses_deg[:n]:
        q = kin.home()
        q[B] = np.deg2rad(qp)
        mark = kin.forward(q, "workpiece")[:3, 3]
        seed = q.copy()
        seed[A] = np.deg2rad([0.0, -30.0, 40.0, 0.0, 30.0, 0.0])
        res = solve_point_axis_ik(
            kin, "tool_arm/tool_point", mark, np.array([0.8, 0.0, -0.6]), seed
        )
        assert res.converged
        reading = res.q + offsets  # the encoders read the true angle plus their zero error
        rows.append(np.rad2deg(np.concatenate([reading[A], reading[B]])))
    return np.array(rows)


OFFSET_SETS = {
    "cell": {
        "workpiece": "calibration_sphere",
        "holder": "part_arm",
        "workpiece_pose": {"xyz_mm": [0, 0, 20]},
        "part_arm_base_offset": {"random_mm": 10, "random_deg": 2, "random_seed": 4},
    }
}


def test_manual_points_recover_the_offset_within_their_bound(tmp_path):
    from server.session.calibration import calibrate_from_points

    spec = validate_calibration(OFFSET_SETS)
    result = calibrate_from_points(spec, _jogged_marks(spec, 4))
    dt_mm, dr_deg = result.error_vs_truth
    bt, br = result.bound_95
    assert dt_mm <= bt and dr_deg <= br, (dt_mm, dr_deg, bt, br)
    assert dt_mm < 1.5 and result.acceptable  # from 10 mm / 2° off
    stored = result.accept()
    np.testing.assert_allclose(stored.T_toolbase_partbase, result.fit.T)


def test_manual_points_are_refused_with_the_reason(tmp_path):
    from server.session.calibration import calibrate_from_points

    spec = validate_calibration(OFFSET_SETS)
    marks = _jogged_marks(spec, 4)
    with pytest.raises(DegenerateCalibrationError, match="2 common point"):
        calibrate_from_points(spec, marks[:2])
    with pytest.raises(DegenerateCalibrationError, match="collinear"):
        calibrate_from_points(spec, np.array([marks[0]] * 3))
    bad = marks.copy()
    bad[2, 1] += 0.3  # the tool arm's A2 read 0.3° off at mark 3 (a tip not on its mark)
    with pytest.raises(CalibrationError, match=r"mark \d is .* mm off the fit .* jog both tips"):
        calibrate_from_points(spec, bad)


def test_points_file_csv_and_toml(tmp_path):
    from server.session.calibration_fit import read_points_file

    spec = validate_calibration(OFFSET_SETS)
    marks = _jogged_marks(spec, 3)
    csv = tmp_path / "marks.csv"
    csv.write_text(
        "# jogged marks\ntool A1,A2,A3,A4,A5,A6,part A1,A2,A3,A4,A5,A6\n"
        + "\n".join(",".join(f"{v:.6f}" for v in row) for row in marks)
        + "\n",
        encoding="utf-8",
    )
    np.testing.assert_allclose(read_points_file(csv), marks, atol=1e-6)
    toml = tmp_path / "marks.toml"
    toml.write_text(
        "".join(
            f"[[point]]\ntool_arm_deg = {r[:6].tolist()}\npart_arm_deg = {r[6:].tolist()}\n"
            for r in marks
        ),
        encoding="utf-8",
    )
    np.testing.assert_allclose(read_points_file(toml), marks, atol=1e-9)
    short = tmp_path / "short.csv"
    short.write_text("1,2,3\n", encoding="utf-8")
    with pytest.raises(ValueError, match="12 expected"):
        read_points_file(short)


def test_cli_points_file_fits_accepts_and_refuses(tmp_path, capsys):
    from server.cli import main

    spec = validate_calibration(OFFSET_SETS)
    marks = _jogged_marks(spec, 4)
    good = tmp_path / "marks.csv"
    good.write_text("\n".join(",".join(f"{v:.6f}" for v in r) for r in marks), encoding="utf-8")
    sets = [
        "--set", "cell.part_arm_base_offset.random_mm=10",
        "--set", "cell.part_arm_base_offset.random_deg=2",
        "--set", "cell.part_arm_base_offset.random_seed=4",
    ]  # fmt: skip
    argv = ["calibrate", "--points", str(good), "--out", str(tmp_path / "a"), "--accept", *sets]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "4 marks" in out and "95 % bound" in out and "accepted" in out
    record = json.loads((tmp_path / "a" / "calibration.json").read_text())
    assert record["status"] == "accepted"
    assert record["translation_error_mm"] <= record["bound_95"]["translation_mm"]
    before = store_path().read_bytes()
    few = tmp_path / "few.csv"
    few.write_text("\n".join(",".join(f"{v:.6f}" for v in r) for r in marks[:2]), encoding="utf-8")
    argv = ["calibrate", "--points", str(few), "--out", str(tmp_path / "b"), "--accept", *sets]
    assert main(argv) == 1
    out = capsys.readouterr().out
    assert "2 common point(s): at least 3" in out and "the previous calibration is kept" in out
    assert store_path().read_bytes() == before


# --- what the bound does to a two-arm task ------------------------------------------------------


def test_the_bound_carried_into_a_two_arm_task():
    import math

    from server.session.calibration_effect import task_effect, task_effects
    from task_library.storage import load

    preset = load("ring_3d_dual")
    eff = task_effect(preset, 0.5, 0.04)
    # the track move: 20 mm/s along x, k_f and K_c from its gains, 20 N the largest setpoint
    track = next(m for m in preset.moves if m.name == "track")
    v_n = 20.0 * math.sin(math.radians(0.04))
    assert eff.speed_mm_s == 20.0 and eff.force_setpoint_n == 20.0
    assert eff.normal_velocity_mm_s == pytest.approx(v_n)
    k_c, k_f = track.gains.compliance_n_mm, track.gains.force_gain_per_s
    assert eff.force_error_n == pytest.approx(k_c * v_n / k_f)
    # without the covariance: the worst alignment, the rotation's lever from the part arm's base
    assert 1.5 < eff.lever_m < 2.0
    assert eff.frame_translation_mm == pytest.approx(0.5 + math.radians(0.04) * eff.lever_m * 1e3)
    assert task_effect(load("disc_single"), 0.5, 0.04) is None  # single arm: no effect
    names = {e.preset for e in task_effects(0.5, 0.04)}
    assert {"ring_3d_dual", "ring_3d_feedforward", "saddle_dual"} <= names
    assert "disc_single" not in names


def test_the_check_before_run_shows_the_calibrations_effect_and_stops_a_poor_one():
    from server.session.precheck import calibration_note
    from task_library.storage import load

    preset = load("ring_3d_dual")
    assert calibration_note(preset) == (None, False)  # nothing accepted for this cell
    T = DEFAULT_LAYOUT.part_arm_base.matrix()
    save_calibration(cell_key(preset.cell), T, {"bound_95": {"translation_mm": 0.6,
                                                            "rotation_deg": 0.04}})  # fmt: skip
    note, too_much = calibration_note(preset)
    assert not too_much and "0.040°" in note and "force error of about 0.009 N" in note
    assert "20 N setpoint" in note
    save_calibration(cell_key(preset.cell), T, {"bound_95": {"translation_mm": 5.0,
                                                            "rotation_deg": 10.0}})  # fmt: skip
    note, too_much = calibration_note(preset)
    assert too_much and "calibrate again" in note
    single = load("disc_single")
    assert calibration_note(single) == (None, False)


def test_the_panel_shows_the_bound_the_flag_and_the_task_effect():
    from web_panels.calibration_panel import result_markdown

    s = {
        "uncertainty": {"translation_std_mm": [0.1] * 3, "rotation_std_deg": [0.002] * 3},
        "xyz_mm": [1900.0, 0.0, 0.0], "rpy_deg": [0.0, 0.0, 180.0],
        "residual_rms_mm": 0.02, "residual_max_mm": 0.03, "acceptable": True, "points": [],
        "bound_95": {"translation_mm": 1.2, "rotation_deg": 0.05},
        "beyond_tolerance": "the 95 % bound 1.20 mm / 0.050° exceeds the two-arm tolerance",
        "estimated": {"compliance_n_mm": 5.45, "payload_kg": 0.72},
        "task_effect": [{"preset": "ring_3d_dual", "frame_translation_mm": 0.4,
                         "frame_rotation_deg": 0.05, "speed_mm_s": 20.0,
                         "normal_velocity_mm_s": 0.017, "force_error_n": 0.011,
                         "force_setpoint_n": 20.0}],
    }  # fmt: skip
    md = result_markdown(s)
    assert "95 % bound: **1.20 mm**, **0.050°**" in md
    assert "flagged before Accept" in md and "5.450 N/mm" in md
    assert "| ring_3d_dual | 0.40 | 0.050 | 20 | 0.017 | 0.011 | 20 |" in md
