"""A part lying on its side taught by a click in a real browser (issue 27 item 2).

The operator picks a disc lying on its side (its axis along the part's +y), clicks its rim, sees
the contour axis proposed from the part drawn at the click (a blue arrow, apart from the green
direction-of-travel arrow), tries "z of the part" (the task is proposed again round z) and goes
back to the proposed axis, proposes and runs. Checked on the run's telemetry and metrics, not on
the panel: the approach and the track move ran the taught frame with its y along the proposed
axis (the part stood upright on the table by the proposal, so in the world that is vertical),
the loop was closed (`completed`, coverage ≥ 0.99) at the suite's figures. The same for a
profiled ring and for an elliptical ring with a hole lying on their side in the part arm.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from browser_helpers import (
    Bench,
    aim_and_click,
    choose,
    click_button,
    serve_bench,
    wait_until,
    workbench_drawn,
)

from scenes.workpieces import build_workpiece
from web_panels.picking import pose_matrix

# a server and a browser: runs alone after the rest, as tests/conftest.py's SERIAL_MODULES do
pytestmark = [pytest.mark.browser, pytest.mark.serial]

SPEED = 4.0
AXIS = np.array([0.0, 1.0, 0.0])  # disc_on_side's axis, in its workpiece frame


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory):
    with serve_bench(tmp_path_factory.mktemp("on_side"), SPEED) as b:
        yield b


def _T_world_wp(bench: Bench) -> np.ndarray:
    snap = bench.live.snapshot()
    return pose_matrix(snap.body_poses[snap.body_names.index("workpiece")])


def _approach_y(bench: Bench) -> np.ndarray:
    """The y of the loaded task's taught frame (the approach's, in the workpiece frame)."""
    from web_panels.picking import pose_mm_deg_to_matrix

    pose = bench.live.preset.moves[0].task_frame.pose
    return pose_mm_deg_to_matrix(pose.xyz_mm, pose.rpy_deg)[:3, 1]


def test_a_disc_on_its_side_is_taught_by_a_click_round_its_proposed_axis(bench, page) -> None:
    wb, live = bench.wb, bench.live
    choose(page, "Holder", "table")
    choose(page, "Part", "disc_on_side")
    wait_until(
        page,
        lambda: live.preset.cell.workpiece == "disc_on_side" and live.snapshot().state == "idle",
        90,
        "the disc on its side proposed",
    )
    wait_until(page, lambda: workbench_drawn(bench.wb, bench.live), 60, "the disc drawn")
    # the default proposal already stood it up on the table: its axis vertical
    T = _T_world_wp(bench)
    assert T[:3, :3] @ AXIS @ [0.0, 0.0, 1.0] > 0.999
    seam = build_workpiece("disc_on_side").seam
    P, N = seam.points_m, seam.normals
    n_world = N @ T[:3, :3].T
    want = np.array([-np.cos(np.radians(30.0)), -np.sin(np.radians(30.0)), 0.0])
    k = int(np.argmax(n_world @ want))  # 30° round from the side facing the tool arm
    wb.teach.placed_T_wp = None
    aim_and_click(
        page, wb, bench.live, P[k], N[k], lambda: wb.teach.placed_T_wp is not None,
        "the click placed", distance_m=0.6,
    )  # fmt: skip
    T_click = wb.teach.placed_T_wp.copy()
    assert np.linalg.norm(T_click[:3, 3] - P[k]) < 0.005
    # the proposed axis, drawn at the click as its own arrow
    np.testing.assert_allclose(wb.teach.axis_wp, AXIS)
    assert wb.teach.axis_source == "extrusion"
    pts = np.asarray(wb.teach.axis_node.points)[0]
    d = pts[1] - pts[0]
    assert d @ AXIS / np.linalg.norm(d) > 0.9999
    assert wb.teach.axis_node is not wb.teach.arrow

    click_button(page, "Propose task at the click")
    wait_until(
        page,
        lambda: (
            wb.new_task.proposed_T_wp is not None
            and np.allclose(wb.new_task.proposed_T_wp[:3, 3], T_click[:3, 3])
            and live.preset == wb.editor.preset
            and live.snapshot().state == "idle"
            and workbench_drawn(bench.wb, bench.live)
            and wb.teach.placed_T_wp is not None
        ),
        60,
        "the task proposed at the click (the part turned to face the tool arm, the click kept)",
    )
    np.testing.assert_allclose(_approach_y(bench), AXIS, atol=1e-6)
    # another axis: the task is proposed again round it
    choose(page, "Contour axis", "z of the part")
    wait_until(
        page,
        lambda: (
            np.allclose(_approach_y(bench), [0.0, 0.0, 1.0], atol=1e-6)
            and live.preset == wb.editor.preset
            and workbench_drawn(bench.wb, bench.live)
            and wb.teach.placed_T_wp is not None
        ),
        60,
        "the task proposed again round z",
    )
    np.testing.assert_allclose(wb.teach.axis_wp, [0.0, 0.0, 1.0])
    choose(page, "Contour axis", "proposed")
    wait_until(
        page,
        lambda: (
            np.allclose(_approach_y(bench), AXIS, atol=1e-6)
            and live.preset == wb.editor.preset
            and live.snapshot().state == "idle"
            and workbench_drawn(bench.wb, bench.live)
        ),
        60,
        "the task proposed again round the proposed axis",
    )
    click_button(page, "Run")
    wait_until(
        page,
        lambda: (
            live.snapshot().state == "done"
            and (live.snapshot().outcome != "completed" or live.snapshot().report_path)
        ),
        300,
        "the run to end and its results written",
    )
    snap = live.snapshot()
    assert snap.outcome == "completed", (snap.outcome, snap.last_error)
    out = Path(snap.report_path).parent
    m = json.loads((out / "metrics.json").read_text())
    assert [mv["outcome"] for mv in m["moves"]] == ["completed"] * 3, m["moves"]
    tel = np.genfromtxt(out / "telemetry.csv", delimiter=",", names=True)
    move = tel["move_index"].astype(int)

    def col(name: str, n: int, rows) -> np.ndarray:
        return np.column_stack([tel[f"{name}_{j}"][rows] for j in range(n)])

    rows = np.flatnonzero(move <= 1)
    R_wp = col("T_world_workpiece_true", 12, rows)[:, :9].reshape(-1, 3, 3)
    R_task = col("task_R_world", 9, rows).reshape(-1, 3, 3)
    axis_world = R_wp @ AXIS
    assert np.abs(axis_world[:, 2]).min() > 0.999  # stood upright: the axis vertical
    cos_y = np.abs(np.einsum("ni,ni->n", R_task[:, :, 1], axis_world))
    # the approach ran the taught frame (y along the proposed axis), the track move turned it
    # about that y only
    assert cos_y.min() > np.cos(np.radians(2.0)), np.degrees(np.arccos(cos_y.min()))
    p0 = col("task_origin_world_m", 3, rows[:1])[0]
    T0 = _T_world_wp(bench)
    np.testing.assert_allclose(p0, T0[:3, :3] @ T_click[:3, 3] + T0[:3, 3], atol=1e-3)
    tr = m["tracking"]
    assert tr["coverage"] >= 0.99, tr
    assert tr["force_error_rms_n"] <= 0.05 * tr["force_setpoint_n"], tr
    assert tr["orientation_error_rms_deg"] <= 2.0 and tr["orientation_error_max_deg"] <= 6.0, tr
    print(
        f"disc on its side by a click: coverage {tr['coverage']:.3f}, force RMS "
        f"{tr['force_error_rms_n']:.3f} N, orientation {tr['orientation_error_rms_deg']:.2f}° / "
        f"{tr['orientation_error_max_deg']:.2f}°, taught y within "
        f"{np.degrees(np.arccos(min(1.0, cos_y.min()))):.3f}° of the axis"
    )


def _telemetry_axis_check(out: Path, axis_wp: np.ndarray) -> tuple[float, dict]:
    """(the largest angle [deg] between the taught frame's y and the part's axis over the
    approach and track moves, the run's tracking figures), from the run's files."""
    m = json.loads((out / "metrics.json").read_text())
    assert [mv["outcome"] for mv in m["moves"]] == ["completed"] * 3, m["moves"]
    tel = np.genfromtxt(out / "telemetry.csv", delimiter=",", names=True)
    rows = np.flatnonzero(tel["move_index"].astype(int) <= 1)

    def col(name: str, n: int) -> np.ndarray:
        return np.column_stack([tel[f"{name}_{j}"][rows] for j in range(n)])

    R_wp = col("T_world_workpiece_true", 12)[:, :9].reshape(-1, 3, 3)
    R_task = col("task_R_world", 9).reshape(-1, 3, 3)
    cos_y = np.abs(np.einsum("ni,ni->n", R_task[:, :, 1], R_wp @ axis_wp))
    return float(np.degrees(np.arccos(min(1.0, cos_y.min())))), m["tracking"]


@pytest.mark.parametrize("part", ["ring_on_side", "holed_ring_on_side"])
def test_a_ring_on_its_side_in_the_part_arm_is_taught_by_a_click(bench, page, part) -> None:
    """A ring lying on its side (axis +y of its file), held by the part arm: the profiled ring,
    and the elliptical ring with a hole (issue 27 item 7: rings with holes on the part arm). The
    proposal hangs it by its end face and turns A6 so the clicked side faces the tool arm."""
    wb, live = bench.wb, bench.live
    choose(page, "Part", part)
    choose(page, "Holder", "part_arm")
    wait_until(
        page,
        lambda: (
            live.preset.cell.workpiece == part
            and live.preset.cell.holder == "part_arm"
            and live.snapshot().state == "idle"
            and workbench_drawn(bench.wb, bench.live)
        ),
        90,
        "the ring on its side proposed in the part arm and drawn",
    )
    T = _T_world_wp(bench)
    assert abs(float((T[:3, :3] @ AXIS)[2])) > 0.99  # hung by its end face: the axis vertical
    seam = build_workpiece(part).seam
    P, N = seam.points_m, seam.normals
    snap = live.snapshot()
    tool = pose_matrix(snap.body_poses[snap.body_names.index("tool_arm/tool")])[:3, 3]
    to_tool = tool - T[:3, 3]
    to_tool[2] = 0.0
    to_tool /= np.linalg.norm(to_tool)
    k = int(np.argmax((N @ T[:3, :3].T) @ to_tool))  # the side facing the tool arm now
    wb.teach.placed_T_wp = None
    aim_and_click(
        page, wb, bench.live, P[k], N[k], lambda: wb.teach.placed_T_wp is not None,
        "the click placed", distance_m=0.6, lift_m=0.0,
    )  # fmt: skip
    T_click = wb.teach.placed_T_wp.copy()
    assert np.linalg.norm(T_click[:3, 3] - P[k]) < 0.005, T_click[:3, 3] - P[k]
    np.testing.assert_allclose(wb.teach.axis_wp, AXIS)
    pts = np.asarray(wb.teach.axis_node.points)[0]
    assert (pts[1] - pts[0]) @ AXIS / np.linalg.norm(pts[1] - pts[0]) > 0.9999
    click_button(page, "Propose task at the click")
    wait_until(
        page,
        lambda: (
            wb.new_task.proposed_T_wp is not None
            and np.allclose(wb.new_task.proposed_T_wp[:3, 3], T_click[:3, 3])
            and live.preset == wb.editor.preset
            and live.snapshot().state == "idle"
            and workbench_drawn(bench.wb, bench.live)
        ),
        60,
        "the task proposed at the click",
    )
    np.testing.assert_allclose(_approach_y(bench), AXIS, atol=1e-6)
    click_button(page, "Run")
    wait_until(
        page,
        lambda: (
            live.snapshot().state == "done"
            and (live.snapshot().outcome != "completed" or live.snapshot().report_path)
        ),
        300,
        "the run to end and its results written",
    )
    snap = live.snapshot()
    assert snap.outcome == "completed", (snap.outcome, snap.last_error)
    worst, tr = _telemetry_axis_check(Path(snap.report_path).parent, AXIS)
    assert worst < 2.0, worst
    assert tr["coverage"] >= 0.99, tr
    assert tr["force_error_rms_n"] <= 0.05 * tr["force_setpoint_n"], tr
    assert tr["orientation_error_rms_deg"] <= 2.0 and tr["orientation_error_max_deg"] <= 6.0, tr
    print(
        f"{part} in the part arm by a click: coverage {tr['coverage']:.3f}, force RMS "
        f"{tr['force_error_rms_n']:.3f} N, orientation {tr['orientation_error_rms_deg']:.2f}° / "
        f"{tr['orientation_error_max_deg']:.2f}°, taught y within {worst:.3f}° of the axis"
    )
