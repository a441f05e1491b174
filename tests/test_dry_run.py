"""The check before Run covers the whole task: the dry run along the part (issue 28 item 1).

`duet check PRESET` prints each problem in one line and exits 1 when Run would be refused,
`duet run` refuses with the same lines; the dry run's first failure is where the real run of the
same task stops.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from scenes.workpieces import build_workpiece
from server.cli import main
from server.session.precheck import check_preset
from task_library.overrides import apply_overrides
from task_library.storage import load

RING_R_M = 0.05  # ring_3d's cylinder radius: the seam's length is 2π r


def _check(capsys, *argv: str) -> tuple[int, list[str], str]:
    code = main(["check", *argv])
    out = capsys.readouterr()
    return code, [ln for ln in out.out.splitlines() if ln], out.err


def test_a_shipped_task_that_runs_passes(capsys):
    code, lines, err = _check(capsys, "ring_3d_dual")
    assert code == 0, lines
    assert lines == ["ring_3d_dual: ✓ checked (Run would start)"]
    assert "dry run: " in err and "fails" not in err  # the figures: samples, length, time


def test_one_arm_cannot_finish_the_3d_ring_flagged_with_the_place(capsys):
    """The thesis's headline: the tool arm alone cannot go round the ring. Flagged before Run
    with the check, the joint and the place."""
    code, lines, _err = _check(capsys, "ring_3d_single")
    assert code == 1
    assert len(lines) == 1, lines
    line = lines[0]
    assert line.startswith("moves.1.stop.distance_mm: ")  # the field that shortens the pass
    assert "joint limit" in line and "tool_arm/A5" in line
    assert "mm on the part" in line and "moves.1.stop.distance_mm" in line  # where, and a fix
    found = check_preset(load("ring_3d_single"))
    d = found.dry_run
    assert d is not None and d.first is not None
    assert d.first.check == "joint_limit" and d.first.value < d.first.limit == 0.01
    assert 0.3 < d.first.travel_m / (2 * np.pi * RING_R_M) < 0.8  # part-way round
    assert np.linalg.norm(found.place_wp_m[:2]) == pytest.approx(RING_R_M, abs=1e-3)  # on the seam
    assert found.problems == (d.first.line,)


def test_the_dry_run_is_deterministic_and_records_every_sample():
    a, b = (check_preset(load("ring_3d_single")).dry_run for _ in range(2))
    n = len(a.travel_m)
    assert n > 50 and a.points_wp_m.shape == (n, 3)
    for name in ("travel_m", "joint_margin", "manipulability", "sigma_min", "reach_error_m"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert set(a.clearance_m) >= {"tool_arm_to_part_arm", "tool_arm_to_workpiece"}
    assert all(len(v) == n for v in a.clearance_m.values())
    # the samples before the failure keep the margin; after it the arm is past the stop
    k = a.first.index
    assert a.joint_margin[:k].min() >= 0.01 > a.joint_margin[k]


def test_duet_run_refuses_with_the_same_lines(capsys, tmp_path):
    _code, lines, _ = _check(capsys, "ring_3d_single")
    code = main(["run", "ring_3d_single", "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1
    assert lines[0] in err.splitlines()
    assert not (tmp_path / "out" / "metrics.json").exists()  # nothing ran


def _long_wall_task(tmp_path):
    """A click in the middle of a 0.8 m wall's face on the table: the proposed closed loop
    (written as a preset file)."""
    from scenes.arms import TOOLS
    from task_library.proposal import propose_contour_task, taught_frame
    from task_library.storage import to_toml

    wp = build_workpiece("wall", length_m=0.8)
    k = len(wp.seam.points_m) // 2
    C = taught_frame(wp.seam.points_m[k], wp.seam.normals[k])
    preset = propose_contour_task(
        name="wall_long", workpiece="wall", workpiece_params={"length_m": 0.8}, holder="table",
        tip_radius_m=TOOLS["stylus"].tip_radius_m, T_wp_taught=C,
    ).preset  # fmt: skip
    path = tmp_path / "wall_long.toml"
    path.write_text(to_toml(preset), encoding="utf-8")
    return preset, path


def test_a_proposed_closed_loop_round_a_long_wall_is_flagged_at_the_wall_end(capsys, tmp_path):
    """The proposed closed loop round a 0.8 m wall: the tool would go along the face, round
    the wall's end and along its back. The dry run walks the wall's section loop (its seam is
    the face only) and fails at the end of the face."""
    preset, path = _long_wall_task(tmp_path)
    code, lines, _ = _check(capsys, str(path))
    assert code == 1
    assert any("the dry run of move 2 (track) fails" in ln for ln in lines), lines
    d = check_preset(preset).dry_run
    assert d.pass_length_m > 1.5  # round the wall, not the face's 0.4 m
    assert d.first.check in ("singularity", "reach", "joint_limit", "clearance")
    assert abs(d.first.point_wp_m[1]) > 0.35  # at the wall's end, not at the click


def test_a_shorter_pass_that_the_line_offers_passes(capsys):
    """The fix the line names (stop the pass short of the failure) gives a task the check
    passes."""
    d = check_preset(load("ring_3d_single")).dry_run
    shorter = round((d.first.travel_m - 0.01) * 1000.0)
    code, lines, _ = _check(
        capsys, "ring_3d_single", "--set", f"moves.1.stop.distance_mm={shorter}"
    )
    assert code == 0, lines


@pytest.mark.slow
def test_the_real_run_stops_where_the_dry_run_said(tmp_path, capsys):
    """The dry run's verdict against the real run of the same task (run all the same):
    ring_3d_single ends at the same joint's limit, within a few per cent of the ring of where
    the dry run flagged it."""
    d = check_preset(load("ring_3d_single")).dry_run
    out = tmp_path / "out"
    code = main(["run", "ring_3d_single", "--anyway", "--out", str(out), "--quiet"])
    capsys.readouterr()
    m = json.loads((out / "metrics.json").read_text())
    assert code == 1 and m["outcome"] == d.first.check == "joint_limit"
    assert "tool_arm/A5" in m["reason"] and "tool_arm/A5" in d.first.line
    reached = m["tracking"]["coverage"] * 2 * np.pi * RING_R_M
    assert reached == pytest.approx(d.first.travel_m, abs=0.05 * 2 * np.pi * RING_R_M)


@pytest.mark.slow
def test_the_real_run_round_the_long_wall_stops_where_the_dry_run_said(tmp_path, capsys):
    """The wall's closed loop run all the same: it stops at a singularity at the wall's end,
    near the place the dry run flagged (measured: flagged at (20, −400, 20) mm, stopped at
    (28, −405, 17) mm)."""
    preset, path = _long_wall_task(tmp_path)
    d = check_preset(preset).dry_run
    out = tmp_path / "out"
    code = main(["run", str(path), "--anyway", "--out", str(out), "--quiet"])
    capsys.readouterr()
    m = json.loads((out / "metrics.json").read_text())
    assert code == 1 and m["outcome"] == d.first.check == "singularity"
    tel = np.genfromtxt(out / "telemetry.csv", delimiter=",", names=True)
    last = tel[-1]
    T = np.array([last[f"T_world_workpiece_true_{i}"] for i in range(12)])
    p_world = np.array([last[f"tool_point_true_world_m_{i}"] for i in range(3)])
    p_wp = T[:9].reshape(3, 3).T @ (p_world - T[9:])
    assert np.linalg.norm(p_wp - d.first.point_wp_m) < 0.02  # within 20 mm of the flagged place


def test_the_fixes_offered_for_the_long_wall_pass_the_check(tmp_path):
    """The proposal's own choices, made again: the part turned on the table (the first turn
    the whole check passes), and the shorter pass."""
    from server.session.fixes import offer_fixes

    preset, _path = _long_wall_task(tmp_path)
    first = check_preset(preset).dry_run.first
    fixes = offer_fixes(preset, first)
    assert len(fixes) == 2
    turn, shorter = fixes
    assert turn.overrides[0].startswith("cell.workpiece_pose.rpy_deg=")
    assert shorter.overrides == (f"moves.1.stop.distance_mm={round(first.travel_m * 1e3 - 10)}",)
    for fix in fixes:
        assert not check_preset(apply_overrides(preset, list(fix.overrides))).problems, fix
    assert offer_fixes(preset, first) == fixes  # the same offer every time


@pytest.mark.slow
def test_the_task_offered_instead_completes(tmp_path, capsys):
    """The long wall turned as the check offers: the real run goes all the way round
    (measured: completed in 96.5 s simulated)."""
    from server.session.fixes import offer_fixes

    preset, path = _long_wall_task(tmp_path)
    turn = offer_fixes(preset, check_preset(preset).dry_run.first)[0]
    out = tmp_path / "out"
    argv = ["run", str(path), "--out", str(out), "--quiet"]
    for o in turn.overrides:
        argv += ["--set", o]
    code = main(argv)  # not refused: the offered task passes the check
    capsys.readouterr()
    m = json.loads((out / "metrics.json").read_text())
    assert code == 0 and m["completed"], m["reason"]
    assert [mv["outcome"] for mv in m["moves"]] == ["completed"] * 3


def test_where_the_collision_model_is_off_the_path_is_flagged_there():
    """A star whose collision model is its convex hull (the valleys bridged, up to 4 mm off):
    started on a lobe's tip, where the hull is exact, the walk is flagged where the hull first
    stands off the real surface by more than the bound (what tracking tolerates, 0.1 mm) — the
    collision model named before any clearance to the hull (which is not the part)."""
    import dataclasses

    from scenes.arms import TOOLS
    from scenes.collision import collision_error_bound, distance_to_collision_surface
    from server.session.dry_run import dry_run
    from server.session.plant_config import cell_config, controller_model
    from server.session.setup import start_configuration
    from task_library.proposal import propose_contour_task, taught_frame

    star = build_workpiece("star")
    hull = star.mesh.convex_hull
    err = distance_to_collision_surface(star.seam.points_m, (hull,))
    off = dataclasses.replace(star, collision_pieces=(hull,), collision_error_max_m=err.max())
    k = int(np.argmin(err))  # a lobe's tip
    C = taught_frame(star.seam.points_m[k], star.seam.normals[k])
    bound, _ = collision_error_bound(TOOLS["stylus"].tip_radius_m, "stylus")
    assert bound == pytest.approx(1e-4)
    preset = propose_contour_task(
        name="star_hull", workpiece="star", holder="table",
        tip_radius_m=TOOLS["stylus"].tip_radius_m, T_wp_taught=C,
    ).preset  # fmt: skip
    kin = controller_model(preset, cell_config(preset, off))
    q, ok, _ = start_configuration(preset, kin)
    d = dry_run(preset, off, kin, q)
    assert ok and d.first is not None and d.first.check == "collision_model"
    assert d.first.field == "cell.workpiece" and d.first.line.startswith("cell.workpiece: ")
    assert d.first.value > bound == d.first.limit
    i = d.first.index
    assert d.collision_error_m[:i].max() <= bound < d.collision_error_m[i]
    (here,) = distance_to_collision_surface(d.first.point_wp_m[None, :], (hull,))
    assert here == pytest.approx(d.first.value, abs=1e-6)


@pytest.mark.slow
def test_the_dry_runs_arm_clearance_is_the_real_runs(tmp_path, capsys):
    """A click on an ellipse held by the part arm: the arms pass close to each other on the
    way round. The dry run's closest tool-arm-to-part-arm clearance is the real run's
    (measured: 14.4 mm against 14.0 mm)."""
    from scenes.arms import TOOLS
    from task_library.proposal import propose_contour_task, taught_frame
    from task_library.storage import to_toml

    wp = build_workpiece("ellipse")
    C = taught_frame(wp.seam.points_m[0], wp.seam.normals[0])
    preset = propose_contour_task(
        name="ellipse_held", workpiece="ellipse", holder="part_arm",
        tip_radius_m=TOOLS["stylus"].tip_radius_m, T_wp_taught=C,
    ).preset  # fmt: skip
    d = check_preset(preset).dry_run
    assert d.first is None
    dry_mm = float(d.clearance_m["tool_arm_to_part_arm"].min()) * 1e3
    assert dry_mm < 30.0  # close: the contact margin (50 mm) does not cap it
    path = tmp_path / "ellipse_held.toml"
    path.write_text(to_toml(preset), encoding="utf-8")
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"]
    assert m["clearance"]["tool_arm_to_part_arm_mm"] == pytest.approx(dry_mm, abs=2.0)


def test_duet_check_names_every_problem_of_the_check_in_one_line_each(capsys, tmp_path):
    """Not only the dry run: a force gain the physics cannot use is a problem line too (exit
    1), and `duet run` refuses it with that line."""
    sets = ("--set", "moves.track.gains.force_gain_per_s=0.001")
    code, lines, _ = _check(capsys, "disc_single", *sets)
    assert code == 1
    assert len(lines) == 1 and lines[0].startswith("moves.1.gains.force_gain_per_s: ")
    out = tmp_path / "out"
    assert main(["run", "disc_single", *sets, "--out", str(out), "--quiet"]) == 1
    assert lines[0] in capsys.readouterr().err.splitlines()
    assert not out.exists()


def _sine_wall_to_its_end(seed: int):
    from server.session.generality import OpenWallCase, open_wall_case_preset
    from task_library.schema import Preset

    data, _k0, _k1 = open_wall_case_preset(OpenWallCase("sinusoidal", seed, 20.0), "contour_end")
    return Preset.model_validate(data)


@pytest.mark.parametrize(("seed", "flagged"), [(0, True), (3, False)])
def test_an_open_pass_to_the_contours_end_is_walked_to_the_parts_edge(seed, flagged):
    """The benchmark's sinusoidal wall run to its end (`stop.contour_end_after_mm`): the seam
    stops 20 mm short of the wall's edge, the tool does not. Towards −y (seed 0) the edge is
    beyond the tool arm's reach: flagged singularity there; towards +y (seed 3) it passes."""
    d = check_preset(_sine_wall_to_its_end(seed)).dry_run
    assert abs(d.points_wp_m[-1, 1]) > 0.39  # walked past the seam's end (|y| = 0.38 m)
    assert (d.first is not None) == flagged
    if flagged:
        assert d.first.check == "singularity" and abs(d.first.point_wp_m[1]) > 0.39


@pytest.mark.slow
def test_the_real_run_to_the_sine_walls_end_is_singular_as_flagged():
    from server.session.runner import run_preset

    m, _ = run_preset(_sine_wall_to_its_end(0))
    assert m["outcome"] == "singularity"
