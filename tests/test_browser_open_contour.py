"""An open contour taught by clicks in a real browser (issue 27 item 1).

The operator picks the sinusoidal benchmark wall (0.8 m, two periods, 0.1 m: slopes to 57.5°),
chooses an open contour ending at a second click, clicks the wall's face at the start of a slope,
flips the direction of travel (a click on the green arrow's head at the click, and the Flip
button twice: the arrow turns round), clicks the end point
~190 mm further along, proposes and runs. Checked on the run's telemetry and metrics, not on the
panel: the approach ran the taught frame at the click, the track move ran it turned half a turn
about the normal (the flipped direction) and went the way the arrow pointed, it ended `completed`
past the end point, and the stretch between the two clicks was covered in contact.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from browser_helpers import (
    aim_and_click,
    body_text,
    choose,
    click_button,
    serve_bench,
    wait_until,
    workbench_drawn,
)

from scenes.workpiece import seam_from_samples
from scenes.workpieces import build_workpiece
from server.session.metrics import seam_coverage
from task_library.proposal import taught_frame
from web_panels.teach_panel import travel_arrow

# a server and a browser: runs alone after the rest, as tests/conftest.py's SERIAL_MODULES do
pytestmark = [pytest.mark.browser, pytest.mark.serial]

SPEED = 4.0
TIP_RADIUS_M = 0.005


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory):
    with serve_bench(tmp_path_factory.mktemp("open_contour"), SPEED) as b:
        yield b


def test_an_open_wall_taught_by_clicks_runs_the_chosen_way_to_the_end_point(bench, page) -> None:
    wb, live = bench.wb, bench.live
    choose(page, "Part", "sine_wall")
    wait_until(
        page,
        lambda: live.preset.cell.workpiece == "sine_wall" and live.snapshot().state == "idle",
        90,
        "the sinusoidal wall proposed",
    )
    wait_until(page, lambda: workbench_drawn(bench.wb, bench.live), 60, "the wall drawn")
    assert wb.new_task.contour.value == "open"  # a wall: its seam is open
    choose(page, "Contour", "open")
    choose(page, "Open contour ends at", "second click")
    seam = build_workpiece("sine_wall").seam
    P, N = seam.points_m, seam.normals
    k0 = int(np.argmin(np.abs(P[:, 1] - 0.1)))  # a trough facing the tool arm: a slope starts
    wb.teach.placed_T_wp = None
    aim_and_click(
        page, wb, live, P[k0], N[k0], lambda: wb.teach.placed_T_wp is not None, "the start placed",
        distance_m=0.6,
    )  # fmt: skip
    T_start = wb.teach.placed_T_wp.copy()
    assert np.linalg.norm(T_start[:3, 3] - P[k0]) < 0.005
    arrow = travel_arrow(T_start, 1)
    assert arrow is not None and wb.teach.arrow is not None
    # a click on the arrow's head flips it (and places nothing), as does the button
    aim_and_click(
        page, wb, live, arrow[0, 1], T_start[:3, 2], lambda: wb.teach.direction == -1,
        "the direction flipped by a click", distance_m=0.6,
    )  # fmt: skip
    np.testing.assert_allclose(wb.teach.arrow.points, travel_arrow(T_start, -1))
    np.testing.assert_allclose(wb.teach.placed_T_wp, T_start)
    click_button(page, "Flip direction")
    wait_until(page, lambda: wb.teach.direction == 1, 5, "flipped back by the button")
    click_button(page, "Flip direction")
    wait_until(page, lambda: wb.teach.direction == -1, 5, "the direction flipped")
    np.testing.assert_allclose(wb.teach.arrow.points, travel_arrow(T_start, -1))
    # flipped: the travel runs against the taught x (â × n̂ = −y here), i.e. towards +y
    x_taught = taught_frame(T_start[:3, 3], T_start[:3, 2])[:3, 0]
    assert x_taught[1] < -0.9
    k1 = int(np.argmin(np.abs(P[:, 1] - 0.2)))  # up the slope, 190 mm of ball path on
    click_button(page, "Click the end point next")
    wait_until(page, lambda: wb.teach.next_click_end, 5, "the end click armed")
    aim_and_click(
        page, wb, live, P[k1], N[k1], lambda: wb.teach.end_T_wp is not None, "the end point placed",
        distance_m=0.6,
    )  # fmt: skip
    T_end = wb.teach.end_T_wp.copy()
    assert np.linalg.norm(T_end[:3, 3] - P[k1]) < 0.005
    np.testing.assert_allclose(wb.teach.placed_T_wp, T_start)  # the start stays

    click_button(page, "Propose task at the click")
    wait_until(
        page,
        lambda: (
            wb.new_task.proposed_T_wp is not None
            and np.allclose(wb.new_task.proposed_T_wp[:3, 3], T_start[:3, 3])
            and live.preset == wb.editor.preset
            and live.preset.moves[1].stop.past_plane is not None
            and live.snapshot().state == "idle"
        ),
        60,
        "the open task proposed and loaded",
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
    assert m["moves"][1]["reason"] == "past the end point"
    # the Run panel and the summary toast quote the taught stretch's coverage (issue 28 item 4),
    # metrics.json's `tracking.stretch`, not the whole seam's (round the wall: far lower)
    st = m["tracking"]["stretch"]
    assert st["ends_at"] == ["end point"] and st["coverage"] >= 0.99, st
    assert m["tracking"]["coverage"] < 0.5, m["tracking"]
    wait_until(
        page,
        lambda: ((wb.run.last_metrics or {}).get("tracking") or {}).get("stretch") == st,
        10,
        "the run's figures shown",
    )
    shown = f"coverage of the taught stretch: {st['coverage']:.3f}"
    wait_until(page, lambda: shown in body_text(page), 10, "the stretch's coverage in the panel")
    assert "coverage of the whole contour" not in body_text(page)

    def toast() -> str:
        texts = page.locator(".mantine-Notification-root").all_inner_texts()
        return next((t for t in texts if "Run completed" in t), "")

    wait_until(page, lambda: toast(), 10, "the summary toast")
    assert f"coverage of the taught stretch {st['coverage']:.3f}" in toast(), toast()
    tel = np.genfromtxt(out / "telemetry.csv", delimiter=",", names=True)
    move = tel["move_index"].astype(int)

    def col(name: str, n: int, rows) -> np.ndarray:
        return np.column_stack([tel[f"{name}_{j}"][rows] for j in range(n)])

    def in_wp(rows):
        T = col("T_world_workpiece_true", 12, rows)
        R = T[:, :9].reshape(-1, 3, 3)
        p = col("task_origin_world_m", 3, rows) - T[:, 9:]
        tool = col("tool_point_true_world_m", 3, rows) - T[:, 9:]
        R_task = col("task_R_world", 9, rows).reshape(-1, 3, 3)
        return (
            np.einsum("nji,nj->ni", R, p),
            np.einsum("nji,njk->nik", R, R_task),
            np.einsum("nji,nj->ni", R, tool),
        )

    taught = taught_frame(T_start[:3, 3], T_start[:3, 2])
    # the approach ran the taught frame at the click
    i0 = int(np.flatnonzero(move == 0)[0])
    p0, R0, _ = in_wp([i0])
    assert np.linalg.norm(p0[0] - T_start[:3, 3]) <= 1e-3
    np.testing.assert_allclose(R0[0][:, 2], taught[:3, 2], atol=0.035)  # z: the normal (2°)
    # the track move ran it flipped (x and y reversed), starting at the click
    track = np.flatnonzero(move == 1)
    p1, R1, tool = in_wp(track)
    assert R1[0][:, 0] @ -taught[:3, 0] > np.cos(np.radians(2.0))
    assert R1[0][:, 2] @ taught[:3, 2] > np.cos(np.radians(2.0))
    # ... and went the arrow's way, to the end point's plane
    assert p1[-1, 1] > p1[0, 1] + 0.09
    t_end = -taught_frame(T_end[:3, 3], T_end[:3, 2])[:3, 0]
    assert (p1[-1] - T_end[:3, 3]) @ t_end >= 0.0
    assert (p1[-40] - T_end[:3, 3]) @ t_end < 0.0  # it stopped there, not later
    # the stretch between the clicks, passed in contact (the simulation's truth)
    lo, hi = sorted((k0, k1))
    sub = seam_from_samples(
        P[lo : hi + 1], seam.tangents[lo : hi + 1], N[lo : hi + 1], closed=False
    )
    contact = tel["contact_true"][track] > 0.5
    cov, _ = seam_coverage(sub, tool[contact], TIP_RADIUS_M)
    assert cov >= 0.99, cov
    assert st["coverage"] == pytest.approx(cov, abs=0.01)  # the task's stretch is the clicks'
    tr = m["tracking"]
    assert tr["force_error_rms_n"] <= 0.05 * tr["force_setpoint_n"], tr
    assert tr["orientation_error_max_deg"] <= 6.0, tr
    print(
        f"open wall by clicks: stretch coverage {cov:.3f} (metrics.json {st['coverage']:.3f}, "
        f"{st['length_mm']:.1f} mm; whole seam {tr['coverage']:.3f}), force RMS "
        f"{tr['force_error_rms_n']:.3f} N, orientation {tr['orientation_error_rms_deg']:.2f}° / "
        f"{tr['orientation_error_max_deg']:.2f}°"
    )
