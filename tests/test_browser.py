"""The operator workbench in a real browser (headless Debian chromium, 640×400).

One workbench (live session + viser) runs in-process for the module, with user presets and run
outputs in tmp dirs. The session runs at SPEED × real time (`LiveSession(speed=...)`); runs use
QUICK (disc_single over half the rim, ~17 s simulated) where the flow allows. Each test loads
the preset it needs first, so the order of the tests does not matter. Every wait is bounded.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import browser_helpers
import numpy as np
import pytest
import trimesh
from browser_helpers import (
    VIEWPORT,
    aim_and_click,
    body_text,
    choose,
    click_button,
    free_port,
    load_preset,
    open_folder,
    open_workbench,
    screenshot_rgb,
    set_camera,
    set_number,
    set_panel_minimized,
    settled_screenshot,
    text_box,
    upload,
    wait_until,
    workbench_drawn,
)

from scenes.workpieces import build_workpiece
from server.cli import main
from server.serve import start_workbench
from task_library.overrides import apply_overrides
from task_library.proposal import taught_frame
from task_library.storage import load, save_user_preset
from web_panels.burr_overlay import bars
from web_panels.redundancy_panel import SHARE_MAX, SHARE_MIN, tool_share

pytestmark = pytest.mark.browser

SPEED = 4.0
# disc_single tracking half the rim instead of all of it: ~17 s simulated, ~5 s at SPEED
QUICK = "disc_quick"
QUICK_OVERRIDES = [
    f"name={QUICK}",
    "moves.track.stop.closed_loop=false",
    "moves.track.stop.angle_deg=180",
]
OFFSET_CELL = [  # the part arm's base 5 mm / 1° off its drawing pose (docs/calibration.md)
    "cell.part_arm_base_offset.xyz_mm=[3.0, 4.0, 0.0]",
    "cell.part_arm_base_offset.rpy_deg=[0.0, 0.0, 1.0]",
]
ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"


@dataclass
class Bench:
    wb: object
    live: object
    tmp: Path

    @property
    def user_dir(self) -> Path:
        return self.tmp / "user_presets"


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("workbench")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DUET_USER_PRESETS", str(tmp / "user_presets"))
        save_user_preset(apply_overrides(load("disc_single"), QUICK_OVERRIDES))
        wb, live = start_workbench(
            "disc_single", port=free_port(), speed=SPEED, out_root=tmp / "runs"
        )
        try:
            yield Bench(wb, live, tmp)
        finally:
            wb.close()
            live.close()


def newest_client(bench: Bench):
    return browser_helpers.newest_client(bench.wb)


# --- tests -------------------------------------------------------------------------------------
def test_page_renders_cell_with_both_arms(bench: Bench, page) -> None:
    def arm_pixels(img: np.ndarray) -> tuple[int, int]:
        r, g, b = img[..., 0], img[..., 1], img[..., 2]
        orange = (r > 0.55) & (g > 0.25) & (g < 0.75) & (b < 0.3)  # tool arm (0.95, 0.55, 0.1)
        blue = (b > 0.45) & (r < 0.35) & (g < 0.6) & (b - r > 0.25)  # part arm (0.2, 0.45, 0.8)
        return int(orange.sum()), int(blue.sum())

    set_panel_minimized(page, True)
    # software WebGL draws the arriving scene over a few frames (more beside a CPU hog): the
    # screenshot is taken once both arms show and the view has stopped changing
    with contextlib.suppress(AssertionError):  # a page that never shows them fails below
        settled_screenshot(
            page, ARTIFACTS / "workbench_cell.png", lambda im: min(arm_pixels(im)) > 300
        )
    img = screenshot_rgb(page, ARTIFACTS / "workbench_cell.png")
    assert img.std() > 0.05, "the screenshot is blank"
    orange, blue = arm_pixels(img)
    assert orange > 300, f"tool arm not visible ({orange} orange pixels)"
    assert blue > 300, f"part arm not visible ({blue} blue pixels)"


def test_run_completes_and_shows_its_metrics(bench: Bench, browser, page) -> None:
    load_preset(page, bench, QUICK)
    other = open_workbench(browser, bench.wb.url)  # leaves mid-run: the loop must not notice
    samples0 = bench.wb.plots.samples
    click_button(page, "Run")
    wait_until(page, lambda: "move 2/3 track" in body_text(page), 20, "the track move")
    wait_until(page, lambda: "force y (task frame)" in body_text(page), 5, "the force plot")
    other.close()
    wait_until(page, lambda: bench.wb.plots.samples > samples0 + 5, 10, "force plot samples")
    force = bench.wb.plots.force.data
    assert np.max(force[1]) > 10.0, "the force plot shows no contact force"
    assert np.all(force[2][-3:] == 20.0), "the setpoint series is not the 20 N setpoint"

    wait_until(page, lambda: "Run completed" in body_text(page), 40, "the completed notification")
    snap = bench.live.snapshot()
    assert snap.outcome == "completed" and snap.last_error is None
    m = json.loads((Path(snap.report_path).parent / "metrics.json").read_text())
    assert m["outcome"] == "completed"
    assert [mv["outcome"] for mv in m["moves"]] == ["completed"] * 3
    text = body_text(page)
    tr = m["tracking"]
    for shown in (
        "outcome: completed",
        f"sim time: {m['sim_time_s']:.2f} s",
        f"coverage of the whole contour (open pass): {tr['coverage']:.3f}",  # half the rim
        f"force error RMS: {tr['force_error_rms_n']:.2f} N",
        f"orientation error RMS: {tr['orientation_error_rms_deg']:.2f}°",
        f"tool_arm min margin: {m['arms']['tool_arm']['min_joint_margin']:.3f}",
    ):
        assert shown in text, f"{shown!r} not shown"
    assert str(snap.report_path) in text
    # issue 12, item 6: speeds in mm/s, the force plot kept after the run (which ends on the
    # retract, a move without force control), joints labelled A1–A6
    assert f"mean speed: {1000 * tr['speed_mean_m_s']:.1f} mm/s" in text
    assert bench.wb.plots.forces[1].visible and "force y (task frame)" in body_text(page)
    open_folder(page, "Arms")
    wait_until(page, lambda: "A6 · " in body_text(page), 5, "joint labels")
    with page.expect_download(timeout=15_000) as download:
        click_button(page, "Download report")
    assert Path(download.value.path()).read_bytes() == Path(snap.report_path).read_bytes()
    assert 0.4 < tr["coverage"] < 0.6  # half the rim: the overrides took effect


def test_step_then_reset(bench: Bench, page) -> None:
    load_preset(page, bench, QUICK)
    set_number(page, "step ticks", 50)
    wait_until(page, lambda: bench.wb.run.step_ticks.value == 50, 5, "50 step ticks")
    click_button(page, "Step")
    # all 50 ticks done (each tick is 4 ms simulated), then 300 ms in which a step that did
    # not stop would go on (at SPEED: ~1 s simulated); waiting only for part of the ticks left
    # the rest to finish within the 300 ms, which a loaded machine need not do. A tick's row
    # is stamped with the time it began: the first at 0, the 50th at 49 × 4 ms
    wait_until(
        page, lambda: bench.live.snapshot().sim_time_s >= 49 * 0.004 - 1e-9, 10, "50 ticks stepped"
    )
    page.wait_for_timeout(300)
    snap = bench.live.snapshot()
    assert snap.state == "paused"
    assert snap.sim_time_s == pytest.approx(50 * 0.004, abs=0.01)  # exactly the ticks asked for
    wait_until(page, lambda: "paused · move 1/3" in body_text(page), 5, "the paused status")
    click_button(page, "Reset")
    wait_until(
        page,
        lambda: bench.live.snapshot().state == "idle" and bench.live.snapshot().sim_time_s == 0.0,
        10,
        "the reset",
    )


def test_click_on_workpiece_places_task_frame_on_surface(bench: Bench, page) -> None:
    load_preset(page, bench, "disc_single")
    wait_until(page, lambda: bench.wb.scene.workpiece_mesh is not None, 10, "the workpiece drawn")
    # aim the view centre at a point on the rim (away from the tool), from outside and above
    a = np.deg2rad(60.0)
    target_wp = np.array([0.1 * np.cos(a), 0.1 * np.sin(a), 0.015])
    bench.wb.teach.placed_T_wp = None
    aim_and_click(
        page,
        bench.wb,
        bench.live,
        target_wp,
        np.array([np.cos(a), np.sin(a), 0.0]),
        lambda: bench.wb.teach.placed_T_wp is not None,
        "a placed task frame",
        lift_m=0.3,
    )

    T = bench.wb.teach.placed_T_wp
    mesh = build_workpiece("disc").mesh
    closest, dist, tri = trimesh.proximity.closest_point(mesh, T[None, :3, 3])
    assert dist[0] < 1e-3, f"frame {dist[0] * 1000:.2f} mm off the surface"
    normal = mesh.face_normals[tri[0]]
    angle = np.degrees(np.arccos(np.clip(T[:3, 2] @ normal, -1, 1)))
    assert angle < 2.0, f"z is {angle:.2f}° off the surface normal"
    assert np.linalg.norm(closest[0] - target_wp) < 0.02  # it is where we clicked

    choose(page, "Attach to", "workpiece")
    click_button(page, "Apply to selected move")
    tf = bench.wb.editor.preset.moves[0].task_frame
    wait_until(
        page,
        lambda: bench.wb.editor.preset.moves[0].task_frame.attached_to == "workpiece",
        5,
        "the frame applied",
    )
    tf = bench.wb.editor.preset.moves[0].task_frame
    np.testing.assert_allclose(np.array(tf.pose.xyz_mm) / 1000, T[:3, 3], atol=1e-6)


def test_force_direction_saved_as_user_preset_and_reloaded(bench: Bench, page) -> None:
    load_preset(page, bench, "disc_single")
    choose(page, "z mode", "force")
    text_box(page, "z [N]").wait_for()  # the unit follows the mode
    set_number(page, "z [N]", 15)
    wait_until(
        page,
        lambda: bench.wb.editor.preset.moves[0].directions.z.force_n == 15.0,
        5,
        "z = 15 N in the editor",
    )
    save = text_box(page, "Save as")
    save.fill("z_force_15")
    save.press("Enter")
    click_button(page, "Save user preset")
    path = bench.user_dir / "z_force_15.toml"
    wait_until(page, path.is_file, 5, "the saved file")
    on_disk = tomllib.loads(path.read_text())
    assert on_disk["moves"][0]["directions"]["z"] == {"force_n": 15.0}

    page.reload()
    page.get_by_label("z mode", exact=True).wait_for()
    load_preset(page, bench, "disc_single")  # z back to velocity first
    wait_until(
        page,
        lambda: page.get_by_label("z mode", exact=True).input_value() == "velocity",
        5,
        "z back to velocity",
    )
    load_preset(page, bench, "z_force_15")
    wait_until(
        page,
        lambda: page.get_by_label("z mode", exact=True).input_value() == "force",
        5,
        "z shown as force",
    )
    assert float(text_box(page, "z [N]").input_value()) == 15.0
    assert load("z_force_15") == bench.wb.editor.preset  # exact round trip through the file


def test_second_browser_sees_edits_within_1s(bench: Bench, browser, page) -> None:
    """An edit reaches a second browser within 1 s, or — on a machine so loaded that a first
    edit just before took longer than 1 s/3 to get there by the same path (browser, server,
    other browser) — within 3× that reference: pushed, not polled or held back. Each browser
    selects the move it shows (the selection is its own, issue 28 item 6)."""
    load_preset(page, bench, "disc_single")
    other = open_workbench(browser, bench.wb.url)
    try:
        choose(page, "Move", "2. track")
        choose(other, "Move", "2. track")
        text_box(other, "gain [1/s]").wait_for()

        def shown(value: float) -> bool:
            return (
                bench.wb.editor.preset.moves[1].tracking.gain_per_s == value
                and float(text_box(other, "gain [1/s]").input_value()) == value
            )

        set_number(page, "gain [1/s]", 6.0)
        reference = wait_until(  # a hang guard: its duration is the reference
            other, lambda: shown(6.0), 10, "the first edit in the other browser"
        )
        bound = max(1.0, 3 * reference)
        set_number(page, "gain [1/s]", 6.5)
        took = wait_until(  # committed (on Enter) and shown in the other browser
            other,
            lambda: shown(6.5),
            bound,
            f"the edit in the second browser (bound {bound:.1f} s; the first took "
            f"{reference:.2f} s)",
            bound=True,
        )
        print(f"edit visible in the second browser after {took * 1000:.0f} ms")
    finally:
        other.close()
    # the loop is undisturbed by a browser leaving
    assert bench.live.snapshot().last_error is None


def test_invalid_edits_are_refused_with_a_message(bench: Bench, page) -> None:
    load_preset(page, bench, QUICK)
    before = bench.wb.editor.preset
    name = text_box(page, "Name")
    name.fill("bad name!")
    name.press("Enter")
    wait_until(page, lambda: "Name failed" in body_text(page), 5, "the refusal")
    # the message names the field as the operator sees it (issue 28 item 8), not its path
    assert "Name (move approach):" in body_text(page)
    assert "moves.0.name" not in body_text(page)
    wait_until(page, lambda: name.input_value() == "approach", 5, "the valid name back")
    assert bench.wb.editor.preset == before

    save = text_box(page, "Save as")
    save.fill("../escape")
    save.press("Enter")
    click_button(page, "Save user preset")
    wait_until(page, lambda: "save preset failed" in body_text(page), 5, "the refused save")
    assert not any("escape" in p.name for p in bench.tmp.rglob("*"))
    seq = bench.live.snapshot().seq  # a new snapshot comes (30 Hz), however loaded the machine
    wait_until(page, lambda: bench.live.snapshot().seq > seq, 10, "the loop's next snapshot")


def test_bad_mesh_upload_is_refused_with_a_notification(bench: Bench, page) -> None:
    load_preset(page, bench, QUICK)
    before = bench.wb.editor.preset
    upload(page, "broken.stl", b"solid broken\nthis is not a mesh\n" * 20)
    wait_until(page, lambda: "mesh upload failed" in body_text(page), 20, "the refusal")
    assert "broken" in body_text(page)
    upload(page, "notes.txt", b"hello")  # the file chooser filters types; a drop need not
    wait_until(page, lambda: "use one of .stl, .obj, .glb" in body_text(page), 10, "refusal")
    assert bench.wb.editor.preset == before
    uploads = bench.user_dir / "uploads"
    kept = [p.name for p in uploads.glob("*")] if uploads.exists() else []
    assert not [n for n in kept if n.startswith(("broken", "notes"))], f"refused files kept: {kept}"
    seq = bench.live.snapshot().seq  # a new snapshot comes (30 Hz), however loaded the machine
    wait_until(page, lambda: bench.live.snapshot().seq > seq, 10, "the loop's next snapshot")


def test_motion_share_slider_during_ring_3d_dual(bench: Bench, page) -> None:
    """Moving the share slider to 0.75 mid-run puts the new weights in the loop, and 3.5 s
    (simulated) later the tool arm's recent share of the motion is 0.15 above its share when the
    weights changed."""
    load_preset(page, bench, "ring_3d_dual")
    open_folder(page, "Redundancy")
    open_folder(page, "Arms")
    live = bench.live
    live.speed = 2.0  # the track move lasts ~16 s simulated: leave time to move the slider
    try:
        _slide_share_during_run(bench, page)
    finally:
        live.speed = SPEED


SHARE_SETTLE_S = 3.5  # simulated seconds after a weight change before the share is compared


def _slide_share_during_run(bench: Bench, page) -> None:
    live = bench.live
    track_el = page.locator(".mantine-Slider-track").first
    click_button(page, "Run")
    wait_until(page, lambda: live.snapshot().move_name == "track", 20, "the track move")
    t0 = live.snapshot().sim_time_s
    wait_until(page, lambda: live.snapshot().sim_time_s > t0 + 1.5, 10, "1.5 s of tracking")
    # click the slider's track where 0.75 is (one gesture: key presses are ~0.3 s each here)
    t_click = time.perf_counter()
    # scrolled by the DOM: Playwright's scroll_into_view_if_needed waits for the element to stand
    # still over animation frames, 3-4 s in a page drawing a live run on software WebGL
    track_el.evaluate("e => e.scrollIntoView({block: 'center'})")
    track = track_el.bounding_box()
    frac = (0.75 - SHARE_MIN) / (SHARE_MAX - SHARE_MIN)
    page.mouse.click(track["x"] + frac * track["width"], track["y"] + track["height"] / 2)
    redundancy = lambda: bench.wb.editor.preset.redundancy  # noqa: E731
    wait_until(
        page,
        lambda: 0.72 < tool_share(bench.wb.editor.preset) < 0.78,
        5,
        "a tool-arm share of about 0.75 in the editor",
    )
    wait_until(
        page,
        lambda: np.allclose(
            live.snapshot().weights, (redundancy().tool_arm_weight, redundancy().part_arm_weight)
        ),
        5,
        f"the new weights in the loop (has {live.snapshot().weights}, {live.snapshot().state} "
        f"{live.snapshot().outcome} {live.snapshot().reason} at {live.snapshot().sim_time_s:.2f} s)",
    )
    # the share when the new weights reach the loop: with the old weights it only falls further
    # along this ring (0.55 at 2 s, 0.3 at 2.7 s, 0.16 at 5 s, 0.01 at 9 s, headless), so it
    # bounds what the share would have been later without the change
    changed = live.snapshot()
    t1, before = changed.sim_time_s, changed.motion_share_recent[0]
    print(f"slider located, clicked and in the loop in {time.perf_counter() - t_click:.2f} s")
    # the arms take ~2.5 s (simulated) to settle into the new split (headless: changed at 2.7 s,
    # 0.19 at 4 s, 0.43 at 5 s, 0.55 at 6 s); the run itself ends near 15 s (a link collision)
    wait_until(
        page,
        lambda: (
            live.snapshot().sim_time_s > t1 + SHARE_SETTLE_S or live.snapshot().state != "running"
        ),
        10,
        f"{SHARE_SETTLE_S} s with the new weights",
    )
    snap = live.snapshot()
    print(f"share {before:.2f} at {t1:.1f} s (the change) → {snap.motion_share_recent[0]:.2f} at "
          f"{snap.sim_time_s:.1f} s; RTF {snap.realtime_factor:.2f}")  # fmt: skip
    after = snap.motion_share_recent[0]
    assert snap.state == "running" and snap.outcome is None, (snap.state, snap.outcome, snap.reason)
    assert after > before + 0.15, f"tool-arm share {before:.2f} → {after:.2f}"
    # Stop now: with the tool arm doing 3/4 of the turn the run ends by itself a few seconds on
    # (tool_arm/A5 at its limit, or tool_arm/link3 against part_arm/link4, by when the share
    # changed) — which is the one-arm limit the second arm is there to lift
    click_button(page, "Stop")
    wait_until(page, lambda: live.snapshot().state == "done", 20, "the controlled stop")
    wait_until(page, lambda: live.snapshot().metrics is not None, 60, "the run's results")
    m = live.snapshot().metrics
    moves = {mv["name"]: mv["outcome"] for mv in m["moves"]}
    # the operator's stop, unless the run had already ended with a named outcome of its own
    # (a safety stop: measured `joint_limit` and `collision`), never an error
    assert moves["track"] == m["outcome"] and m["outcome"] not in ("error", "completed"), m
    if m["outcome"] != "aborted":
        print(f"the run ended itself before the Stop: {m['outcome']} ({m['reason']})")
    # what the operator sees: the outcome in the Run panel's status line and in its toast
    wait_until(
        page,
        lambda: (
            f"outcome {m['outcome']}" in body_text(page)
            and f"Run {m['outcome']}" in body_text(page)
        ),
        10,
        f"the run's outcome ({m['outcome']}) in the Run panel and its toast",
    )
    # the arm bars and a plot per force-controlled direction (y at 20 N and z at 5 N, each
    # against its setpoint) show the run just ended
    wait_until(page, lambda: "tool_arm · min margin" in body_text(page), 5, "the arm bars")
    text = body_text(page)
    assert "force y (task frame)" in text and "force z (task frame)" in text
    plots = bench.wb.plots.forces
    assert [p.visible for p in plots] == [False, True, True, False, False, False]
    assert np.all(plots[1].data[2][-3:] == 20.0) and np.all(plots[2].data[2][-3:] == 5.0)
    assert np.max(np.abs(plots[2].data[1])) > 1.0, "the z plot shows no measured force"


def test_uploaded_mesh_becomes_the_workpiece(bench: Bench, page) -> None:
    load_preset(page, bench, QUICK)
    box = trimesh.creation.box(extents=(0.12, 0.12, 0.03))
    box.apply_translation((0.0, 0.0, 0.015))  # +z up, resting on z = 0, in metres
    version = bench.live.geometry()[0]
    choose(page, "Mesh units", "m")
    upload(page, "block.stl", box.export(file_type="stl"))
    wait_until(
        page,
        lambda: bench.wb.editor.preset.cell.workpiece.endswith(".stl"),
        30,
        "the uploaded mesh in the editor",
    )
    wait_until(
        page,
        lambda: (
            bench.live.preset == bench.wb.editor.preset  # not a re-load of the last task
            and bench.wb.drawn_version == bench.live.geometry()[0] > version
            and bench.wb.workpiece is not None
        ),
        30,
        "the new cell drawn",
    )
    drawn = bench.wb.workpiece.mesh
    np.testing.assert_allclose(drawn.bounds, box.bounds, atol=1e-6)  # the part shown is the file
    assert bench.live.preset.cell.workpiece == bench.wb.editor.preset.cell.workpiece
    assert (bench.wb.editor.base_dir / bench.wb.editor.preset.cell.workpiece).is_file()
    wait_until(page, lambda: "block.stl:" in body_text(page), 10, "the import notification")


def test_burr_map_shrinks_as_the_edge_is_deburred(bench: Bench, page) -> None:
    """deburr_dual: the burr bars stand along the edge and shrink where the cutter has passed."""
    load_preset(page, bench, "deburr_dual")
    wait_until(page, lambda: bench.wb.burr.handle is not None, 10, "the burr map drawn")
    initial = bench.wb.burr.heights_m.copy()
    assert len(initial) > 50 and initial.max() > 1e-3  # burr up to 2 mm all along the edge
    click_button(page, "Run")
    wait_until(page, lambda: bench.live.snapshot().move_name == "deburr", 20, "the deburr move")
    wait_until(
        page,
        lambda: (bench.wb.burr.heights_m < 0.5 * initial).sum() >= 10,
        30,
        "ten stretches of the edge cut",
    )
    # the bars are the snapshot's burr map they were drawn from: read as a pair between two of
    # the panel's redraws (each attribute read alone can straddle one while the run cuts on)
    pair = {}

    def drawn_from_shown() -> bool:
        pair["shown"], pair["heights"] = bench.wb.burr.shown, bench.wb.burr.heights_m.copy()
        return bench.wb.burr.shown is pair["shown"] and np.array_equal(
            pair["heights"], bars(pair["shown"])[2]
        )

    wait_until(page, drawn_from_shown, 10, "the bars drawn from the snapshot's burr map")
    shown = pair["shown"]
    assert np.all(bench.wb.burr.heights_m <= initial + 1e-12), "a bar grew"
    plant = bench.live._loaded.session.run.cell.process.burr  # the plant has cut on since
    assert np.all(plant.height_m <= shown.height_m + 1e-12)
    cut = shown.height_m < 0.5 * shown.initial_m
    assert cut.sum() >= 10 and np.all(plant.height_m[cut] < 0.5 * plant.initial_m[cut])
    wait_until(page, lambda: "force y (task frame)" in body_text(page), 5, "the y force plot")
    set_panel_minimized(page, True)
    wp = bench.live.snapshot().body_poses[bench.live.snapshot().body_names.index("workpiece")]
    # close up on the part, so the artifact shows the bars
    set_camera(page, newest_client(bench), wp[:3] + np.array([-0.25, -0.45, 0.35]), wp[:3])
    page.wait_for_timeout(300)  # a few frames drawn from there (the run goes on: never still)
    screenshot_rgb(page, ARTIFACTS / "workbench_burr_map.png")
    set_panel_minimized(page, False)
    click_button(page, "Stop")
    wait_until(page, lambda: bench.live.snapshot().state == "done", 20, "the controlled stop")


def test_a_failing_callback_is_reported_and_the_loop_runs_on(bench: Bench, page, caplog) -> None:
    """Not a validation error: the last run's report has gone from disk when the operator asks
    for it during the next run. The handler's FileNotFoundError reaches the operator as a
    notification and the log; the run goes on."""
    load_preset(page, bench, QUICK)
    click_button(page, "Step")  # a run of one tick, stopped: it writes a report
    wait_until(page, lambda: bench.live.snapshot().state == "paused", 10, "the paused run")
    click_button(page, "Stop")
    wait_until(
        page,
        lambda: (
            (snap := bench.live.snapshot()).report_path is not None
            and bench.wb.run.last_metrics is snap.metrics
            and not bench.wb.run.report.disabled
        ),
        30,
        "the stopped run's report offered",
    )
    report = Path(bench.live.snapshot().report_path)
    report.unlink()
    # The next run goes at real time, not SPEED: its ~17 s simulated then outlast the ≤ 11 s of
    # checks below on a slow machine (at SPEED it took ~4 s and once ended, "done", before them).
    bench.live.speed = 1.0
    try:
        click_button(page, "Run")
        wait_until(page, lambda: bench.live.snapshot().state == "running", 10, "the next run")
        t0 = bench.live.snapshot().sim_time_s
        with caplog.at_level(logging.WARNING, logger="duet.web"):
            click_button(page, "Download report")
            wait_until(page, lambda: "report download failed" in body_text(page), 10, "the notice")
        assert "FileNotFoundError" in body_text(page) and report.name in body_text(page)
        logged = [r for r in caplog.records if "report download failed" in r.getMessage()]
        assert logged and logged[0].exc_info is not None, "the failure is not in the log"
        t_failed = bench.live.snapshot().sim_time_s
        assert t_failed > t0, "the run stood still while the callback failed"
        wait_until(
            page, lambda: bench.live.snapshot().sim_time_s > t_failed + 1.0, 10, "the run going on"
        )
        snap = bench.live.snapshot()
        assert snap.state == "running" and snap.last_error is None
        click_button(page, "Stop")
        wait_until(page, lambda: bench.live.snapshot().state == "done", 20, "the controlled stop")
    finally:
        bench.live.speed = SPEED


def test_calibration_panel_runs_shows_residuals_and_accepts(bench: Bench, page) -> None:
    """A short calibration (3 sphere poses × 3 touches: the same routine as `duet calibrate`) of
    a cell whose part arm stands 5 mm / 1° off; Accept stores it in $DUET_CONFIG_DIR."""
    load_preset(page, bench, QUICK)
    open_folder(page, "Calibration")
    settings = text_box(page, "cell settings")
    settings.fill("; ".join(OFFSET_CELL))
    settings.press("Enter")
    set_number(page, "sphere poses", 3)
    set_number(page, "touches per pose", 3)
    panel = bench.wb.calibration
    wait_until(
        page,
        lambda: panel.poses.value == 3 and panel.touches.value == 3 and panel.settings.value,
        5,
        "the calibration settings",
    )
    seq = bench.live.snapshot().seq
    click_button(page, "Run calibration")
    view = bench.wb.calibration.calibration.view
    wait_until(page, lambda: view().state == "running", 10, "the calibration running")
    wait_until(page, lambda: len(view().contacts_world_m) >= 2, 30, "the first touches")
    # the calibration cell is shown (the workbench's refresh, ~30 Hz, swaps the two)
    wait_until(
        page,
        lambda: not bench.wb.scene.visible and panel.scene.visible,
        5,
        "the calibration cell in view instead of the live one",
    )
    wait_until(page, lambda: view().state == "pending", 60, f"the result ({view().message})")
    wait_until(page, lambda: "residual [mm]" in body_text(page), 10, "the residual table")
    summary = view().summary
    text = body_text(page)
    for p in summary["points"]:
        assert f"{p['residual_mm']:.4f}" in text, f"pose {p['pose_index']}'s residual not shown"
    assert f"{summary['translation_error_mm']:.3f} mm" in text  # the error against the truth
    # realistic cell (issue 15's encoder and artifact errors): 1.10–1.15 mm measured; see
    # test_calibration_runs
    assert summary["translation_error_mm"] < 1.5 and summary["rotation_error_deg"] < 0.1
    assert len(panel.contacts.points) == 9 and len(panel.centres.points) == 3
    assert panel.contacts.visible and panel.centres.visible
    set_panel_minimized(page, True)
    page.wait_for_timeout(1000)
    screenshot_rgb(page, ARTIFACTS / "workbench_calibration.png")
    set_panel_minimized(page, False)
    accept = page.get_by_role("button", name="Accept", exact=True)
    if not accept.is_visible():  # the panel came back with its folders folded
        open_folder(page, "Calibration")
    assert bench.live.snapshot().seq > seq, "the live loop stopped publishing"

    click_button(page, "Accept")
    wait_until(page, lambda: view().state == "accepted", 10, "the accepted calibration")
    store = Path(os.environ["DUET_CONFIG_DIR"]) / "cell_calibration.json"
    cells = json.loads(store.read_text())["cells"]
    stored = cells[summary["cell"]]
    assert "offset" in summary["cell"]  # the offset cell's own entry, not the nominal cell's
    np.testing.assert_allclose(stored["T_toolbase_partbase"], summary["T_toolbase_partbase"])
    assert stored["details"]["residual_rms_mm"] == summary["residual_rms_mm"]
    wait_until(page, lambda: bench.wb.scene.visible, 5, "the live cell back in view")


def test_identification_panel_identifies_accepts_and_the_next_run_compensates_it(
    bench: Bench, page
) -> None:
    """`duet identify` in the workbench (issue 15): the tool arm's static poses listed as they
    are measured, the fit with its 1σ and residuals against the simulated truth; Accept stores
    it for the cell and the next run's controller compensates exactly that payload."""
    load_preset(page, bench, QUICK)
    panel = bench.wb.identification
    view = panel.identification.view
    open_folder(page, "Payload identification")
    seq = bench.live.snapshot().seq
    click_button(page, "Run identification")
    wait_until(page, lambda: view().state == "running", 10, "the identification running")
    wait_until(page, lambda: view().poses_done >= 2, 30, f"two static poses ({view().message})")
    # its cell is shown (the workbench's refresh, ~30 Hz, swaps the two)
    wait_until(
        page,
        lambda: not bench.wb.scene.visible and panel.cell_view.scene.visible,
        5,
        "the identification cell in view instead of the live one",
    )
    wait_until(page, lambda: "raw force [N]" in body_text(page), 10, "the poses measured")
    wait_until(page, lambda: view().state == "pending", 60, f"the result ({view().message})")
    wait_until(page, lambda: "torque residual" in body_text(page), 10, "the residual table")
    s = view().summary
    text = body_text(page)
    assert f"{s['mass_kg']:.4f} ± {s['mass_sigma_kg']:.4f} kg" in text
    for k, r in enumerate(s["residuals_per_pose"]):
        assert f"{np.linalg.norm(r[:3]):.4f}" in text, f"pose {k + 1}'s residual not shown"
    assert f"{s['truth']['com_error_mm']:.2f} mm" in text  # the error against the truth
    # issue 15's bound for `duet identify`: 2 % of the mass, 2 mm of the centre of mass
    assert abs(s["truth"]["mass_error_fraction"]) < 0.02 and s["truth"]["com_error_mm"] < 2.0
    assert len(view().poses_deg) == view().poses_total == 6
    assert bench.live.snapshot().seq > seq, "the live loop stopped publishing"

    click_button(page, "Accept payload")
    wait_until(page, lambda: view().state == "accepted", 10, "the accepted identification")
    store = Path(os.environ["DUET_CONFIG_DIR"]) / "payload_identification.json"
    stored = json.loads(store.read_text())["cells"][s["cell"]]
    assert stored["mass_kg"] == s["mass_kg"] and stored["com_in_sensor_mm"] == s["com_in_sensor_mm"]
    wait_until(page, lambda: bench.wb.scene.visible, 5, "the live cell back in view")
    # the next run loads the stored identification: its controller compensates that payload
    click_button(page, "Reset")
    wait_until(
        page, lambda: "accepted" in bench.live.snapshot().payload_source, 15, "the run reloaded"
    )
    click_button(page, "Run")
    wait_until(page, lambda: bench.live.snapshot().sim_time_s > 0.5, 15, "the run going")
    snap = bench.live.snapshot()
    assert snap.payload_mass_kg == pytest.approx(s["mass_kg"], rel=1e-12)
    np.testing.assert_allclose(snap.payload_com_mm, s["com_in_sensor_mm"], rtol=1e-12)
    wait_until(
        page,
        lambda: f"the live cell's controller: {s['mass_kg']:.4f} kg" in body_text(page),
        10,
        "what the controller uses, shown",
    )
    click_button(page, "Stop")
    wait_until(page, lambda: bench.live.snapshot().state == "done", 20, "the controlled stop")


# --- issue 12: teach a new task by clicks alone, and run what was taught ----------------------
def _aim_and_click(page, bench: Bench, target_wp: np.ndarray, out_wp: np.ndarray) -> np.ndarray:
    """Point the camera at `target_wp` (workpiece frame) from outside along `out_wp` and a bit
    above, click the view centre; returns the placed frame (workpiece frame)."""
    bench.wb.teach.placed_T_wp = None
    aim_and_click(
        page, bench.wb, bench.live, target_wp, out_wp,
        lambda: bench.wb.teach.placed_T_wp is not None, "a placed task frame",
    )  # fmt: skip
    return bench.wb.teach.placed_T_wp.copy()


def _drawn(bench: Bench) -> bool:
    return workbench_drawn(bench.wb, bench.live)


def _proposed_and_loaded(bench: Bench, **cell) -> bool:
    p = bench.live.preset
    return (
        p == bench.wb.editor.preset
        and bench.live.snapshot().state == "idle"
        and all(getattr(p.cell, k) == v for k, v in cell.items())
    )


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(
        np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    )


def _teach_run_check(
    page, bench: Bench, T_click: np.ndarray, save_as: str, tmp: Path, screenshot: str | None = None
) -> dict:
    """Propose at the click, Run, and check what the controller ran against the click; save the
    preset, re-run it headless and compare. Returns the live run's metrics."""
    click_button(page, "Propose task at the click")
    wait_until(
        page,
        lambda: (
            bench.wb.new_task.proposed_T_wp is not None
            and np.allclose(bench.wb.new_task.proposed_T_wp[:3, 3], T_click[:3, 3])
            and _proposed_and_loaded(bench)
        ),
        60,
        "the proposed task loaded",
    )
    taught = taught_frame(T_click[:3, 3], T_click[:3, 2])  # what the click means (pure)
    if screenshot:  # the README's picture of the flow: the proposal at the click, 1280×800
        page.set_viewport_size({"width": 1280, "height": 800})
        page.wait_for_timeout(2500)
        screenshot_rgb(page, ARTIFACTS / screenshot)
        page.set_viewport_size(VIEWPORT)
        page.wait_for_timeout(500)
    click_button(page, "Run")
    # the 3-D frame shows where the tool pushes: −z of the taught frame, into the part
    wait_until(
        page,
        lambda: bench.live.snapshot().move_name == "track" and bench.wb.overlays.pushes,
        60,
        "the track move's push arrow",
    )
    ((axis, push, text),) = bench.wb.overlays.pushes
    assert axis == "z" and push.tolist() == [0.0, 0.0, -1.0] and text.startswith("pushes 20 N")
    wait_until(
        page,
        lambda: (
            bench.live.snapshot().state == "done"
            and (bench.live.snapshot().outcome != "completed" or bench.live.snapshot().report_path)
        ),
        240,
        "the run to end and its results written",
    )
    snap = bench.live.snapshot()
    assert snap.outcome == "completed", (snap.outcome, snap.last_error)
    out = Path(snap.report_path).parent
    m = json.loads((out / "metrics.json").read_text())
    tel = np.genfromtxt(out / "telemetry.csv", delimiter=",", names=True)
    move = tel["move_index"].astype(int)

    def frame_at_start(k: int) -> tuple[np.ndarray, np.ndarray]:
        """The controller's task frame at move k's first tick, in the workpiece frame of that
        tick (the part arm may have moved the part since the start)."""
        i = int(np.flatnonzero(move == k)[0])
        p = np.array([tel[f"task_origin_world_m_{j}"][i] for j in range(3)])
        R = np.array([tel[f"task_R_world_{j}"][i] for j in range(9)]).reshape(3, 3)
        T = np.array([tel[f"T_world_workpiece_true_{j}"][i] for j in range(12)])
        R_w_wp, p_w_wp = T[:9].reshape(3, 3), T[9:]
        return R_w_wp.T @ (p - p_w_wp), R_w_wp.T @ R

    # the approach runs the taught frame itself: on the click, z along the clicked normal
    p0, R0 = frame_at_start(0)
    p_click, n_click, R_taught = T_click[:3, 3], T_click[:3, 2], taught[:3, :3]
    assert np.linalg.norm(p0 - p_click) <= 1e-3, f"frame {np.linalg.norm(p0 - p_click)} m off"
    assert _angle_deg(R0[:, 2], n_click) <= 2.0
    for j in range(3):
        assert _angle_deg(R0[:, j], R_taught[:, j]) <= 2.0, (j, R0, R_taught)
    # the track move runs the taught axes on the tool, which now touches the click
    p1, R1 = frame_at_start(1)
    for j in range(3):
        assert _angle_deg(R1[:, j], R_taught[:, j]) <= 2.0, (j, R1, R_taught)
    # its origin is the rigid model's ball centre: the ball radius out along the normal, less
    # the compliance's give under the contact, and m·g/K_c above the sagging real ball
    off = p1 - p_click
    assert abs(off @ R_taught[:, 0]) <= 1e-3, off  # not along the contour: it starts at the click
    assert np.linalg.norm(off) <= 0.005 + 0.0015, off
    tr = m["tracking"]
    assert [mv["outcome"] for mv in m["moves"]] == ["completed"] * 3
    assert tr["coverage"] >= 0.99, tr
    assert tr["force_error_rms_n"] <= 0.05 * tr["force_setpoint_n"], tr

    # save through the Presets panel, then `duet run` the file: the same figures
    save = text_box(page, "Save as")
    save.fill(save_as)
    save.press("Enter")
    click_button(page, "Save user preset")
    path = bench.user_dir / f"{save_as}.toml"
    wait_until(page, path.is_file, 10, "the saved preset")
    headless_out = tmp / f"{save_as}-headless"
    assert main(["run", str(path), "--out", str(headless_out), "--quiet"]) == 0
    h = json.loads((headless_out / "metrics.json").read_text())
    assert h["outcome"] == "completed"
    assert h["tracking"]["coverage"] == pytest.approx(tr["coverage"], abs=1e-3)
    assert h["tracking"]["force_error_rms_n"] == pytest.approx(tr["force_error_rms_n"], rel=0.05)
    print(
        f"{save_as}: coverage {tr['coverage']:.3f}, force RMS {tr['force_error_rms_n']:.3f} N "
        f"(headless {h['tracking']['force_error_rms_n']:.3f} N), approach frame "
        f"{np.linalg.norm(p0 - p_click) * 1e3:.3f} mm / {_angle_deg(R0[:, 2], n_click):.3f}° off"
    )
    return m


def test_teach_contour_tasks_by_clicks_and_run_them(bench: Bench, page) -> None:
    """A built-in part on the table and an uploaded millimetre mesh held by the part arm: taught
    by clicks and typed numbers only (no preset file written by the test), each run reaches
    `completed` with coverage ≥ 0.99 and force error RMS ≤ 5 %, and the saved preset re-runs
    headless to the same figures. Starts from ring_3d_dual, so the part and holder really change."""
    load_preset(page, bench, "ring_3d_dual")
    choose(page, "Part", "disc")
    choose(page, "Holder", "table")
    wait_until(
        page,
        lambda: _proposed_and_loaded(bench, workpiece="disc", holder="table"),
        60,
        "the disc on the table",
    )
    wait_until(page, lambda: _drawn(bench), 30, "the disc drawn")
    a = np.deg2rad(60.0)  # away from the tool, which the first proposal put at −x
    T_click = _aim_and_click(
        page, bench, np.array([0.1 * np.cos(a), 0.1 * np.sin(a), 0.015]),
        np.array([np.cos(a), np.sin(a), 0.0]),
    )  # fmt: skip
    set_number(page, "clearance [mm]", "12")
    wait_until(page, lambda: bench.wb.new_task.clearance.value == 12.0, 5, "clearance 12 mm")
    _teach_run_check(page, bench, T_click, "taught_disc", bench.tmp, "new_task_flow.png")
    # a sign that pulls the tool off the surface is flagged before Run, and Run refuses it
    choose(page, "Move", "2. track")
    set_number(page, "z [N]", "20")
    wait_until(page, lambda: "pulls the tool away" in body_text(page), 20, "the flagged sign")
    # named as the operator sees it (issue 28 items 2 and 8), also under the field itself
    assert "z [N] (move track):" in body_text(page) and "use -20 N" in body_text(page)
    assert "pulls the tool away" in bench.wb.directions.values["z"].note
    click_button(page, "Run")
    wait_until(page, lambda: "not started" in body_text(page), 10, "Run refused")
    page.wait_for_timeout(300)
    snap = bench.live.snapshot()
    assert snap.state == "idle" and snap.sim_time_s == 0.0  # loaded, checked, not started
    assert bench.wb.editor.preset.start.tool_in_workpiece.xyz_mm[0] == pytest.approx(
        1000 * (T_click[0, 3] + T_click[0, 2] * 0.017), abs=1e-3
    )  # 12 mm clearance + the 5 mm ball

    cyl = trimesh.creation.cylinder(radius=50.0, height=60.0, sections=128)
    cyl.apply_translation((0.0, 0.0, 30.0))  # standing on its base, in millimetres
    choose(page, "Mesh units", "mm")
    upload(page, "cylinder_mm.stl", cyl.export(file_type="stl"))
    wait_until(
        page,
        lambda: (
            _proposed_and_loaded(bench, holder="table")
            and bench.live.preset.cell.workpiece.endswith(".stl")
        ),
        60,
        "the uploaded cylinder",
    )
    choose(page, "Holder", "part_arm")
    wait_until(
        page, lambda: _proposed_and_loaded(bench, holder="part_arm", mesh_unit="mm"), 60,
        "the cylinder on the part arm",
    )  # fmt: skip
    wait_until(page, lambda: _drawn(bench), 30, "the cylinder drawn")
    np.testing.assert_allclose(bench.wb.workpiece.mesh.extents, [0.1, 0.1, 0.06], atol=1e-3)
    a = np.deg2rad(50.0)  # beside the stylus, which the proposal put at +y (90°)
    T_click = _aim_and_click(
        page, bench, np.array([0.05 * np.cos(a), 0.05 * np.sin(a), 0.03]),
        np.array([np.cos(a), np.sin(a), 0.0]),
    )  # fmt: skip
    _teach_run_check(page, bench, T_click, "taught_cylinder", bench.tmp)


def test_number_fields_commit_whole_strings_and_refuse_bad_ones(bench: Bench, page) -> None:
    """Issue 12, item 5: the exact strings that corrupted tasks before, typed into the fields."""
    load_preset(page, bench, QUICK)
    choose(page, "Move", "2. track")
    open_folder(page, "Gains & limits")
    open_folder(page, "Stop conditions")

    def track():
        return bench.wb.editor.preset.moves[1]

    # 1000 where k_f ≤ 100: refused whole (it used to store 1 on the way), 8 kept
    set_number(page, "force gain k_f [1/s]", "1000")
    wait_until(page, lambda: "less than or equal to 100" in body_text(page), 5, "the refusal")
    assert "force gain k_f [1/s] (move track):" in body_text(page)  # names the field
    assert track().gains.force_gain_per_s == 8.0
    wait_until(page, lambda: text_box(page, "force gain k_f [1/s]").input_value() == "8.0", 5, "8")
    # half-typed: refused, nothing stored
    set_number(page, "force gain k_f [1/s]", "1e")
    wait_until(page, lambda: "'1e' is not a number" in body_text(page), 5, "the refusal")
    assert track().gains.force_gain_per_s == 8.0
    # "1e-3" is 0.001 s (it used to turn on a 1 s stop)
    set_number(page, "time [s] (0 = off)", "1e-3")
    wait_until(page, lambda: track().stop.time_s == 0.001, 5, "time_s = 0.001")
    # 1e9 s, far above the schema's limit: refused (it used to become 19)
    set_number(page, "max duration [s]", "1e9")
    wait_until(
        page,
        lambda: (
            "max duration [s] (move track): Input should be less than or equal to"
            in body_text(page)
        ),
        5,
        "the refusal",
    )
    assert track().max_duration_s == 60.0
    wait_until(page, lambda: "unsaved edits" in body_text(page), 5, "the unsaved-edits mark")

    # typed without Enter: a draft; the operator's next action commits it
    box = text_box(page, "gain [1/s]")
    box.fill("6.5")
    page.wait_for_timeout(500)
    assert track().tracking.gain_per_s == 8.0, "a keystroke committed the value"
    click_button(page, "Redo")  # any action that reaches the server (nothing to redo here)
    wait_until(page, lambda: track().tracking.gain_per_s == 6.5, 5, "the draft committed")
    wait_until(
        page, lambda: "last change: gain [1/s] = 6.5 by browser" in body_text(page), 5, "presence"
    )
    click_button(page, "Undo")
    wait_until(page, lambda: track().tracking.gain_per_s == 8.0, 5, "the edit undone")
    click_button(page, "Redo")
    wait_until(page, lambda: track().tracking.gain_per_s == 6.5, 5, "the edit redone")

    # loading over unsaved edits asks; Cancel keeps them
    choose(page, "Preset", QUICK)
    click_button(page, "Load into editor")
    click_button(page, "Cancel")
    page.wait_for_timeout(300)
    assert track().tracking.gain_per_s == 6.5 and track().stop.time_s == 0.001
    # saving over an existing user preset asks; Overwrite writes it
    save = text_box(page, "Save as")
    save.fill(QUICK)
    save.press("Enter")
    click_button(page, "Save user preset")
    click_button(page, "Overwrite")
    path = bench.user_dir / f"{QUICK}.toml"
    wait_until(page, lambda: load(QUICK).moves[1].tracking.gain_per_s == 6.5, 5, "overwritten")
    wait_until(page, lambda: "unsaved edits" not in body_text(page), 5, "saved: no mark")
    assert load(QUICK).moves[1].stop.time_s == 0.001 and path.is_file()
    # restore the module's quick preset for the other tests
    save_user_preset(apply_overrides(load("disc_single"), QUICK_OVERRIDES))


def test_jog_set_start_here_and_typed_start(bench: Bench, page) -> None:
    """Issue 12, item 3: jog the tool in the world, set the start there, type a start pose."""
    load_preset(page, bench, QUICK)
    open_folder(page, "Jog & start")
    T0 = bench.live.snapshot().T_workpiece_tool.copy()
    truth0 = bench.live._loaded.session.run.cell.truth().tool_point_world_m.copy()
    set_number(page, "step [mm]", "7.5")
    wait_until(page, lambda: bench.wb.jog.step_mm.value == 7.5, 5, "the 7.5 mm step")
    page.get_by_role("button", name="+z", exact=True).click()  # the table part: world z = wp z
    wait_until(
        page,
        lambda: abs(bench.live.snapshot().T_workpiece_tool[2, 3] - T0[2, 3] - 0.0075) < 1e-4,
        10,
        "the tool 7.5 mm higher",
    )
    T1 = bench.live.snapshot().T_workpiece_tool
    np.testing.assert_allclose(T1[:2, 3], T0[:2, 3], atol=1e-4)  # only z moved
    np.testing.assert_allclose(T1[:3, :3], T0[:3, :3], atol=1e-4)  # the plant settles
    # the plant is really there: the simulated ball moved the same 7.5 mm up
    truth1 = bench.live._loaded.session.run.cell.truth().tool_point_world_m
    np.testing.assert_allclose(truth1 - truth0, [0.0, 0.0, 0.0075], atol=3e-4)
    click_button(page, "Set start here")
    wait_until(
        page,
        lambda: (
            bench.wb.editor.preset.start.tool_in_workpiece.xyz_mm[2]
            == pytest.approx(1000 * T1[2, 3], abs=0.01)
        ),
        5,
        "the start set at the jogged pose",
    )
    # a jog into the part (50 mm towards the disc's centre) is refused, the tool stays
    set_number(page, "step [mm]", "50")
    wait_until(page, lambda: bench.wb.jog.step_mm.value == 50.0, 5, "the 50 mm step")
    page.get_by_role("button", name="+x", exact=True).click()
    wait_until(page, lambda: "jog would put the tool tip" in body_text(page), 10, "the refusal")
    np.testing.assert_allclose(bench.live.snapshot().T_workpiece_tool, T1, atol=1e-9)
    # typed: the start pose as three numbers, committed on Enter
    set_number(page, "start xyz [mm]", "-120, 0, 1.5e1")
    wait_until(
        page,
        lambda: bench.wb.editor.preset.start.tool_in_workpiece.xyz_mm == (-120.0, 0.0, 15.0),
        5,
        "the typed start",
    )
    set_number(page, "start xyz [mm]", "-120, 0")
    wait_until(page, lambda: "is not three numbers" in body_text(page), 5, "the refusal")
    assert bench.wb.editor.preset.start.tool_in_workpiece.xyz_mm == (-120.0, 0.0, 15.0)
    # typed next to the gizmo: the placed frame moves there
    set_number(page, "frame xyz [mm]", "-100, 0, 15")
    set_number(page, "frame rpy [°]", "0, -90, 0")
    wait_until(
        page,
        lambda: (
            bench.wb.teach.placed_T_wp is not None
            and np.allclose(bench.wb.teach.placed_T_wp[:3, 2], [-1.0, 0.0, 0.0], atol=1e-6)
            and np.allclose(bench.wb.teach.placed_T_wp[:3, 3], [-0.1, 0.0, 0.015], atol=1e-9)
        ),
        5,
        "the typed frame placed",
    )
    np.testing.assert_allclose(bench.wb.teach.gizmo.position, [-0.1, 0.0, 0.015], atol=1e-9)


def test_fit_and_reset_camera(bench: Bench, page) -> None:
    load_preset(page, bench, QUICK)
    open_folder(page, "View")
    client = newest_client(bench)
    wp = bench.live.snapshot().body_poses[bench.live.snapshot().body_names.index("workpiece")]
    click_button(page, "Fit part")
    centre = wp[:3] + np.array([0.0, 0.0, 0.015])  # the disc's bounding-box centre
    wait_until(
        page,
        lambda: (
            np.linalg.norm(np.asarray(client.camera.look_at) - centre) < 0.02
            and np.linalg.norm(np.asarray(client.camera.position) - centre) < 1.0
        ),
        5,
        "the camera on the part",
    )
    click_button(page, "Reset view")
    wait_until(
        page,
        lambda: np.linalg.norm(np.asarray(client.camera.position) - centre) > 2.0,
        5,
        "the camera back to the cell view",
    )


def test_collision_error_map_is_drawn_on_an_uploaded_part(bench: Bench, page) -> None:
    """Issue 14: a part that is not an extrusion (a sloped top) goes through V-HACD; ticking
    "Collision error map" colours it by the distance to its collision surface."""
    load_preset(page, bench, QUICK)
    wall = build_workpiece("wall", seed=0)
    v = wall.mesh.vertices.copy()
    top = v[:, 2] > wall.mesh.bounds[1, 2] - 1e-9
    v[top, 2] += 0.05 * (v[top, 1] + 0.15)
    # in millimetres, said so in the New task panel (whose upload button is the first one): the
    # unit is the page's state, which an earlier test may have left at m
    sloped = trimesh.Trimesh(v * 1000.0, wall.mesh.faces, process=False)
    choose(page, "Mesh units", "mm")
    version = bench.live.geometry()[0]
    upload(page, "sloped_wall.stl", sloped.export(file_type="stl"))
    wait_until(
        page,
        lambda: (
            bench.wb.drawn_version > version
            and bench.wb.workpiece is not None
            and bench.wb.workpiece.name.startswith("sloped_wall")
        ),
        60,
        "the uploaded part drawn",
    )
    wp = bench.wb.workpiece
    assert "V-HACD" in wp.description
    open_folder(page, "View")
    wait_until(page, lambda: "Collision surface within" in body_text(page), 10, "the summary")
    assert f"{wp.collision_error_max_m * 1e3:.3f} mm" in body_text(page)
    assert bench.wb.collision.handle is None  # nothing computed until asked for
    page.get_by_text("Collision error map", exact=True).first.click()
    wait_until(page, lambda: bench.wb.collision.handle is not None, 30, "the map drawn")
    err = bench.wb.collision.error_m
    assert len(err) > 1000 and err.max() > 1e-4  # the hulls stand off the part somewhere ...
    assert np.median(err) < 1e-4  # ... but most of it is exact
    wait_until(page, lambda: "map max" in body_text(page), 10, "the map's own figure")
    screenshot_rgb(page, ARTIFACTS / "workbench_collision_error_map.png")
    page.get_by_text("Collision error map", exact=True).first.click()
    wait_until(page, lambda: not bench.wb.collision.handle.visible, 10, "the map hidden")
