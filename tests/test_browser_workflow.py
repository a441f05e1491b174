"""The operator's flow in a real browser (issue 28): files land in the user's folder, a new task
starts clean, slips are caught, refusals stay in the Run panel, figures mean what they say.

One workbench runs in-process for the module, started as `duet serve` starts it — no output
folder given — from an empty working directory, with the user data folder (`$DUET_DATA_DIR`) in
a tmp dir and no `$DUET_USER_PRESETS`: every file the workbench writes must land under the data
folder, none in the working directory. Every wait is a hang guard only.
"""

from __future__ import annotations

import json
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import trimesh
from browser_helpers import (
    choose,
    chromium,
    click_button,
    free_port,
    open_workbench,
    text_box,
    upload,
    wait_until,
)

from server.serve import start_workbench
from task_library.overrides import apply_overrides
from task_library.storage import load, save_user_preset

pytestmark = pytest.mark.browser

SPEED = 4.0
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


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory):
    with chromium(tmp_path_factory.mktemp("chromium-profile")) as ctx:
        yield ctx


@pytest.fixture
def page(bench: Bench, browser):
    page = open_workbench(browser, bench.wb.url)
    yield page
    page.close()


def load_preset(page, bench: Bench, name: str) -> None:
    """Load `name` through the Presets panel and wait until the session has it, idle."""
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
