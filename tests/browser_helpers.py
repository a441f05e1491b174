"""Helpers for the browser tests: Debian chromium via Playwright, and viser's DOM.

viser's websocket lives in a Web Worker, which Playwright cannot observe, so tests act on the
DOM (labels carry `for=` ids, so `get_by_label` finds inputs) and check results on the Python
side. Everything waits with bounded polls: a hung browser fails a test, it never hangs it.
"""

from __future__ import annotations

import contextlib
import io
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from matplotlib import image as mpimg
from playwright.sync_api import BrowserContext, Page, sync_playwright

CHROMIUM = "/usr/bin/chromium"
VIEWPORT = {"width": 640, "height": 400}  # software WebGL: ~22 fps here vs ~12 at 1280×800
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def chromium(profile_dir: Path) -> Iterator[BrowserContext]:
    """A headless chromium with a fresh profile (Playwright passes it as --user-data-dir)."""
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(profile_dir), executable_path=CHROMIUM, args=FLAGS, viewport=VIEWPORT
        )
        try:
            yield ctx
        finally:
            ctx.close()


def open_workbench(ctx: BrowserContext, url: str, timeout_s: float = 30.0) -> Page:
    page = ctx.new_page()
    page.set_default_timeout(timeout_s * 1000)
    page.goto(url)
    page.wait_for_selector("canvas")
    page.get_by_label("z mode", exact=True).wait_for()  # the GUI has arrived over the websocket
    return page


# A wait's timeout guards against a hang, it does not measure speed: a loaded machine may take
# many times longer than an idle one for the same page round trip, so no wait gives up sooner
# than this (a test whose limit *is* the check says so: `bound=True`)
HANG_GUARD_FLOOR_S = 60.0


def wait_until(
    page: Page, pred: Callable[[], object], timeout_s: float, what: str, *, bound: bool = False
) -> float:
    """Poll `pred` (Python side or DOM) every 50 ms; returns the seconds it took. Fails after
    `timeout_s`, or at the earliest after `HANG_GUARD_FLOOR_S` unless `bound`."""
    if not bound:
        timeout_s = max(timeout_s, HANG_GUARD_FLOOR_S)
    t0 = time.perf_counter()
    while True:
        if pred():
            return time.perf_counter() - t0
        if time.perf_counter() - t0 > timeout_s:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        page.wait_for_timeout(50)


def choose(page: Page, label: str, option: str) -> None:
    """Pick `option` in the viser dropdown labelled `label`."""
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


# viser's client sends every GUI message through one latest-wins throttle of this period: a
# message sent within it after another replaces the one still waiting (see number_field.py)
CLIENT_THROTTLE_MS = 50


def set_number(page: Page, label: str, value: float | str) -> None:
    """Type `value` (the exact string) into the number field labelled `label`, then Enter —
    at a person's pace: the text and the Enter each leave the client's throttle window first
    (a script acting within 50 ms of its previous action would lose the text)."""
    box = text_box(page, label)
    page.wait_for_timeout(2 * CLIENT_THROTTLE_MS)
    box.fill(str(value))
    page.wait_for_timeout(2 * CLIENT_THROTTLE_MS)
    box.press("Enter")


def text_box(page: Page, label: str):
    """The text input labelled `label` (viser's text inputs have no id for `for=` to point at,
    so `get_by_label` cannot find them: go from the label to the input in its row)."""
    return page.locator(
        f"xpath=//label[normalize-space()='{label}']/ancestor::div[.//input][1]//input"
    ).first


def open_folder(page: Page, title: str) -> None:
    """Expand a folded GUI folder (its open state is per browser tab, not shared)."""
    page.get_by_text(title, exact=True).first.click()
    page.wait_for_timeout(300)  # the collapse animation


def click_button(page: Page, name: str) -> None:
    page.get_by_role("button", name=name, exact=True).click()


def body_text(page: Page) -> str:
    return page.inner_text("body")


def set_panel_minimized(page: Page, minimized: bool) -> None:
    """Fold the docked control panel away (the 3-D view gets the whole viewport) or back.

    viser's toggle is labelled by what it does: "Minimize panel" while open, "Expand panel"
    while folded.
    """
    toggle = page.get_by_label("Minimize panel" if minimized else "Expand panel", exact=True)
    if toggle.count():
        toggle.first.click()
    other = "Expand panel" if minimized else "Minimize panel"
    page.get_by_label(other, exact=True).first.wait_for()
    page.wait_for_timeout(300)  # the canvas resizes


def screenshot_rgb(page: Page, path: Path) -> np.ndarray:
    """Save a PNG screenshot and return it as (H, W, 3) floats in [0, 1]."""
    path.parent.mkdir(parents=True, exist_ok=True)
    png = page.screenshot(path=str(path))
    return np.asarray(mpimg.imread(io.BytesIO(png), format="png"))[..., :3]


def upload(
    page: Page, name: str, content: bytes, mime_type: str = "application/octet-stream"
) -> None:
    """Send a file through the (only) viser upload button, as a file chooser would."""
    page.locator("input[type=file]").first.set_input_files(
        files=[{"name": name, "mimeType": mime_type, "buffer": content}]
    )


def load_preset(page: Page, bench, name: str) -> None:
    """Load `name` through the Presets panel and wait until the session has it, idle (`bench`:
    the test module's workbench, with .wb and .live)."""
    choose(page, "Preset", name)
    click_button(page, "Load into editor")
    if bench.wb.editor.dirty:  # the editor holds another test's edits: Load asks first
        confirm = page.get_by_role("button", name="Load anyway", exact=True)
        confirm.wait_for(timeout=5000)
        confirm.click()
    wait_until(
        page,
        lambda: (
            bench.live.preset.name == name
            and bench.live.snapshot().state == "idle"
            and bench.wb.editor.preset == bench.live.preset
        ),
        30,
        f"{name} loaded",
    )


class Bench:
    """A test module's workbench: `wb` (the viser workbench) and `live` (its live session)."""

    def __init__(self, wb, live) -> None:
        self.wb, self.live = wb, live


@contextlib.contextmanager
def serve_bench(
    tmp: Path,
    speed: float,
    *,
    own_user_presets: bool = True,
    before: Callable[[], None] | None = None,
    preset: str = "disc_single",
) -> Iterator[Bench]:
    """A workbench on a free loopback port for a test module, its user data under `tmp`
    (`$DUET_DATA_DIR`; with `own_user_presets` its user presets in `tmp/user_presets`, else in
    the data folder's), `before()` called in that environment before it starts."""
    import pytest

    from server.serve import start_workbench

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DUET_DATA_DIR", str(tmp / "data"))
        if own_user_presets:
            mp.setenv("DUET_USER_PRESETS", str(tmp / "user_presets"))
        else:
            mp.delenv("DUET_USER_PRESETS", raising=False)
        if before is not None:
            before()
        wb, live = start_workbench(preset, port=free_port(), speed=speed)
        try:
            yield Bench(wb, live)
        finally:
            wb.close()
            live.close()


def newest_client(wb):
    """The browser that connected last (each test's page)."""
    clients = wb.server.get_clients()
    return clients[max(clients)]


def workbench_drawn(wb, live) -> bool:
    """The 3-D view shows the session's current cell (the click handler is on its part)."""
    return wb.drawn_version == live.geometry()[0] and wb.workpiece is not None


def wait_for_slow_refreshes(page: Page, wb, n: int = 2) -> None:
    """Wait until the workbench's pusher has done `n` more slow refreshes (panels, plots,
    overlays: `Workbench.slow_refreshes`), so what a change leads to has been drawn."""
    target = wb.slow_refreshes + n
    wait_until(page, lambda: wb.slow_refreshes >= target, 10, f"{n} slow refreshes")


class CameraReports:
    """The camera positions a browser reports (viser's `camera.on_update`) from now on."""

    def __init__(self, client) -> None:
        self._seen: list[np.ndarray] = []
        self._lock = threading.Lock()
        client.camera.on_update(self._on_update)

    def _on_update(self, camera) -> None:
        with self._lock:
            self._seen.append(np.asarray(camera.position, dtype=float))

    def has(self, position, tol_m: float = 1e-3) -> bool:
        with self._lock:
            return any(np.linalg.norm(p - np.asarray(position)) < tol_m for p in self._seen)


def set_camera(page: Page, client, position, look_at) -> None:
    """Give the browser `client` (page `page`) a camera and wait until it reports it back: the
    view is then drawn from there (a fixed wait was too short beside a CPU hog)."""
    reports = CameraReports(client)
    with client.atomic():
        client.camera.position = tuple(position)
        client.camera.look_at = tuple(look_at)  # after the position: viser moves look_at with it
    wait_until(page, lambda: reports.has(position), 10, "the browser's camera at the new view")


def wait_for_camera_move(page: Page, client, act: Callable[[], None], what: str) -> None:
    """`act()` (a click that moves the camera, e.g. Fit part), then wait until the server has
    moved `client`'s camera and the browser has reported the new camera back."""
    before = np.asarray(client.camera.position, dtype=float)
    reports = CameraReports(client)
    act()
    wait_until(
        page,
        lambda: np.linalg.norm(np.asarray(client.camera.position) - before) > 1e-3,
        10,
        f"the camera moved by {what}",
    )
    target = np.asarray(client.camera.position, dtype=float)
    wait_until(page, lambda: reports.has(target), 10, f"the browser's camera after {what}")


def settled_screenshot(
    page: Page,
    path: Path,
    ready: Callable[[np.ndarray], bool] | None = None,
    timeout_s: float = HANG_GUARD_FLOOR_S,
) -> np.ndarray:
    """A screenshot once the view shows what it should (`ready(rgb)`, if given) and has stopped
    changing: two in a row (~0.3 s apart) alike in all but 0.01 % of their pixels. Software
    WebGL draws a new view a few frames late, later on a loaded machine; a still scene's frames
    then repeat. The last screenshot is saved at `path`."""
    last = screenshot_rgb(page, path)
    t0 = time.perf_counter()
    while True:
        page.wait_for_timeout(300)
        shot = screenshot_rgb(page, path)
        still = np.mean(np.abs(shot - last).max(axis=2) > 0.02) < 1e-4
        if still and (ready is None or ready(shot)):
            return shot
        if time.perf_counter() - t0 > timeout_s:
            raise AssertionError(
                f"{path.name}: the view " + ("never settled" if not still else "never got ready")
            )
        last = shot


def aim_and_click(
    page: Page,
    wb,
    live,
    target_wp: np.ndarray,
    out_wp: np.ndarray,
    clicked: Callable[[], object],
    what: str,
    *,
    distance_m: float = 0.7,
    lift_m: float = 0.25,
) -> None:
    """Point the newest browser's camera at `target_wp` (workpiece frame) from `distance_m` out
    along `out_wp` and `lift_m` above, click the view centre with the panel folded away, and
    unfold it once `clicked()` (what the click does, `what`) holds.

    The click waits for the browser to report the camera it was given (a fixed 1.5 s was too
    short beside a CPU hog: the click then found nothing under it)."""
    from web_panels.picking import pose_matrix  # the workbench's own pose convention

    snap = live.snapshot()
    T = pose_matrix(snap.body_poses[snap.body_names.index("workpiece")])
    look_at = T[:3, :3] @ np.asarray(target_wp) + T[:3, 3]
    eye = look_at + distance_m * (T[:3, :3] @ np.asarray(out_wp)) + np.array([0.0, 0.0, lift_m])
    set_panel_minimized(page, True)
    set_camera(page, newest_client(wb), eye, look_at)
    page.mouse.click(VIEWPORT["width"] // 2, VIEWPORT["height"] // 2)  # the view centre
    wait_until(page, clicked, 10, what)
    set_panel_minimized(page, False)
