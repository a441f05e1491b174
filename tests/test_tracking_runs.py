"""Closed-loop runs of the single-arm presets (issue: task-frame control with contour tracking).

Each run is a real MuJoCo simulation driven through the same code as `duet run` (the CLI entry
point, with `--set` overrides). Figures are those of the tracking phase: from 0.5 s after the
first contact of a tracking move.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from server.cli import main

pytestmark = pytest.mark.slow

F_SET = 20.0


def _run(tmp_path: Path, preset: str, *sets: str, anyway: bool = False) -> tuple[int, dict]:
    """`anyway`: a task the check before Run refuses, run all the same (to see it fail)."""
    out = tmp_path / "out"
    argv = ["run", preset, "--out", str(out), "--quiet"] + ["--anyway"] * anyway
    for s in sets:
        argv += ["--set", s]
    code = main(argv)
    return code, json.loads((out / "metrics.json").read_text())


@pytest.mark.parametrize(
    ("preset", "sets", "orientation_max_deg"),
    [
        # the ideal cell: the tracker alone (the figure this test held before issue 15)
        ("disc_single", ("cell.ideal=true",), 3.0),
        # the realistic default cell (sensor bias/noise, model error): issue 14's 6° bound
        ("disc_single", (), 6.0),
        ("polygon_single", (), 10.0),
    ],
)
def test_tracks_the_whole_rim(tmp_path, capsys, preset, sets, orientation_max_deg):
    code, m = _run(tmp_path, preset, *sets)
    t = m["tracking"]
    # the summary line and the report's table quote the orientation error, RMS and max
    ori = f"{t['orientation_error_rms_deg']:.2f}° / {t['orientation_error_max_deg']:.2f}°"
    assert f"orientation RMS / max {ori}" in capsys.readouterr().out
    report = (tmp_path / "out" / "report.html").read_text()
    assert '<table class="figures">' in report and f"<td>{ori}</td>" in report
    assert code == 0 and m["outcome"] == "completed", m["reason"]
    assert t["coverage"] >= 0.99
    assert t["force_error_rms_n"] <= 0.05 * F_SET
    assert t["force_error_max_n"] <= 0.25 * F_SET
    assert t["contact_ratio"] >= 0.995
    assert t["orientation_error_rms_deg"] <= 2.0
    assert t["orientation_error_max_deg"] <= orientation_max_deg
    assert not m["joint_limits_crossed"]
    assert [mv["name"] for mv in m["moves"]] == ["approach", "track", "retract"]
    assert (tmp_path / "out" / "telemetry.csv").stat().st_size > 0
    assert "<img" in (tmp_path / "out" / "report.html").read_text()


@pytest.mark.parametrize(
    "override",
    [
        "moves.*.gains.compliance_n_mm=2.5",  # controller's compliance model −50 %
        "moves.*.gains.compliance_n_mm=7.5",  # +50 %
        "cell.sensor_noise_n=0.5",
        "cell.friction=0.2",
        "cell.servo_delay_samples=2",  # one extra sample of delay
    ],
)
def test_robust_to_model_errors_noise_friction_and_delay(tmp_path, override):
    code, m = _run(tmp_path, "disc_single", override)
    assert code == 0 and m["completed"], m["reason"]
    assert m["tracking"]["force_error_rms_n"] <= 0.10 * F_SET
    assert m["tracking"]["measured_force_error_rms_n"] <= 0.10 * F_SET
    assert m["tracking"]["coverage"] >= 0.99


# On top of the realistic cell's own errors (sensor bias/drift/noise, +10 % spring, +1 sample
# and +2 ms of servo delay and lag, unlisted tool mass, encoder offsets): the controller's
# compliance model off by −50 % or +50 %, 3× the sensor's imperfections, twice the friction and
# one more sample of delay, all at once.
HARSH = ("cell.sensor.scale=3", "cell.friction=0.2", "cell.servo_delay_samples=2")


@pytest.mark.parametrize(
    ("preset", "compliance_n_mm", "limit", "min_coverage"),
    [
        # the curvature-aware tracker trades force for orientation when the compliance model is
        # at half the plant's: force error RMS 7.6 % (measured here; 2.6 % with the integral
        # feed-forward), orientation error max 5.2° (12.1° with the integral)
        ("ring_3d_dual", 2.5, 0.08, 0.98),
        ("ring_3d_dual", 7.5, 0.05, 0.98),
        # the part arm turns the part on its own (open loop) for a set time; measured here:
        # coverage 0.987 on the default cell, 0.941 in this harsh case (force error 2.6 %)
        ("ring_3d_feedforward", 2.5, 0.05, 0.92),
        ("deburr_dual", 2.5, 0.10, 0.98),
    ],
)
def test_two_arm_presets_are_robust_to_model_errors_noise_bias_friction_and_delay(
    tmp_path, preset, compliance_n_mm, limit, min_coverage
):
    code, m = _run(tmp_path, preset, *HARSH, f"moves.*.gains.compliance_n_mm={compliance_n_mm}")
    t = m["tracking"]
    assert code == 0 and m["completed"], m["reason"]
    assert t["coverage"] >= min_coverage
    assert t["force_error_rms_n"] <= limit * t["force_setpoint_n"]
    assert t["measured_force_error_rms_n"] <= limit * t["force_setpoint_n"]
    for arm in ("tool_arm", "part_arm"):
        assert m["arms"][arm]["min_clearance_mm"] >= 5.0
    if "deburring" in m:
        d = m["deburring"]
        assert d["cutting_force_rms_error_n"] <= 0.10 * d["cutting_force_setpoint_n"]


def test_force_limit_below_the_setpoint_stops_in_a_controlled_way(tmp_path):
    code, m = _run(tmp_path, "disc_single", "moves.track.limits.max_force_n=15", anyway=True)
    assert code == 1
    assert m["outcome"] == "force_limit" and not m["completed"]
    assert m["moves"][-1]["name"] == "track"
    assert not m["joint_limits_crossed"]
    tel = np.genfromtxt(tmp_path / "out" / "telemetry.csv", delimiter=",", names=True)
    # after the stop the arm comes to rest: the last commands are zero
    last = np.array([tel[f"qd_cmd_rad_s_{i}"][-10:] for i in range(12)])
    assert np.abs(last).max() == 0.0
    assert tel["contact_force_true_n"].max() < 2 * F_SET


def test_no_contact_ends_the_approach_with_timeout(tmp_path):
    """Approaching away from the part never touches it: a named outcome, not a hang."""
    code, m = _run(tmp_path, "disc_single", "moves.approach.directions.y.velocity_mm_s=-10",
                   "moves.approach.max_duration_s=1")  # fmt: skip
    assert code == 1 and m["outcome"] == "timeout"


BAD_PRESETS = {
    "unknown_field": ("colour = 'red'\n", "colour", "unknown field"),
    "both_set": ("", "moves.1.directions.y", "exactly one"),
    "negative_stiffness": ("", "cell.compliance_n_mm", "greater than 0"),
    "nan": ("", "moves.1.directions.y.force_n", "finite"),
    "unknown_workpiece": ("", "cell.workpiece", "disc"),
    "start_inside_part": ("", "start.tool_in_workpiece", "inside it"),  # would tare in contact
}


def _bad_toml(kind: str) -> str:
    text = (Path(__file__).parents[1] / "task_library/presets/disc_single.toml").read_text()
    if kind == "unknown_field":
        return BAD_PRESETS[kind][0] + text
    if kind == "both_set":
        return text.replace("y = { force_n = 20.0 }", "y = { force_n = 20.0, velocity_mm_s = 3.0 }")
    if kind == "negative_stiffness":
        return text.replace("compliance_n_mm = 5.0", "compliance_n_mm = -5.0")
    if kind == "nan":
        return text.replace("y = { force_n = 20.0 }", "y = { force_n = nan }")
    if kind == "start_inside_part":
        return text.replace("xyz_mm = [-115.0, 0.0, 15.0]", "xyz_mm = [-103.0, 0.0, 15.0]")
    return text.replace('workpiece = "disc"', 'workpiece = "teapot"')


@pytest.mark.parametrize("kind", list(BAD_PRESETS))
def test_invalid_presets_exit_2_with_a_clear_message_and_leave_nothing(tmp_path, capsys, kind):
    path = tmp_path / f"{kind}.toml"
    path.write_text(_bad_toml(kind))
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    _, field, words = BAD_PRESETS[kind]
    assert code == 2
    assert field in err and words in err, err
    assert not out.exists()


def _trefoil_stl(path: Path) -> None:
    """A user's part: an extruded outline r(θ) = 100 mm·(1 + 0.12 cos 3θ), convex lobes joined by
    concave stretches (radius ≥ 0.39 m there), as an STL — imported through V-HACD."""
    import trimesh

    n, h = 720, 0.03
    th = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    r = 0.1 * (1.0 + 0.12 * np.cos(3.0 * th))
    ring = np.column_stack([r * np.cos(th), r * np.sin(th)])
    V = np.vstack([[0, 0, 0], [0, 0, h], np.column_stack([ring, np.zeros(n)]),
                   np.column_stack([ring, np.full(n, h)])])  # fmt: skip
    b, t = 2 + np.arange(n), 2 + n + np.arange(n)
    b1, t1 = np.roll(b, -1), np.roll(t, -1)
    F = np.vstack([np.column_stack([np.zeros(n, int), b1, b]),
                   np.column_stack([np.ones(n, int), t, t1]),
                   np.column_stack([b, b1, t1]), np.column_stack([b, t1, t])])  # fmt: skip
    trimesh.Trimesh(V, F).export(path)


def test_tracks_a_users_concave_mesh(tmp_path, monkeypatch):
    """Nothing in the controller knows this part: the disc preset, pointed at an imported mesh."""
    monkeypatch.setenv("HOME", str(tmp_path))  # the decomposition cache goes to a fresh folder
    _trefoil_stl(tmp_path / "trefoil.stl")
    text = (Path(__file__).parents[1] / "task_library/presets/disc_single.toml").read_text()
    # the import centres the bounding box: the rim at θ = 180° is at x = −100 mm
    text = text.replace('workpiece = "disc"', 'workpiece = "trefoil.stl"')
    (tmp_path / "trefoil.toml").write_text(text)
    code, m = _run(tmp_path, str(tmp_path / "trefoil.toml"))
    t = m["tracking"]
    assert code == 0 and m["completed"], m["reason"]
    assert t["contact_ratio"] >= 0.995
    # V-HACD's convex pieces meet at shallow edges (≤ 1.9 mm from the true surface): the force
    # error is larger than on an exact part, still well within 10 % RMS
    assert t["force_error_rms_n"] <= 0.10 * F_SET


def test_losing_contact_ends_the_move_in_a_controlled_stop(tmp_path):
    # a force setpoint pulling away from the rim: the tool leaves the part during `track`
    code, m = _run(tmp_path, "disc_single", "moves.track.directions.y.force_n=-5", anyway=True)
    assert code == 1 and m["outcome"] == "contact_lost", m["reason"]
    assert m["moves"][-1]["name"] == "track"
    tel = np.genfromtxt(tmp_path / "out" / "telemetry.csv", delimiter=",", names=True)
    last = np.array([tel[f"qd_cmd_rad_s_{j}"][-1] for j in range(12)])
    assert np.all(last == 0.0)  # the arms were brought to a stop, not left moving
    assert not m["joint_limits_crossed"]


def test_an_unreachable_start_is_a_named_outcome_not_a_crash(tmp_path):
    far = "start.tool_in_workpiece.xyz_mm=[-3000, 0, 15]"
    refused = tmp_path / "refused"
    assert main(["run", "disc_single", "--set", far, "--out", str(refused), "--quiet"]) == 1
    assert not refused.exists()  # refused before anything ran
    code, m = _run(tmp_path, "disc_single", far, anyway=True)
    assert code == 1 and m["outcome"] == "unreachable" and not m["completed"]
    assert "start pose" in m["reason"]


def test_the_contact_point_estimate_is_the_plants_ball_centre_but_for_the_weights_sag():
    """The integral feed-forward's contact point (tool point − F / K_c, the deflection
    low-passed) against the plant's ball centre, on the ideal cell in steady tracking of
    `ring_3d_dual` with the integral tracker: they differ by
    the payload's sag on the compliance, m·g/K_c, which the estimate leaves out
    (`tracking.ContactPointFilter` says why), and by nothing else."""
    from server.session.loop import Session
    from server.session.setup import prepare
    from task_library.overrides import apply_overrides
    from task_library.storage import load

    sets = ["cell.ideal=true", "moves.track.tracking.curvature_model=false"]  # the integral's
    s = Session(prepare(apply_overrides(load("ring_3d_dual"), sets)))
    ctl, cell = s.run.controller, s.run.cell
    mass = ctl.estimator.mass_kg
    s.begin()
    true_f, errs = None, []
    while not s.state.done:
        s.step()
        r = ctl.last_report
        if r is None or ctl.tracker is None or not r.contact:
            true_f = None
            continue
        # the controller's estimate was formed from the reading before the step: compare it
        # with the ball where that reading was taken (the truth one period earlier)
        tr = cell.truth()
        T = tr.T_world_workpiece
        true_wp = (tr.tool_point_world_m - T[:3, 3]) @ T[:3, :3]
        if true_f is None:
            true_f = true_wp
        T_wp = ctl.kin.pose("workpiece")
        assert not ctl.contact_point.filter_tool_point  # the integral feed-forward's point
        est = np.array(ctl.contact_point.point_wp_m)
        # the left-out sag: the ball hangs m g c below where F / K_c puts it (workpiece axes)
        sag_wp = mass * ctl.move.compliance_m_n * (T_wp[:3, :3].T @ np.array([0.0, 0.0, -9.81]))
        est_minus, true_f = est - true_f + sag_wp, true_wp
        if ctl.progress.time_s > 1.0:
            R_task_wp = r.R_world_task.T @ T[:3, :3]  # workpiece → task axes
            errs.append(R_task_wp @ est_minus)
    e = np.array(errs)
    assert len(e) > 1000
    mean = np.abs(e.mean(axis=0))
    assert mean.max() < 1e-4, f"estimate − ball centre, task axes: {e.mean(axis=0) * 1e3} mm"
