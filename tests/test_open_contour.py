"""Open contours from a click (issue 27, item 1): the proposal's contour kind, direction and end,
the stops that end an open contour (`past_plane`, `contour_end_after_mm`), and runs on the
straight, curved and sinusoidal walls.

The figures on the realistic cell at 20 and 50 mm/s are printed by
`benchmarks/bench_generality.py --open-walls` (`server.session.generality.OPEN_WALL_CASES`).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from scenes.families import min_radius_m
from scenes.workpieces import build_workpiece
from server.control.move import compile_move, corner_axis
from server.control.stop_conditions import (
    CORNER_TURN_RAD,
    ENDED_TURNED,
    ContourEnd,
    MoveProgress,
    PastPlane,
    check_stop,
    compile_stop,
    contour_end_due,
    corner_turn_into,
    is_met,
)
from server.session.generality import open_wall_case_preset, run_open_wall_case
from server.session.runner import run_preset
from task_library.proposal import (
    CONTOUR_END_MIN_MM,
    OpenEnd,
    ProposalError,
    propose_contour_task,
    taught_frame,
)
from task_library.schema import StopSpec
from task_library.storage import PresetError, validate

DT = 0.004


# --- the walls ----------------------------------------------------------------------------


def test_the_sinusoidal_wall_is_the_public_benchmark_wall():
    wp = build_workpiece("sine_wall")
    lo, hi = wp.mesh.bounds
    assert hi[1] - lo[1] == pytest.approx(0.8)
    face_x = -wp.seam.points_m[:, 0]  # the face x = −g(y): ±0.1 m
    assert face_x.max() == pytest.approx(0.1, abs=1e-4) and face_x.min() == pytest.approx(
        -0.1, abs=1e-4
    )
    t = wp.seam.tangents
    slope = np.degrees(np.arctan2(np.abs(t[:, 0]), np.abs(t[:, 1])))
    assert slope.max() == pytest.approx(57.5, abs=0.1)
    assert min_radius_m(wp.seam) == pytest.approx(0.0405, abs=0.0005)
    assert wp.collision_error_max_m < 1e-4  # exact prisms


def test_a_straight_and_a_curved_wall():
    straight = build_workpiece("sine_wall", amplitude_m=0.0, length_m=0.4)
    assert np.allclose(straight.seam.normals, [-1.0, 0.0, 0.0])
    arc = build_workpiece("arc_wall", radius_m=0.3)
    assert min_radius_m(arc.seam) == pytest.approx(0.3, rel=1e-3)


# --- the stops ------------------------------------------------------------------------------


def test_past_plane_is_met_beyond_the_plane_near_its_point():
    cond = PastPlane((0.1, 0.0, 0.0), (1.0, 0.0, 0.0), 0.03)
    kw = {"force_n": 20.0, "contact": True, "progress": MoveProgress()}
    assert not is_met(cond, p_task_wp=(0.099, 0.005, 0.0), **kw)
    assert is_met(cond, p_task_wp=(0.101, 0.005, 0.0), **kw)
    assert not is_met(cond, p_task_wp=(0.101, 0.05, 0.0), **kw)  # far from the end point
    rule = compile_stop(StopSpec(past_plane={"point_mm": (100, 0, 0), "normal": (2, 0, 0)}), 10.0)
    assert rule.conditions == (PastPlane((0.1, 0.0, 0.0), (1.0, 0.0, 0.0), 0.03),)
    out = check_stop(
        rule, force_n=20.0, contact=True, progress=MoveProgress(), p_task_wp=(0.11, 0, 0), dt=DT
    )
    assert tuple(out) == ("completed", "past the end point")


def test_contact_lost_is_the_contours_end_only_after_the_travel():
    rule = compile_stop(StopSpec(contour_end_after_mm=10.0), 60.0, (0.0, 1.0, 0.0))
    assert rule.conditions == (ContourEnd(0.01, (0.0, 1.0, 0.0)),)
    early = MoveProgress(distance_m=0.004)
    assert not contour_end_due(rule.kinds, rule.values, early.state)  # at the start: a loss
    assert not early.contour_ended
    late = MoveProgress(distance_m=0.2375)
    assert contour_end_due(rule.kinds, rule.values, late.state)
    out = check_stop(rule, force_n=0.0, contact=False, progress=late, p_task_wp=None, dt=DT)
    assert tuple(out) == ("completed", "the contour ended (contact lost after 238 mm)")


def test_a_corner_that_turns_away_is_the_contours_end():
    """The leaky turn about the corner axis: a 90° corner taken round by a 5 mm ball (7.9 mm of
    travel) passes the threshold; the sinusoidal wall's 40.5 mm radius and a turn towards the
    tool (concave) do not."""
    rule = compile_stop(StopSpec(contour_end_after_mm=10.0), 60.0, (0.0, 1.0, 0.0))

    def turn_over(radius_m: float, angle_rad: float, sign: float = 1.0) -> MoveProgress:
        pr = MoveProgress(distance_m=0.05)
        v = 0.02
        w = np.array([0.0, sign * v / radius_m, 0.0])
        for _ in range(round(angle_rad * radius_m / v / DT)):
            corner_turn_into(rule.kinds, rule.geometry, pr.state, w, v, DT)
        return pr

    corner = turn_over(0.005, math.pi / 2)
    assert corner.recent_turn_rad > CORNER_TURN_RAD
    out = check_stop(rule, force_n=20.0, contact=True, progress=corner, p_task_wp=None, dt=DT)
    assert out.outcome == "completed" and corner.state[8] == ENDED_TURNED
    assert (
        out.reason
        == "the contour ended (it turned away by more than 45° within 10 mm, after 50 mm)"
    )
    for pr in (turn_over(0.0405, math.radians(115.0)), turn_over(0.005, math.pi / 2, -1.0)):
        assert pr.recent_turn_rad < math.radians(15.0)
        out = check_stop(rule, force_n=20.0, contact=True, progress=pr, p_task_wp=None, dt=DT)
        assert out.outcome is None


def test_the_corner_axis_is_the_tangent_across_the_push():
    sp = np.array([0.02, 0.0, -20.0, 0, 0, 0])  # x at 20 mm/s, z pushing along −z
    mask = np.array([False, False, True, False, False, False])
    assert corner_axis(mask, sp) == (0.0, 1.0, 0.0)
    sp2 = np.array([0.02, 20.0, 0.0, 0, 0, 0])  # the generality presets: x travel, y push
    assert corner_axis(np.array([False, True, False] + [False] * 3), sp2) == (0.0, 0.0, 1.0)


def test_the_contours_end_needs_the_contact_watch():
    p = _proposal("sine_wall", {"amplitude_m": 0.0, "length_m": 0.4}, 300, OpenEnd("contour_end"))
    d = p.preset.model_dump(mode="json", exclude_none=True)
    assert d["moves"][1]["stop"] == {"combine": "any", "closed_loop": False, "contact_lost": False,
                                     "contour_end_after_mm": CONTOUR_END_MIN_MM}  # fmt: skip
    d["moves"][1]["require_contact"] = False
    with pytest.raises(PresetError, match="require_contact"):
        validate(d)


# --- the proposal ---------------------------------------------------------------------------


def _proposal(name, params, k, end, direction=1, speed=20.0, holder="table"):
    seam = build_workpiece(name, **params).seam
    return propose_contour_task(
        name="t", workpiece=name, workpiece_params=params, holder=holder, tip_radius_m=0.005,
        T_wp_taught=taught_frame(seam.points_m[k], seam.normals[k]), speed_mm_s=speed,
        contour="open", direction=direction, end=end,
    )  # fmt: skip


def test_a_closed_contour_keeps_the_loop_stop():
    C = taught_frame(np.array([-0.1, 0.0, 0.015]), np.array([-1.0, 0.0, 0.0]))
    p = propose_contour_task(
        name="t", workpiece="disc", holder="table", tip_radius_m=0.005, T_wp_taught=C
    )
    assert p.preset.moves[1].stop.closed_loop
    with pytest.raises(ProposalError, match="closed contour"):
        propose_contour_task(
            name="t", workpiece="disc", holder="table", tip_radius_m=0.005, T_wp_taught=C,
            end=OpenEnd("distance", distance_mm=50.0),
        )  # fmt: skip


@pytest.mark.parametrize("holder", ["table", "part_arm"])
def test_the_direction_turns_the_frame_half_a_turn_about_the_normal(holder):
    wall = {"amplitude_m": 0.0, "length_m": 0.4}
    fwd = _proposal("sine_wall", wall, 300, OpenEnd("distance", distance_mm=50.0), holder=holder)
    back = _proposal(
        "sine_wall", wall, 300, OpenEnd("distance", distance_mm=50.0), -1, holder=holder
    )
    Cf, Cb = fwd.T_wp_taught, back.T_wp_taught
    np.testing.assert_allclose(Cb[:3, 0], -Cf[:3, 0], atol=1e-12)  # travel reversed
    np.testing.assert_allclose(Cb[:3, 2], Cf[:3, 2], atol=1e-12)  # z: the normal, as clicked
    assert np.linalg.det(Cb[:3, :3]) == pytest.approx(1.0)
    for p in (fwd, back):  # the tool's axis: down on the table, into the wall on the part arm
        from scenes.rotations import rpy_deg_to_matrix

        R = rpy_deg_to_matrix(p.preset.start.tool_in_workpiece.rpy_deg)
        want = [0, 0, -1] if holder == "table" else -Cf[:3, 2]
        np.testing.assert_allclose(R[:, 2], want, atol=1e-9)
        track = compile_move(p.preset.moves[1])
        assert track.setpoint[0] > 0  # travel is +x of the frame either way


def test_an_end_point_gives_the_plane_square_to_the_travel_there():
    seam = build_workpiece("arc_wall").seam
    p = _proposal("arc_wall", {}, 500, OpenEnd("point", point_wp_m=tuple(seam.points_m[300]),
                                                normal_wp=tuple(seam.normals[300])))  # fmt: skip
    plane = p.preset.moves[1].stop.past_plane
    np.testing.assert_allclose(np.array(plane.point_mm) / 1000, seam.points_m[300], atol=1e-6)
    # the seam runs +y; the frame's travel (direction +1) runs the other way: so does the plane
    np.testing.assert_allclose(plane.normal, -seam.tangents[300], atol=1e-6)
    with pytest.raises(ProposalError, match="behind the start"):
        _proposal("arc_wall", {}, 300, OpenEnd("point", point_wp_m=tuple(seam.points_m[500]),
                                               normal_wp=tuple(seam.normals[500])))  # fmt: skip
    with pytest.raises(ProposalError, match="further along"):
        _proposal("arc_wall", {}, 300, OpenEnd("point", point_wp_m=tuple(seam.points_m[295]),
                                               normal_wp=tuple(seam.normals[295])))  # fmt: skip
    with pytest.raises(ProposalError, match="needs an end"):
        _proposal("arc_wall", {}, 300, None)


# --- runs ------------------------------------------------------------------------------------


@pytest.mark.slow  # a closed-loop run
def test_a_straight_wall_run_to_its_end_completes_with_the_reason():
    """Clicked 60 mm before the −y end of a straight 400 mm wall, tracked to the contour's end:
    the tool goes round the wall's end corner until the frame has turned away by 45°, and the
    move ends `completed` saying so, having covered the whole stretch to the end."""
    row = run_open_wall_case(("straight", 0, 20.0), "contour_end")
    assert row["outcome"] == "completed", row
    assert row["track_reason"].startswith("the contour ended (it turned away"), row
    assert row["stretch_coverage"] >= 0.99
    assert row["force_error_rms"] <= 0.05 and row["orientation_error_max_deg"] <= 6.0, row


@pytest.mark.slow  # a closed-loop run
def test_contact_lost_at_the_start_is_still_a_failure():
    """The same task with its force pulling away from the wall (the tool leaves it within the
    first millimetre): `contact_lost`, not a contour's end."""
    d = open_wall_case_preset(("straight", 0, 20.0), "contour_end")[0]
    d["moves"][1]["directions"]["z"]["force_n"] = 20.0
    m, _ = run_preset(validate(d))
    assert m["outcome"] == "contact_lost", m["moves"]
    assert m["moves"][1]["outcome"] == "contact_lost"


# measured by `benchmarks/bench_generality.py --open-walls` (docs/generality.md quotes them):
# the sinusoidal benchmark wall, seed 0 (a click at a trough, ended by a second click 200 mm
# on) and seed 5 (run to the wall's +y end), realistic cell
SINE_LOCK = {
    (0, 20.0, "point"): (0.99744, 0.004568, 0.1894, 0.9786, "past the end point"),
    (5, 50.0, "contour_end"): (
        1.0,
        0.012967,
        1.0834,
        1.9655,
        "the contour ended (contact lost after 85 mm)",
    ),
}


@pytest.mark.slow  # a closed-loop run
@pytest.mark.parametrize("key", sorted(SINE_LOCK))
def test_the_sinusoidal_wall_figures_hold_at_their_measured_values(key):
    seed, speed, end = key
    cover, force, o_rms, o_max, reason = SINE_LOCK[key]
    row = run_open_wall_case(("sinusoidal", seed, speed), end)
    assert row["outcome"] == "completed" and row["track_reason"] == reason, row
    assert row["stretch_coverage"] == pytest.approx(cover, abs=0.002)
    assert row["force_error_rms"] == pytest.approx(force, rel=0.03)
    assert row["orientation_error_rms_deg"] == pytest.approx(o_rms, rel=0.03)
    assert row["orientation_error_max_deg"] == pytest.approx(o_max, rel=0.03)


@pytest.mark.slow  # a closed-loop run
def test_an_open_wall_held_by_the_part_arm_runs_either_way():
    """The curved wall hanging from the part arm, clicked mid-face, 100 mm against the taught x
    (direction −1): both arms share the pass in relative mode, as on a ring (measured: force
    error RMS 0.085 N, orientation 0.43° / 1.43°)."""
    p = _proposal(
        "arc_wall", {}, 360, OpenEnd("distance", distance_mm=100.0), -1, holder="part_arm"
    )
    assert p.preset.redundancy.mode == "relative"
    m, _ = run_preset(p.preset)
    tr = m["tracking"]
    assert [mv["outcome"] for mv in m["moves"]] == ["completed"] * 3, m["moves"]
    assert m["moves"][1]["reason"] == "100.0 mm travelled"
    assert tr["coverage"] >= 0.25  # 100 mm of the 386 mm seam
    assert tr["force_error_rms_n"] <= 0.05 * 20.0 and tr["orientation_error_max_deg"] <= 6.0, tr


# --- metrics.json: the taught stretch of an open pass (issue 28, item 4) -------------------


@pytest.mark.slow  # closed-loop runs
@pytest.mark.parametrize("end", ["distance", "point", "contour_end"])
def test_metrics_carry_the_taught_stretch_of_an_open_pass(end, tmp_path):
    """An open pass on the sinusoidal wall: metrics.json's `tracking.stretch` is the stretch the
    task was taught — from where the move starts to its end (the distance, the end point's
    plane, the contour's end) — found from the task alone, and it was covered, while the whole
    seam (round the wall) is covered only a fraction; the Run panel and the summary toast
    quote the stretch."""
    from server.session.generality import _offset_arc_mm
    from web_panels.run_panel import coverage_label, key_numbers, run_summary

    # seed 0: a click at a trough; seed 5 runs to the wall's +y end (SINE_LOCK)
    seed = 5 if end == "contour_end" else 0
    data, k0, k1 = open_wall_case_preset(("sinusoidal", seed, 50.0), end)
    preset = validate(data)
    m, session = run_preset(preset, tmp_path)
    assert m["outcome"] == "completed", m["moves"]
    assert json.loads((tmp_path / "metrics.json").read_text())["tracking"]["stretch"]
    tr = m["tracking"]
    st = tr["stretch"]
    seam = session.run.workpiece.seam
    P = seam.points_m * 1e3
    # it starts at the click and ends where the benchmark (which knows the click) says
    assert np.linalg.norm(np.asarray(st["start_mm"]) - P[k0]) <= 3.0, (st, P[k0])
    assert np.linalg.norm(np.asarray(st["end_mm"]) - P[k1]) <= 3.0, (st, P[k1])
    s = _offset_arc_mm(seam, 0.005)
    assert st["length_mm"] == pytest.approx(abs(s[k1] - s[k0]), abs=3.0)
    assert st["ends_at"] == [{"distance": "distance", "point": "end point"}.get(end, "contour end")]
    assert st["move"] == "track" and st["ticks"] > 100
    assert st["coverage"] >= 0.99, st
    assert tr["coverage"] <= 0.5 * st["coverage"], (tr["coverage"], st["coverage"])
    assert st["force_error_rms_n"] <= 0.05 * tr["force_setpoint_n"], st
    assert st["force_error_rms_fraction"] == pytest.approx(
        st["force_error_rms_n"] / tr["force_setpoint_n"]
    )
    assert 0.0 < st["orientation_error_rms_deg"] <= st["orientation_error_max_deg"] <= 6.0, st
    # the product's words for it
    label = coverage_label(preset, m)
    assert label == "coverage of the taught stretch"
    assert (label, f"{st['coverage']:.3f}") in key_numbers(m, preset)
    assert f"coverage of the taught stretch {st['coverage']:.3f}" in run_summary(m, preset)
    report = (tmp_path / "report.html").read_text()
    assert f"<td>{st['coverage']:.3f}</td>" in report and "coverage of the whole seam" in report
    print(
        f"{end}: stretch {st['length_mm']:.1f} mm, coverage {st['coverage']:.4f} (whole seam "
        f"{tr['coverage']:.4f}), force RMS {st['force_error_rms_n']:.3f} N, orientation "
        f"{st['orientation_error_rms_deg']:.2f}° / {st['orientation_error_max_deg']:.2f}°"
    )


def test_a_closed_contour_is_labelled_so_and_has_no_stretch():
    from web_panels.run_panel import coverage_label, key_numbers

    p = _proposal(
        "sine_wall",
        {"amplitude_m": 0.0, "length_m": 0.4},
        300,
        OpenEnd("distance", distance_mm=50.0),
    )
    d = p.preset.model_dump(mode="json", exclude_none=True)
    d["moves"][1]["stop"] = {"closed_loop": True}
    closed = validate(d)
    m = {"outcome": "completed", "sim_time_s": 1.0, "tracking": {"coverage": 0.998}}
    assert coverage_label(closed, m) == "coverage of the closed contour"
    assert ("coverage of the closed contour", "0.998") in key_numbers(m, closed)
