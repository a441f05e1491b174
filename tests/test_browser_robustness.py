"""The Robustness panel in a real browser: a small sweep of the loaded task, then its map."""

from __future__ import annotations

import numpy as np
import pytest
from browser_helpers import (
    body_text,
    chromium,
    click_button,
    free_port,
    open_folder,
    open_workbench,
    text_box,
    wait_until,
)
from sweep_helpers import SHORT

from server.serve import start_workbench

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _fill(page, label: str, text: str) -> None:
    box = text_box(page, label)
    box.fill(text)
    box.press("Enter")


def test_robustness_panel_runs_a_sweep_and_shows_the_outcome_map(tmp_path):
    wb, live = start_workbench("disc_single", port=free_port(), out_root=tmp_path / "runs")
    try:
        with chromium(tmp_path / "profile") as ctx:
            page = open_workbench(ctx, wb.url)
            panel = wb.robustness
            open_folder(page, "Robustness")
            _fill(page, "vary", "cell.frictoin=0.1,0.2")  # a typo: refused, naming the field
            wait_until(page, lambda: panel.gui_vary.value.startswith("cell.frictoin"), 5, "vary")
            click_button(page, "Run sweep")
            wait_until(page, lambda: "cell.frictoin" in body_text(page), 10, "the error notice")
            assert panel.sweep_id is None
            _fill(page, "vary", "cell.friction=0.05,0.3")
            _fill(page, "sweep settings", "; ".join(SHORT))
            wait_until(page, lambda: panel.gui_settings.value.count("=") == 3, 5, "the settings")
            click_button(page, "Run sweep")
            wait_until(page, lambda: panel.sweep_id is not None, 10, "the sweep queued")
            view = lambda: panel.sweeps.view(panel.sweep_id)  # noqa: E731
            wait_until(page, lambda: view().status in ("done", "failed"), 120, "the sweep")
            assert view().status == "done", view().error
            assert view().outcomes == {"completed": 2}
            wait_until(page, lambda: "2/2 variants" in body_text(page), 10, "the status")
            wait_until(page, lambda: panel.gui_map.visible, 10, "the outcome map")
            img = panel.gui_map.image
            assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
            # green markers of the two completed variants are drawn
            green = (img[..., 1] > 150) & (img[..., 0] < 100) & (img[..., 2] < 100)
            assert green.sum() > 100
            page.wait_for_function("document.querySelectorAll('img').length > 0", timeout=10000)
            assert (view().report).is_file()
            # the report's path is the panel's last update after the map: it may render later
            wait_until(page, lambda: "sweep.html" in body_text(page), 10, "the report's path")
    finally:
        wb.close()
        live.close()
    assert np.isfinite(float(view().rows[0]["tracking.force_error_rms_n"]))
