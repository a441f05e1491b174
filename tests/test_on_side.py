"""Parts lying on their side taught by a click (issue 27 item 2): the axis proposed from the part,
the part placed upright in its holder, the run (`server.session.generality.run_on_side_case`,
realistic cell) locked at the figures `benchmarks/bench_generality.py --on-side` printed."""

from __future__ import annotations

import numpy as np
import pytest

from scenes.axis import propose_axis
from scenes.workpieces import build_workpiece
from server.session.generality import OnSideCase, on_side_case_preset, run_on_side_case
from server.session.plant_config import pose_from_spec
from task_library.proposal import (
    ProposalError,
    propose_contour_task,
    taught_frame,
    upright_in_holder,
)
from task_library.schema import PoseSpec


def _click(name: str, k: int):
    wp = build_workpiece(name)
    s = wp.seam
    assert s is not None
    return wp, s.points_m[k], s.normals[k]


def test_upright_placement_stands_the_axis_up_and_turns_the_click_to_the_tool_arm() -> None:
    wp, p, n = _click("disc_on_side", 300)
    axis = propose_axis(wp, p, n).axis
    T = upright_in_holder(axis, wp.mesh.vertices, normal_wp=n, facing_holder=(-1.0, 0.0, 0.0))
    np.testing.assert_allclose(T[:3, :3] @ axis, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ n, [-1.0, 0.0, 0.0], atol=1e-9)  # facing the tool arm
    v = wp.mesh.vertices @ T[:3, :3].T + T[:3, 3]
    assert v[:, 2].min() == pytest.approx(0.0, abs=1e-12)  # on the fixture
    np.testing.assert_allclose((v.min(axis=0) + v.max(axis=0))[:2] / 2.0, 0.0, atol=1e-12)


def test_a_part_whose_axis_is_not_z_needs_its_placement() -> None:
    _wp, p, n = _click("disc_on_side", 0)
    C = taught_frame(p, n, (0.0, 1.0, 0.0))
    with pytest.raises(ProposalError, match="placement"):
        propose_contour_task(
            name="t", workpiece="disc_on_side", holder="table", tip_radius_m=0.005,
            T_wp_taught=C, part_axis_wp=(0.0, 1.0, 0.0),
        )  # fmt: skip


def test_a_standing_part_keeps_its_default_placement() -> None:
    wp, p, n = _click("disc", 100)
    assert propose_axis(wp, p, n).axis.tolist() == [0.0, 0.0, 1.0]
    pr = propose_contour_task(
        name="t", workpiece="disc", holder="table", tip_radius_m=0.005,
        T_wp_taught=taught_frame(p, n),
    )  # fmt: skip
    assert pr.preset.cell.workpiece_pose == PoseSpec()


def test_the_ring_on_its_side_hangs_from_the_part_arm_as_the_standing_ring() -> None:
    data, info = on_side_case_preset(OnSideCase("ring", 0, 20.0))
    assert info["axis"] == [0.0, 1.0, 0.0] and info["axis_source"] == "seam plane"
    T = pose_from_spec(PoseSpec(**data["cell"]["workpiece_pose"])).matrix()
    np.testing.assert_allclose(T[:3, :3] @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-9)
    # the clicked side faces the tool arm: the start's A6 as ring_3d_dual's for that side
    assert data["start"]["part_arm_deg"][:5] == [0.0, 0.0, 10.0, 0.0, 75.0]


@pytest.mark.parametrize(
    ("case", "force_rms", "o_rms", "o_max"),
    [  # measured (bench_generality --on-side --seeds 6), seeds not tuned on
        (OnSideCase("disc", 2, 50.0), 0.0138, 0.22, 0.51),
        (OnSideCase("ring", 3, 20.0), 0.0068, 0.38, 1.60),
    ],
)
def test_a_part_on_its_side_clicked_at_a_seeded_point_runs_round_it(
    case: OnSideCase, force_rms: float, o_rms: float, o_max: float
) -> None:
    r = run_on_side_case(case)
    assert r["outcome"] == "completed", r
    assert r["coverage"] >= 0.99
    assert r["taught_y_axis_deg"] < 0.1  # the controller ran the taught y along the axis
    assert r["force_error_rms"] == pytest.approx(force_rms, rel=0.1, abs=0.001)
    assert r["orientation_error_rms_deg"] == pytest.approx(o_rms, rel=0.1, abs=0.03)
    assert r["orientation_error_max_deg"] == pytest.approx(o_max, rel=0.1, abs=0.1)


def test_the_check_before_run_passes_a_part_on_its_side_the_run_completes() -> None:
    """The dry run carries the stylus axis along the path frames (t, n, b): with b along the
    part's y (upright in the holder) it must use them as matrices, not their transposes (which
    flagged this task at 0 mm with A5 beyond its limit)."""
    from server.session.precheck import check_preset
    from task_library.schema import Preset

    for case in (OnSideCase("disc", 0, 20.0), OnSideCase("ellipse", 1, 20.0)):
        data, _ = on_side_case_preset(case)
        assert check_preset(Preset.model_validate(data)).problems == (), case


def test_new_task_proposes_a_ring_on_its_side_in_the_part_arm_before_any_click() -> None:
    """The side facing the tool arm (+y of the part) is the ring's end face: the proposal made
    when the part is chosen touches it from another side and hangs it by its end face."""
    from web_panels.new_task_panel import default_touch

    C, axis, placement = default_touch(build_workpiece("ring_on_side"), "part_arm")
    assert axis.tolist() == [0.0, 1.0, 0.0] and placement is not None
    assert abs(float(C[:3, 2] @ axis)) < 1e-9  # on the side wall
    np.testing.assert_allclose(placement[:3, :3] @ axis, [0.0, 0.0, 1.0], atol=1e-12)
