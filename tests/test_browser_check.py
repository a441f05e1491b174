"""The check before Run covers the whole task, in a real browser (issue 28 item 1).

A task that cannot run (ring_3d_single: the tool arm alone cannot go round the 3-D ring) is
loaded: the Run panel names the place and the check in one line, the same line stands under the
field that fixes it, the place is drawn on the part, Run is refused with that line and the
panel never says ✓, and the fix the check found is offered. That fix (a shorter pass) is typed
into the field: the edited task is checked in the background, ✓, the marker and the offer go,
and the run starts.
"""

from __future__ import annotations

import numpy as np
import pytest
from browser_helpers import (
    Bench,
    body_text,
    choose,
    click_button,
    load_preset,
    open_folder,
    serve_bench,
    set_number,
    wait_until,
)

from task_library.storage import save_user_preset
from web_panels.check_marker import NODE

pytestmark = pytest.mark.browser

SPEED = 4.0
FLAGGED = "ring_3d_single"
DISTANCE = "distance [mm] (0 = off)"


WALL = "wall_long"


def _long_wall():
    """The proposal of a click in the middle of a 0.8 m wall's face, the wall on the table: a
    closed loop round the wall, whose far end the tool arm cannot get round."""
    from scenes.arms import TOOLS
    from scenes.workpieces import build_workpiece
    from task_library.proposal import propose_contour_task, taught_frame

    wp = build_workpiece("wall", length_m=0.8)
    k = len(wp.seam.points_m) // 2
    C = taught_frame(wp.seam.points_m[k], wp.seam.normals[k])
    return propose_contour_task(
        name=WALL, workpiece="wall", workpiece_params={"length_m": 0.8}, holder="table",
        tip_radius_m=TOOLS["stylus"].tip_radius_m, T_wp_taught=C,
    ).preset  # fmt: skip


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("check")
    with serve_bench(
        tmp, SPEED, own_user_presets=False, before=lambda: save_user_preset(_long_wall())
    ) as b:
        yield b


def test_a_task_that_cannot_run_is_flagged_drawn_refused_then_fixed_and_run(
    bench: Bench, page
) -> None:
    wb, live = bench.wb, bench.live
    load_preset(page, bench, FLAGGED)
    wait_until(page, lambda: live.snapshot().preset_name == FLAGGED, 10, "its snapshot")
    snap = live.snapshot()
    assert len(snap.problems) == 1 and "the dry run of move 2 (track) fails" in snap.problems[0]
    # the Run panel: the place and the check in one line, in the operator's words
    wait_until(page, lambda: "Before Run, change:" in wb.run.check.content, 20, "the problem")
    text = wb.run.check.content
    assert "joint limit" in text and "tool_arm/A5" in text and "mm on the part" in text, text
    assert "✓" not in text
    assert "moves.1.stop" not in body_text(page)  # named by the field's label, not its path
    assert f"{DISTANCE} (move track)" in text, text
    # the place drawn on the part: a marker under the workpiece's node, at the flagged point
    wait_until(page, lambda: wb.check_marker.shown is not None, 10, "the marker")
    (x, y, z), label = wb.check_marker.shown
    np.testing.assert_allclose((x, y, z), snap.problem_place_wp_m)
    assert np.hypot(x, y) == pytest.approx(0.05, abs=1e-3)  # on the ring's seam (r = 50 mm)
    assert "joint limit" in label and "tool_arm/A5" in label
    assert wb.check_marker.ball is not None and wb.check_marker.ball.name == NODE
    # the same line under the field that fixes it (the track move's pass length)
    choose(page, "Move", "2. track")
    open_folder(page, "Stop conditions")
    field = next(
        h for h in wb.move_views.of().form._fields.values() if getattr(h, "label", "") == DISTANCE
    )
    wait_until(page, lambda: "the dry run of move 2" in field.note, 10, "the note under it")
    # Run refused with that same line; the panel still never says ✓
    click_button(page, "Run")
    wait_until(page, lambda: wb.run.refused is not None, 20, "Run refused")
    wait_until(page, lambda: "Run refused:" in body_text(page), 10, "the refusal shown")
    assert wb.run._words(snap.problems[0]) in wb.run.refusal.content
    assert live.snapshot().state == "idle" and "✓" not in wb.run.check.content
    # the fixes the check offers, checked in the background: the shorter pass (a ring on the
    # table cannot be turned out of it)
    wait_until(page, lambda: wb.run.apply_fix.visible, 60, "the fixes offered")
    assert [label for label, _ in wb.run.fixes] == [wb.run.fix_choice.value]
    assert wb.run.fix_choice.value.startswith("stop the pass after")
    # the fix the line offers: stop the pass short of the failure
    offered = snap.problems[0].split("moves.1.stop.distance_mm = ")[1].split(")")[0]
    assert wb.run.fixes[0][1] == (f"moves.1.stop.distance_mm={offered}",)
    set_number(page, DISTANCE, offered)
    wait_until(
        page,
        lambda: wb.editor.preset.moves[1].stop.distance_mm == float(offered),
        10,
        "the shorter pass",
    )
    wait_until(page, lambda: "✓ checked" in wb.run.check.content, 30, "the edited task checked")
    assert "dry run along the part" in wb.run.check.content
    wait_until(page, lambda: wb.check_marker.shown is None, 10, "the marker gone")
    wait_until(page, lambda: not field.note, 10, "the note gone")
    assert not wb.run.apply_fix.visible  # nothing to fix
    click_button(page, "Run")
    wait_until(page, lambda: live.snapshot().state == "running", 60, "the run")
    assert live.preset.moves[1].stop.distance_mm == float(offered)
    assert not live.snapshot().problems
    click_button(page, "Stop")
    wait_until(page, lambda: live.snapshot().state in ("idle", "done"), 30, "stopped")


def test_the_long_wall_is_flagged_where_it_fails_and_the_fix_offered_completes(
    bench: Bench, page
) -> None:
    """Issue 28's done-when: a click on a long wall whose closed loop is unreachable is flagged
    before Run with the place it fails, and the task it offers instead completes."""
    wb, live = bench.wb, bench.live
    load_preset(page, bench, WALL)
    wait_until(page, lambda: live.snapshot().preset_name == WALL, 10, "its snapshot")
    wait_until(page, lambda: "Before Run, change:" in wb.run.check.content, 20, "the problem")
    assert "the dry run of move 2 (track) fails" in wb.run.check.content
    wait_until(page, lambda: wb.check_marker.shown is not None, 10, "the marker")
    (_x, y, _z), _label = wb.check_marker.shown
    assert abs(y) > 0.35  # at the wall's far end (it is 0.8 m long), not at the click (y = 0)
    wait_until(page, lambda: wb.run.apply_fix.visible, 60, "the fixes offered")
    assert wb.run.fix_choice.value.startswith("turn the part on the table")
    click_button(page, "Apply fix")
    wait_until(
        page,
        lambda: wb.editor.preset.cell.workpiece_pose.rpy_deg[2] != 0.0,
        10,
        "the part turned in the editor",
    )
    wait_until(page, lambda: "✓ checked" in wb.run.check.content, 30, "the fixed task checked")
    click_button(page, "Run")
    wait_until(page, lambda: live.snapshot().state == "running", 60, "the run")
    wait_until(page, lambda: live.snapshot().state == "done", 120, "the run's end")
    wait_until(page, lambda: live.snapshot().metrics is not None, 30, "its metrics")
    m = live.snapshot().metrics
    assert m["completed"] and m["outcome"] == "completed", m.get("reason")
