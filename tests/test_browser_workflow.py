"""The operator's flow in a real browser (issue 28): files land in the user's folder, a new task
starts clean, slips are caught, refusals stay in the Run panel, figures mean what they say.

One workbench runs in-process for the module, started as `duet serve` starts it — no output
folder given — from an empty working directory, with the user data folder (`$DUET_DATA_DIR`) in
a tmp dir and no `$DUET_USER_PRESETS`: every file the workbench writes must land under the data
folder, none in the working directory. Every wait is a hang guard only.
"""

from __future__ import annotations

import contextlib
import json
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import trimesh
from browser_helpers import (
    body_text,
    choose,
    click_button,
    free_port,
    load_preset,
    open_workbench,
    set_camera,
    set_number,
    set_panel_minimized,
    settled_screenshot,
    text_box,
    upload,
    wait_for_camera_move,
    wait_for_slow_refreshes,
    wait_until,
)

from server.serve import start_workbench
from task_library.overrides import apply_overrides
from task_library.storage import load, save_user_preset

pytestmark = pytest.mark.browser

SPEED = 4.0
ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"
QUICK = "disc_quick"  # disc_single over half the rim (~17 s simulated)
QUICK_OVERRIDES = [
    f"name={QUICK}",
    "moves.track.stop.closed_loop=false",
    "moves.track.stop.angle_deg=180",
]


@dataclass
class Bench:
    wb: object
    live: object
    data: Path  # $DUET_DATA_DIR
    cwd: Path  # the server's working directory

    @property
    def user_dir(self) -> Path:
        return self.data / "presets"


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("workflow")
    data, cwd = tmp / "data", tmp / "cwd"
    cwd.mkdir()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DUET_DATA_DIR", str(data))
        mp.delenv("DUET_USER_PRESETS", raising=False)
        mp.chdir(cwd)
        save_user_preset(apply_overrides(load("disc_single"), QUICK_OVERRIDES))
        wb, live = start_workbench("disc_single", port=free_port(), speed=SPEED)
        try:
            yield Bench(wb, live, data, cwd)
        finally:
            wb.close()
            live.close()


def _drawn(bench: Bench) -> bool:
    """The session holds the editor's task and the 3-D view shows its cell."""
    return (
        bench.live.preset == bench.wb.editor.preset
        and bench.wb.drawn_version == bench.live.geometry()[0]
        and bench.wb.workpiece is not None
    )


def _run_to_the_end(page, bench: Bench) -> dict:
    report = bench.live.snapshot().report_path
    click_button(page, "Run")
    wait_until(
        page,
        lambda: (
            (s := bench.live.snapshot()).state == "done"
            and s.report_path is not None
            and s.report_path != report
            and not s.writing_results
        ),
        180,
        "the run's results",
    )
    snap = bench.live.snapshot()
    return json.loads((Path(snap.report_path).parent / "metrics.json").read_text())


def _block_stl() -> tuple[trimesh.Trimesh, bytes]:
    box = trimesh.creation.box(extents=(0.12, 0.12, 0.03))
    box.apply_translation((0.0, 0.0, 0.015))  # +z up, resting on z = 0, in metres
    return box, box.export(file_type="stl")


def _files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


# --- item 7: user files in the user's folder ---------------------------------------------------
def test_uploads_and_results_land_in_the_user_folder_and_presets_name_uploads_relative(
    bench: Bench, page
) -> None:
    load_preset(page, bench, QUICK)
    m = _run_to_the_end(page, bench)
    assert m["outcome"] == "completed"
    report = Path(bench.live.snapshot().report_path)
    assert report.is_relative_to(bench.data / "live"), f"results outside the data folder: {report}"

    box, stl = _block_stl()
    choose(page, "Mesh units", "m")
    upload(page, "block.stl", stl)
    wait_until(
        page,
        lambda: bench.wb.editor.preset.cell.workpiece.endswith(".stl") and _drawn(bench),
        60,
        "the uploaded mesh proposed and drawn",
    )
    reference = bench.wb.editor.preset.cell.workpiece
    assert reference.startswith("uploads/block-"), reference  # relative to the user folder
    assert bench.wb.editor.base_dir == bench.user_dir.resolve()
    assert (bench.user_dir / reference).is_file()
    np.testing.assert_allclose(bench.wb.workpiece.mesh.bounds, box.bounds, atol=1e-6)

    save = text_box(page, "Save as")
    save.fill("block_task")
    save.press("Enter")
    click_button(page, "Save user preset")
    saved = bench.user_dir / "block_task.toml"
    wait_until(page, saved.is_file, 10, "the saved preset")
    assert tomllib.loads(saved.read_text())["cell"]["workpiece"] == reference

    load_preset(page, bench, QUICK)  # another part, then the saved task back from its file
    wait_until(page, lambda: _drawn(bench) and bench.wb.workpiece.seam is not None, 30, "disc")
    load_preset(page, bench, "block_task")
    wait_until(page, lambda: _drawn(bench), 30, "the saved task's part drawn")
    np.testing.assert_allclose(bench.wb.workpiece.mesh.bounds, box.bounds, atol=1e-6)
    assert not bench.live.snapshot().problems or all(
        "workpiece" not in p for p in bench.live.snapshot().problems
    ), bench.live.snapshot().problems
    assert os.listdir(bench.cwd) == [], f"written into the working directory: {_files(bench.cwd)}"


# --- item 3: a new task starts clean -----------------------------------------------------------
def _nodes(bench: Bench) -> set[str]:
    """The scene's node names as the server holds them (what any new page is sent)."""
    return set(bench.wb.server.scene._handle_from_node_name)


def _newest_client(bench: Bench):
    clients = bench.wb.server.get_clients()
    return clients[max(clients)]


def _left_from_the_last_task(page, bench: Bench, part: str) -> list[str]:
    """What of an earlier task still shows after the part changed to `part`."""
    wb, left = bench.wb, []
    if wb.teach.placed_T_wp is not None or wb.teach.gizmo is not None:
        left.append("the click (task frame gizmo)")
    if "Task frame in workpiece" in body_text(page):
        left.append("the click's text in Teach")
    if wb.run.last_metrics is not None or wb.run.metrics.content:
        left.append(f"the last run's figures: {wb.run.metrics.content!r}")
    if not page.get_by_role("button", name="Download report", exact=True).is_disabled():
        left.append("Download report enabled")
    buf = list(wb.plots._buf)
    if len(buf) > 1 or any(p.visible for p in wb.plots.forces):
        left.append(f"plots with {len(buf)} samples")
    if np.any(wb.overlays.trace.points != 0):
        left.append("the last run's tool path")
    if text_box(page, "Save as").input_value() != f"taught_{part}":
        left.append(f"Save as {text_box(page, 'Save as').input_value()!r}")
    preset_box = page.get_by_label("Preset", exact=True)
    if preset_box.input_value() != "(new task, not saved)":
        left.append(f"Preset shows {preset_box.input_value()!r}")
    status = wb.new_task.status.content
    if part not in status:
        left.append(f"the proposal text names another part: {status!r}")
    return left


def test_a_new_part_starts_a_clean_task_three_times_in_one_page(bench: Bench, browser, page):
    load_preset(page, bench, QUICK)
    wait_until(page, lambda: _drawn(bench), 30, "the disc drawn")
    wait_for_slow_refreshes(page, bench.wb)  # the overlays drawn from the new cell too
    start_nodes = _nodes(bench)
    m = _run_to_the_end(page, bench)  # figures, a report, plots and a tool path to leave behind
    assert m["outcome"] == "completed"
    wait_until(page, lambda: bench.wb.run.last_metrics is not None, 10, "the run's figures")
    assert np.any(bench.wb.overlays.trace.points != 0) and len(bench.wb.plots._buf) > 5

    _, stl = _block_stl()
    for k, (part, act) in enumerate(
        (
            ("star", lambda: choose(page, "Part", "star")),
            ("block", lambda: (choose(page, "Mesh units", "m"), upload(page, "block.stl", stl))),
            ("disc", lambda: choose(page, "Part", "disc")),
        )
    ):
        # an operator's click on the part first (typed in Teach: the frame is placed)
        text_box(page, "frame xyz [mm]").wait_for()
        set_number(page, "frame xyz [mm]", "-100, 0, 15" if k != 1 else "-60, 0, 15")
        wait_until(page, lambda: bench.wb.teach.placed_T_wp is not None, 10, "the typed frame")
        version = bench.live.geometry()[0]
        act()
        wait_until(
            page,
            lambda v=version: bench.live.geometry()[0] > v and _drawn(bench),
            120,
            f"the task on {part} drawn",
        )
        with contextlib.suppress(AssertionError):  # the pusher clears at its next rebuild
            wait_until(
                page, lambda p=part: not _left_from_the_last_task(page, bench, p), 10, "clean"
            )
        left = _left_from_the_last_task(page, bench, part)
        assert not left, f"after the change to {part}, still there: {left}"
    assert bench.wb.editor.preset.cell.workpiece == "disc"
    with contextlib.suppress(AssertionError):  # the overlays' next refreshes; else fails below
        wait_until(page, lambda: _nodes(bench) == start_nodes, 10, "the first task's nodes")
    assert _nodes(bench) == start_nodes, (
        f"left over: {sorted(_nodes(bench) - start_nodes)}; "
        f"missing: {sorted(start_nodes - _nodes(bench))}"
    )
    # what this page draws after three parts is what a fresh page draws (no stale pieces)
    old_id = max(bench.wb.server.get_clients())
    fresh = open_workbench(browser, bench.wb.url)
    try:
        shots = []
        for p in (page, fresh):
            set_panel_minimized(p, True)
            # toasts are per page (the old one has the run's): out of the comparison
            p.add_style_tag(content=".mantine-Notification-root { display: none !important; }")
        clients = bench.wb.server.get_clients()
        snap = bench.live.snapshot()
        part_at = np.asarray(snap.body_poses[snap.body_names.index("workpiece")][:3])
        for cid, p in ((old_id, page), (max(clients), fresh)):  # both from the same place
            set_camera(p, clients[cid], part_at + np.array([-0.35, -0.55, 0.45]), part_at)
        for name, p in (("old", page), ("fresh", fresh)):
            shots.append(settled_screenshot(p, ARTIFACTS / f"new_task_clean_{name}.png"))
        differs = np.abs(shots[0] - shots[1]).max(axis=2) > 0.1
        differs[:90, 290:] = False  # the folded panel's bar and its tooltip ("Expand")
        assert differs.mean() < 0.002, f"{differs.mean():.2%} of the 3-D view differs"
    finally:
        fresh.close()


# --- item 8: slips caught ----------------------------------------------------------------------
def _move_shown(page) -> str:
    """The move the page's Move dropdown shows (its DOM)."""
    return page.get_by_label("Move", exact=True).input_value()


def _toasts(page) -> str:
    return " | ".join(page.locator(".mantine-Notification-root").all_inner_texts())


def test_slips_are_caught_and_said_in_the_operators_words(bench: Bench, page) -> None:
    load_preset(page, bench, QUICK)
    # an empty number field says so, and keeps the value it had
    speed = bench.wb.new_task.speed.value
    set_number(page, "speed [mm/s]", "")
    wait_until(page, lambda: "the field is empty" in _toasts(page), 10, "the empty field's note")
    assert "speed [mm/s]: the field is empty" in _toasts(page)
    assert bench.wb.new_task.speed.value == speed
    wait_until(
        page, lambda: text_box(page, "speed [mm/s]").input_value() != "", 5, "the value back"
    )
    # a refusal by the schema names the label the operator sees, not the schema path
    before = bench.wb.editor.preset
    set_number(page, "gain [1/s]", "-1")
    wait_until(page, lambda: "gain [1/s] (move " in _toasts(page), 10, "the gain's refusal")
    toasts = _toasts(page)
    assert "tracking.gain_per_s" not in toasts and "moves." not in toasts, toasts
    assert bench.wb.editor.preset == before
    # a proposal and a mesh split show progress while they work, then what they did
    n = len(bench.wb.guard.progress_log)
    choose(page, "Part", "star")
    wait_until(page, lambda: _drawn(bench) and bench.wb.workpiece.name == "star", 60, "star")
    _, stl = _block_stl()
    choose(page, "Mesh units", "m")
    upload(page, "block.stl", stl)
    wait_until(page, lambda: "block.stl:" in _toasts(page), 60, "the import's outcome")
    wait_until(page, lambda: "Proposed on block.stl" in _toasts(page), 60, "the proposal")
    log = bench.wb.guard.progress_log[n:]
    titles = [(t, loading) for t, _b, loading in log]
    assert ("New task", True) in titles and ("Mesh", True) in titles, log
    mesh_start = titles.index(("Mesh", True))
    assert any(t == "Mesh" and not loading for t, loading in titles[mesh_start:]), log
    assert any("splitting it into convex pieces" in b for _t, b, _l in log), log
    # toasts render their Markdown: no literal ** or ` anywhere on the page
    text = body_text(page)
    assert "**" not in text and "`" not in text, [ln for ln in text.splitlines() if "*" in ln]


# --- item 2: refusals and problems stay, next to their fields ---------------------------------
def test_refusals_and_problems_stay_next_to_their_fields_until_their_cause_changes(
    bench: Bench, page
) -> None:
    wb = bench.wb
    load_preset(page, bench, QUICK)
    choose(page, "Move", "2. track")
    y = wb.directions.values["y"]
    # a typed value refused: the refusal stays under the field until a value is accepted
    gain = next(
        h
        for h in wb.move_views.of().form._fields.values()
        if getattr(h, "label", "") == "gain [1/s]"
    )
    set_number(page, "gain [1/s]", "-1")
    wait_until(page, lambda: "gain [1/s] (move track):" in gain.note, 10, "the note under gain")
    assert "greater than 0" in gain.note and "tracking.gain_per_s" not in gain.note
    # a problem of the check before Run: in the Run panel in the operator's words, under its field
    set_number(page, "y [N]", "-20")  # pulls the tool off the disc's rim
    wait_until(page, lambda: "pulls the tool away" in body_text(page), 30, "the flagged sign")
    assert "y [N] (move track):" in wb.run.check.content, wb.run.check.content
    assert "moves.1.directions" not in body_text(page)
    wait_until(page, lambda: "pulls the tool away" in y.note, 10, "the note under y [N]")
    assert "gain [1/s] (move track):" in gain.note  # still: its cause has not changed
    # Run refused: the refusal stays in the Run panel, and the panel never says ✓
    click_button(page, "Run")
    wait_until(page, lambda: wb.run.refused is not None, 20, "Run refused")
    wait_until(page, lambda: "Run refused:" in body_text(page), 10, "the refusal shown")
    assert "y [N] (move track)" in wb.run.refusal.content, wb.run.refusal.content
    click_button(page, "Reset")  # another command succeeds: the session forgets its last error
    wait_until(page, lambda: bench.live.snapshot().last_error is None, 10, "the error cleared")
    wait_for_slow_refreshes(page, wb, 3)  # the panel's next few refreshes
    assert "Run refused:" in wb.run.refusal.content and "✓" not in wb.run.check.content
    assert "pulls the tool away" in y.note
    # the cause changes: the sign fixed, the gain accepted — every note goes, Run runs
    set_number(page, "y [N]", "20")
    set_number(page, "gain [1/s]", "4")
    wait_until(page, lambda: wb.editor.preset.moves[1].tracking.gain_per_s == 4.0, 10, "gain 4")
    wait_until(page, lambda: not gain.note, 10, "the gain's note gone")
    wait_until(page, lambda: "✓ checked" in wb.run.check.content, 30, "the edited task checked")
    wait_until(page, lambda: not y.note, 10, "the note under y [N] gone")
    click_button(page, "Run")
    wait_until(page, lambda: bench.live.snapshot().state == "running", 30, "the run")
    wait_until(page, lambda: not wb.run.refusal.content, 10, "the refusal gone")
    click_button(page, "Stop")
    wait_until(page, lambda: bench.live.snapshot().state in ("idle", "done"), 30, "stopped")


# --- item 4: figures that mean what they say ---------------------------------------------------
def test_run_summary_quotes_the_tracking_move_and_the_live_panel_its_figures(
    bench: Bench, page
) -> None:
    wb = bench.wb
    load_preset(page, bench, QUICK)
    click_button(page, "Run")
    wait_until(page, lambda: bench.live.snapshot().move_name == "track", 60, "the track move")
    wait_until(page, lambda: len(wb.run.live_figures.orientation) >= 5, 60, "live samples")
    live = wb.run.live.content
    assert "orientation error RMS" in live and "max" in live, live
    assert all(0.0 <= a < 90.0 for a in wb.run.live_figures.orientation)
    wait_until(
        page,
        lambda: (s := bench.live.snapshot()).state == "done" and s.metrics is not None,
        120,
        "the run's end",
    )
    m = bench.live.snapshot().metrics
    wait_until(page, lambda: wb.run.last_metrics is m, 10, "the figures shown")
    track = next(mv for mv in m["moves"] if mv["name"] == "track")
    retract = m["moves"][-1]
    assert retract["name"] == "retract" and retract["reason"] != track["reason"]
    wait_until(page, lambda: "Run completed" in _toasts(page), 10, "the summary toast")
    toast = next(t for t in page.locator(".mantine-Notification-root").all_inner_texts()
                 if "Run completed" in t)  # fmt: skip
    assert f"track completed ({track['reason']})" in toast, toast
    assert retract["reason"] not in toast, toast
    tr = m["tracking"]
    assert f"coverage of the whole contour (open pass) {tr['coverage']:.3f}" in toast
    assert f"max {tr['orientation_error_max_deg']:.2f}°" in toast
    text = body_text(page)
    assert f"orientation error max: {tr['orientation_error_max_deg']:.2f}°" in text
    assert "orientation error RMS" in wb.run.live.content  # the live line stays after the run
    report = Path(bench.live.snapshot().report_path).read_text()
    assert "<details><summary>metrics.json" in report  # the raw figures behind a fold

    # deburring: the live panel shows the burr left where the cutter passed and the cutting
    # force's error while it cuts
    load_preset(page, bench, "deburr_dual")
    click_button(page, "Run")
    wait_until(page, lambda: bench.live.snapshot().move_name == "deburr", 60, "the deburr move")
    wait_until(
        page,
        lambda: len(wb.run.live_figures.cutting) >= 5 and wb.run.live_figures.burr_left_mm,
        120,
        "live deburring figures",
    )
    live = wb.run.live.content
    assert "residual burr where cut, max" in live and "cutting-force error RMS" in live, live
    plant = bench.live._loaded.session.run.cell.process.burr
    assert wb.run.live_figures.burr_left_mm <= 1000.0 * plant.initial_m.max()
    click_button(page, "Stop")
    wait_until(page, lambda: bench.live.snapshot().state == "done", 60, "the controlled stop")


def test_the_report_draws_the_path_at_equal_scales() -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    from server.session.report import set_equal_aspect

    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    pts = np.array([[0.0, 0.0, 9.66], [100.0, 40.0, 9.80]])  # a flat path: z spans 0.14 mm
    set_equal_aspect(ax, pts)
    spans = [np.ptp(lim) for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    np.testing.assert_allclose(spans, 100.0)
    plt.close(fig)


# --- item 5: the contact in view ---------------------------------------------------------------
def test_the_contact_in_view_follow_see_through_and_arrows_outside_the_part(bench: Bench, page):
    from browser_helpers import open_folder

    from web_panels.picking import pose_matrix
    from web_panels.scene_view import SEE_THROUGH_OPACITY

    wb = bench.wb
    load_preset(page, bench, "ring_3d_dual")  # the part arm holds the part up to the tool arm
    wait_until(page, lambda: _drawn(bench), 60, "the cell drawn")
    assert wb.scene.opacities() and not any(wb.scene.opacities().values())
    open_folder(page, "View")
    page.get_by_label("Follow the contact", exact=True).check()
    wait_until(page, lambda: wb.overlays.follow.value, 10, "following on")
    click_button(page, "Run")
    wait_until(page, lambda: bench.live.snapshot().move_name == "track", 120, "the track move")
    wait_until(
        page,
        lambda: all(o == SEE_THROUGH_OPACITY for o in wb.scene.opacities().values()),
        10,
        "the part arm see-through",
    )
    client = _newest_client(bench)

    def aimed() -> bool:  # the browser's own camera (it reports it back) looks at the contact
        target = bench.live.snapshot().T_world_task[:3, 3]
        return float(np.linalg.norm(np.asarray(client.camera.look_at) - target)) < 0.01

    wait_until(page, aimed, 30, "the camera on the contact")
    wait_until(
        page,
        lambda: float(np.linalg.norm(bench.live.snapshot().wrench_task[:3])) > 5.0,
        30,
        "a contact force",
    )
    wait_for_slow_refreshes(page, wb)  # the slow overlays drawn from a state in contact
    snap = bench.live.snapshot()
    T_wt = snap.T_world_task
    T_world_wp = pose_matrix(snap.body_poses[snap.body_names.index("workpiece")])
    mesh = wb.workpiece.mesh

    def depth_in_part(p_task: np.ndarray) -> float:
        """Signed distance of a point in task axes from the part's surface (+: inside)."""
        p_world = T_wt[:3, :3] @ p_task + T_wt[:3, 3]
        p_wp = np.linalg.inv(T_world_wp) @ np.append(p_world, 1.0)
        return float(trimesh.proximity.signed_distance(mesh, p_wp[None, :3])[0])

    push = np.asarray(wb.overlays.push.points)
    assert wb.overlays.pushes and np.allclose(push[:, 1], 0.0)  # each ends at the contact
    assert all(depth_in_part(a) < 0.0 for a in push[:, 0]), "a push arrow starts in the part"
    force = np.asarray(wb.overlays.force.points)
    assert np.allclose(force[0, 1], 0.0) and depth_in_part(force[0, 0]) < 0.0
    assert wb.overlays.force_label.visible and "measured" in wb.overlays.force_label.text
    click_button(page, "Stop")
    wait_until(page, lambda: bench.live.snapshot().state == "done", 60, "the controlled stop")
    wait_until(
        page, lambda: not any(wb.scene.opacities().values()), 10, "the part arm opaque again"
    )
    page.get_by_label("Follow the contact", exact=True).uncheck()


def test_the_burr_map_reads_from_the_fitted_view(bench: Bench, page) -> None:
    from browser_helpers import open_folder

    load_preset(page, bench, "deburr_dual")
    wait_until(page, lambda: _drawn(bench) and bench.wb.burr.handle is not None, 60, "burr map")
    open_folder(page, "View")
    client = _newest_client(bench)
    wait_for_camera_move(page, client, lambda: click_button(page, "Fit part"), "Fit part")
    set_panel_minimized(page, True)
    rgb = settled_screenshot(page, ARTIFACTS / "burr_map_fitted.png")
    set_panel_minimized(page, False)
    r, g, b = (rgb[..., k] * 255.0 for k in range(3))
    # the uncut burr's red as the bars render (blended: ~235, 130, 110), not the orange arm's
    red = (r > 180) & (r - g > 70) & (np.abs(g - b) < 45)
    red[:230, :290] = False  # toasts
    red[340:, :70] = False  # the axes gizmo's red x
    print(f"burr map: {int(red.sum())} pixels of the burr's red in the fitted view")
    assert red.sum() >= 300, f"only {int(red.sum())} burr pixels in the fitted view"


# --- item 6 (part): what one browser types is never committed by another ----------------------
def test_each_browser_shows_and_edits_its_own_move(bench: Bench, browser, page) -> None:
    """issue 28 item 6: the selected move is per browser. A selects move 2, B move 1: each
    page's dropdown and form keep its own move; B's edit of move 1 reaches the task, and A's
    form, on move 2, stays as it was; Teach's Apply in A lands on A's move and the move frame B
    types on B's; a commit to a field A shows refreshes it."""
    wb = bench.wb
    load_preset(page, bench, QUICK)
    a_id = max(wb.server.get_clients())
    other = open_workbench(browser, wb.url)
    b_id = max(wb.server.get_clients())
    try:
        a, b = wb.move_views.of(a_id), wb.move_views.of(b_id)
        choose(page, "Move", "2. track")
        wait_until(page, lambda: a.view.selected == 1, 10, "A on move 2")
        choose(other, "Move", "1. approach")
        wait_until(other, lambda: b.view.selected == 0, 10, "B on move 1")
        track, approach = wb.editor.preset.moves[1], wb.editor.preset.moves[0]

        def shows(pg, label: str, value: float) -> bool:
            box = text_box(pg, label)
            return box.count() > 0 and float(box.input_value()) == value

        # the DOM of each page: its own dropdown, and its form holds its own move's values
        wait_until(page, lambda: shows(page, "y [N]", track.directions.y.force_n), 10, "A: y")
        wait_until(
            other, lambda: shows(other, "y [mm/s]", approach.directions.y.velocity_mm_s), 10, "B"
        )
        assert _move_shown(page) == "2. track" and _move_shown(other) == "1. approach"
        assert text_box(page, "Name").input_value() == "track"
        assert text_box(other, "Name").input_value() == "approach"
        assert shows(page, "x [mm/s]", track.directions.x.velocity_mm_s)
        assert text_box(page, "y [mm/s]").count() == 0 and text_box(other, "y [N]").count() == 0
        assert a.directions.values["y"].value == track.directions.y.force_n
        assert b.directions.values["y"].value == approach.directions.y.velocity_mm_s
        # the move panels sit where they belong in each page: after Presets, before Redundancy
        for pg in (page, other):
            text = body_text(pg)
            assert text.index("Presets") < text.index("Directions (task frame)")
            assert text.index("Directions (task frame)") < text.index("Redundancy")
        # B edits move 1: the task has it; A's form, on move 2, is unchanged
        set_number(other, "y [mm/s]", "12")
        wait_until(
            other, lambda: wb.editor.preset.moves[0].directions.y.velocity_mm_s == 12.0, 10, "B's"
        )
        assert wb.editor.preset.moves[1] == track  # move 2 untouched
        page.wait_for_timeout(500)
        assert _move_shown(page) == "2. track" and a.view.selected == 1
        assert shows(page, "y [N]", track.directions.y.force_n)
        assert text_box(page, "Name").input_value() == "track"
        # the actions on "the selected move" outside the move panels are the acting browser's
        # too: the move selected last anywhere is B's move 1, A's Apply in Teach lands on A's
        # move 2, and B's typed move frame (B's Directions panel) on B's move 1
        for label, index in (("2. track", 1), ("1. approach", 0)):  # B selects last
            choose(other, "Move", label)
            wait_until(other, lambda i=index: b.view.selected == i, 10, f"B on {label}")
        assert wb.editor.selected == 0 and a.view.selected == 1
        # a frame placed in Teach, typed: a value the field does not hold already (an earlier
        # test may have typed one; the same value again changes nothing and places nothing)
        typed = (
            (-100.0, 0.0, 15.0)
            if wb.teach.typed_xyz.value != (-100.0, 0.0, 15.0)
            else (-100.0, 0.0, 14.0)
        )
        wb.teach.placed_T_wp = None
        set_number(page, "frame xyz [mm]", ", ".join(f"{v:g}" for v in typed))
        wait_until(page, lambda: wb.teach.placed_T_wp is not None, 10, "the typed frame")
        choose(page, "Attach to", "tool")  # a tracking move's frame turns with the tool
        click_button(page, "Apply to selected move")

        def frame_mm(i: int) -> np.ndarray:
            return np.asarray(wb.editor.preset.moves[i].task_frame.pose.xyz_mm, dtype=float)

        wait_until(
            page, lambda: wb.editor.preset.moves[1].task_frame != track.task_frame, 10, "A's Apply"
        )
        applied = frame_mm(1)
        assert wb.editor.preset.moves[0].task_frame == approach.task_frame  # B's move untouched
        set_number(other, "move frame xyz [mm]", "1, 2, 3")
        wait_until(other, lambda: np.allclose(frame_mm(0), (1, 2, 3)), 10, "B's move frame")
        np.testing.assert_array_equal(frame_mm(1), applied)  # A's move keeps A's frame
        # A on move 1 sees B's value; B's next commit to a field A shows refreshes A's field
        choose(page, "Move", "1. approach")
        wait_until(page, lambda: shows(page, "y [mm/s]", 12.0), 10, "A sees B's 12")
        assert _move_shown(other) == "1. approach" and b.view.selected == 0
        set_number(other, "y [mm/s]", "14")
        wait_until(page, lambda: shows(page, "y [mm/s]", 14.0), 10, "A refreshed to B's 14")
        assert wb.editor.preset.moves[0].directions.y.velocity_mm_s == 14.0
    finally:
        other.close()


def test_half_typed_text_is_never_committed_by_another_browser(bench: Bench, browser, page):
    wb = bench.wb
    load_preset(page, bench, QUICK)
    choose(page, "Move", "2. track")
    a_id = max(wb.server.get_clients())
    other = open_workbench(browser, wb.url)

    def b_id() -> int:
        return max(wb.server.get_clients())

    try:
        gain = next(
            h
            for h in wb.move_views.of(a_id).form._fields.values()
            if getattr(h, "label", "") == "gain [1/s]"
        )

        def track_gain() -> float:
            return wb.editor.preset.moves[1].tracking.gain_per_s

        assert track_gain() == 8.0
        # each browser its own move: B opens on the first; B selects the track move too
        wait_until(other, lambda: _move_shown(other) == "1. approach", 10, "B on move 1")
        assert _move_shown(page) == "2. track"
        choose(other, "Move", "2. track")
        wait_until(other, lambda: wb.move_views.of(b_id()).view.selected == 1, 10, "B on track")
        # A half-types 7; B presses Enter in its own field: B's text is committed (unchanged),
        # A's is not, and A's draft stays in A's field
        page.wait_for_timeout(100)
        text_box(page, "gain [1/s]").fill("7")
        wait_until(page, lambda: gain.typer_id == a_id, 10, "A's draft")
        other.wait_for_timeout(100)
        text_box(other, "gain [1/s]").press("Enter")
        other.wait_for_timeout(1000)  # past the submit's grace
        assert track_gain() == 8.0 and gain.dirty and gain.typer_id == a_id
        assert text_box(page, "gain [1/s]").input_value() == "7"
        # A types 7 and commits it; then half-types 6.5; B's action does not commit A's draft,
        # and B's undo, which changes the field, tells A that what A typed was replaced
        set_number(page, "gain [1/s]", "7")
        wait_until(page, lambda: track_gain() == 7.0, 10, "A's 7 committed")
        wait_until(page, lambda: text_box(page, "gain [1/s]").input_value() == "7.0", 10, "7.0")
        page.wait_for_timeout(300)  # the operator's pace: the refresh has settled
        text_box(page, "gain [1/s]").fill("6.5")
        wait_until(
            page,
            lambda: gain.typer_id == a_id,
            10,
            "A's second draft",
        )
        click_button(other, "Undo")
        wait_until(page, lambda: track_gain() == 8.0, 10, "B's undo")
        wait_until(page, lambda: "('6.5') was replaced" in _toasts(page), 10, "A told")
        assert "('6.5') was replaced" not in _toasts(other)
        page.wait_for_timeout(500)
        assert track_gain() == 8.0, "A's draft was committed by B's action"
    finally:
        other.close()


def test_a_force_gain_outside_the_physics_is_flagged_under_its_field(bench: Bench, page) -> None:
    """issue 28's slip: 1e-3 typed for 8 in the force gain was accepted and the check said ✓."""
    from browser_helpers import open_folder

    wb = bench.wb
    load_preset(page, bench, QUICK)
    choose(page, "Move", "2. track")
    open_folder(page, "Gains & limits")
    kf = next(
        h
        for h in wb.move_views.of().form._fields.values()
        if getattr(h, "label", "") == "force gain k_f [1/s]"
    )
    set_number(page, "force gain k_f [1/s]", "1e-3")
    wait_until(page, lambda: wb.editor.preset.moves[1].gains.force_gain_per_s == 1e-3, 10, "k_f")
    wait_until(page, lambda: "3/k_f = 3e+03 s" in wb.run.check.content, 30, "the flagged gain")
    assert "force gain k_f [1/s] (move track):" in wb.run.check.content
    wait_until(page, lambda: "3/k_f = 3e+03 s" in kf.note, 10, "the note under the field")
    click_button(page, "Run")
    wait_until(page, lambda: wb.run.refused is not None, 20, "Run refused")
    assert "3/k_f = 3e+03 s" in wb.run.refusal.content and "✓" not in wb.run.check.content
    assert bench.live.snapshot().state == "idle"
    set_number(page, "force gain k_f [1/s]", "8")
    wait_until(page, lambda: "✓ checked" in wb.run.check.content, 30, "checked again")
    wait_until(page, lambda: not kf.note, 10, "the note gone")
