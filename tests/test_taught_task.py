"""The proposed contour task (issue 12, item 2) without a browser: geometry, refusals, and tasks
taught on parts nobody tuned for, run headless.

The proposal's closed-loop runs by clicks are in tests/test_browser.py (taught, run, re-run
headless).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from scenes.mesh_seam import section_seam
from scenes.workpieces import build_workpiece
from server.session.runner import run_preset
from task_library.proposal import (
    ProposalError,
    part_arm_start_deg,
    propose_contour_task,
    taught_frame,
)
from task_library.storage import PresetError, load, validate


def test_taught_frame_is_tangent_binormal_normal():
    a = np.deg2rad(30.0)
    n = np.array([np.cos(a), np.sin(a), 0.0])
    C = taught_frame(np.array([0.1 * np.cos(a), 0.1 * np.sin(a), 0.01]), n)
    np.testing.assert_allclose(C[:3, :3].T @ C[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(C[:3, 2], n, atol=1e-12)  # z: the clicked normal
    np.testing.assert_allclose(C[:3, 1], [0, 0, 1], atol=1e-12)  # y: the axis it turns about
    np.testing.assert_allclose(np.linalg.det(C[:3, :3]), 1.0)
    with pytest.raises(ProposalError, match="side wall"):
        taught_frame(np.zeros(3), np.array([0.0, 0.05, 1.0]))  # a top face


@pytest.mark.parametrize("holder", ["table", "part_arm"])
def test_proposal_starts_off_the_surface_along_the_normal(holder):
    C = taught_frame(np.array([-0.1, 0.0, 0.015]), np.array([-1.0, 0.0, 0.0]))
    p = propose_contour_task(
        name="t", workpiece="disc", holder=holder, tip_radius_m=0.005, T_wp_taught=C,
        clearance_mm=12.0,
    )  # fmt: skip
    start = np.array(p.preset.start.tool_in_workpiece.xyz_mm) / 1000
    np.testing.assert_allclose(start, [-0.1 - 0.017, 0.0, 0.015], atol=1e-9)
    approach, track, retract = p.preset.moves
    assert approach.task_frame.attached_to == "workpiece"
    np.testing.assert_allclose(np.array(approach.task_frame.pose.xyz_mm) / 1000, C[:3, 3])
    assert approach.directions.z.velocity_mm_s < 0  # towards the part
    assert track.directions.z.force_n == -20.0 and track.directions.x.velocity_mm_s == 20.0
    assert track.tracking.axes == ["ry"]
    assert retract.directions.z.velocity_mm_s > 0
    assert p.preset.redundancy.mode == ("relative" if holder == "part_arm" else "single")


def _taught_at_min_x(seam) -> np.ndarray:
    """The taught frame at the seam point of smallest x (θ = 180°, facing the tool arm)."""
    k = int(np.argmin(seam.points_m[:, 0]))
    return taught_frame(seam.points_m[k], seam.normals[k])


@pytest.mark.slow  # a closed-loop run or a decomposition
def test_a_task_taught_on_an_unseen_star_meets_the_tracking_figures_at_50_mm_s():
    """A click on the rim of a seeded star with concave stretches (seed 5: not one the curvature
    filter was tuned on), the proposal as it comes, at 50 mm/s: issue 14's figures (the
    integral feed-forward, measured: force error RMS 8.7 %)."""
    C = _taught_at_min_x(build_workpiece("star", seed=5).seam)
    p = propose_contour_task(
        name="taught_star", workpiece="star", workpiece_params={"seed": 5}, holder="table",
        tip_radius_m=0.005, T_wp_taught=C, speed_mm_s=50.0,
    )  # fmt: skip
    assert p.preset.moves[1].tracking.curvature_model  # an unseen contour: the curvature filter
    m, _ = run_preset(p.preset)
    tr = m["tracking"]
    assert m["outcome"] == "completed", (m["outcome"], m["reason"])
    assert tr["coverage"] >= 0.99
    assert tr["force_error_rms_n"] <= 0.05 * 20.0
    assert tr["orientation_error_rms_deg"] <= 2.0 and tr["orientation_error_max_deg"] <= 6.0


def test_on_a_drafted_wall_the_frame_turns_about_the_part_axis():
    phi = np.deg2rad(18.0)  # the wall leans in towards the top
    n = np.array([-np.cos(phi), 0.0, np.sin(phi)])
    C = taught_frame(np.array([-0.05, 0.0, 0.03]), n)
    np.testing.assert_allclose(C[:3, 1], [0, 0, 1], atol=1e-12)  # y: the part's axis
    np.testing.assert_allclose(C[:3, 2], [-1, 0, 0], atol=1e-12)  # z: the normal square to it
    np.testing.assert_allclose(np.linalg.det(C[:3, :3]), 1.0)


@pytest.mark.slow  # a closed-loop run or a decomposition
def test_a_task_taught_on_a_drafted_frustum_goes_all_the_way_round(tmp_path, monkeypatch):
    """A user's mesh with an 18° draft (a frustum, r 60 → 40 mm over 60 mm, in millimetres),
    clicked half-way up: turning about the normal's own binormal the frame rolled off the
    contour and the stem hit the part a third of the way round; turning about the part's axis
    it goes all the way."""
    monkeypatch.setenv("HOME", str(tmp_path))  # the decomposition cache: a fresh folder
    mesh = trimesh.creation.revolve(np.array([[0, 0], [60, 0], [40, 60], [0, 60.0]]), sections=128)
    path = tmp_path / "frustum_mm.stl"
    mesh.export(path)
    phi = np.arctan2(20.0, 60.0)
    n = np.array([-np.cos(phi), 0.0, np.sin(phi)])  # at θ = 180°, facing the tool arm
    p = propose_contour_task(
        name="taught_frustum", workpiece=str(path), mesh_unit="mm", holder="table",
        tip_radius_m=0.005, T_wp_taught=taught_frame(np.array([-0.05, 0.0, 0.03]), n),
    )  # fmt: skip
    m, _ = run_preset(p.preset)
    tr = m["tracking"]
    assert m["outcome"] == "completed", (m["outcome"], m["reason"])
    assert tr["coverage"] >= 0.99 and tr["force_error_rms_n"] <= 0.05 * 20.0, tr
    assert tr["orientation_error_rms_deg"] <= 2.0, tr


def _a6_for_click_at(deg: float) -> float:
    a = np.deg2rad(deg)
    return part_arm_start_deg(np.array([np.cos(a), np.sin(a), 0.0]))[5]


def test_the_part_arm_turns_the_clicked_side_towards_the_tool_arm():
    a6 = _a6_for_click_at
    assert a6(90.0) == pytest.approx(180.0)  # ring_3d_dual's own start
    assert a6(180.0) == pytest.approx(90.0) and a6(0.0) == pytest.approx(270.0)
    assert a6(-90.0) == pytest.approx(0.0)  # 360° is past A6's 350° limit: the same pose
    assert all(-350.0 <= a6(d) <= 350.0 for d in range(-180, 181, 5))


@pytest.mark.slow  # a closed-loop run or a decomposition
def test_a_click_on_the_far_side_of_a_held_part_is_run_all_the_way_round():
    """The thesis ring held by the part arm, clicked on the side facing away from the tool arm
    (θ = 180°): with the part arm's A6 at its fixed 180° the tool arm could not reach the start
    (`unreachable`); turned, the task runs as ring_3d_dual does."""
    C = _taught_at_min_x(build_workpiece("ring_3d").seam)  # θ = 180°
    p = propose_contour_task(
        name="far_side", workpiece="ring_3d", holder="part_arm", tip_radius_m=0.005, T_wp_taught=C
    )
    assert p.preset.start.part_arm_deg[5] == pytest.approx(90.0, abs=0.5)
    m, _ = run_preset(p.preset)
    tr = m["tracking"]
    assert m["outcome"] == "completed", (m["outcome"], m["reason"])
    assert tr["coverage"] >= 0.99 and tr["force_error_rms_n"] <= 0.05 * 20.0, tr


def test_proposal_refuses_out_of_range_numbers():
    C = taught_frame(np.array([-0.1, 0.0, 0.015]), np.array([-1.0, 0.0, 0.0]))
    with pytest.raises(ProposalError, match="clearance"):
        propose_contour_task(
            name="t", workpiece="disc", holder="table", tip_radius_m=0.005, T_wp_taught=C,
            clearance_mm=0.0,
        )  # fmt: skip


def test_mesh_unit_only_for_meshes():
    d = load("disc_single").model_dump(mode="json", exclude_none=True)
    d["cell"]["mesh_unit"] = "mm"
    with pytest.raises(PresetError, match="mesh_unit"):
        validate(d)


def test_section_seam_of_a_cylinder_is_its_circle():
    cyl = trimesh.creation.cylinder(radius=0.05, height=0.06, sections=256)
    cyl.apply_translation((0, 0, 0.03))
    seam = section_seam(cyl, np.array([0.0, 0.05, 0.02]), np.array([0.0, 0.0, 1.0]))
    r = np.linalg.norm(seam.points_m[:, :2], axis=1)
    assert np.all(np.abs(r - 0.05) < 1e-4) and np.allclose(seam.points_m[:, 2], 0.02)
    radial = seam.points_m[:, :2] / r[:, None]
    assert np.all(np.sum(seam.normals[:, :2] * radial, axis=1) > 0.999)  # outward
    assert abs(seam.length_m - 2 * np.pi * 0.05) < 1e-3


def test_share_slider_warns_before_driving_a_joint_to_its_limit():
    from web_panels.redundancy_panel import limit_warning

    margins = np.full(12, 0.3)
    margins[6 + 4] = 0.02  # part arm A5 near a limit
    assert limit_warning(margins, 0.4, 0.5) is not None  # more motion to the part arm
    assert "part arm's A5" in limit_warning(margins, 0.4, 0.5)
    assert limit_warning(margins, 0.6, 0.5) is None  # more to the tool arm: fine
    assert limit_warning(margins, 0.5, 0.5) is None
