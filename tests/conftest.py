"""Shared fixtures: heavy models are built once per session, state is rebuilt per test."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import trimesh
from fastapi.testclient import TestClient

from scenes.workpiece import Workpiece
from server.api.app import create_app


def _plate() -> Workpiece:
    """A 0.4 × 0.4 × 0.04 m plate: the smallest useful workpiece for plant-level tests."""
    box = trimesh.creation.box(extents=(0.4, 0.4, 0.04))
    box.apply_translation((0.0, 0.0, 0.02))
    return Workpiece("plate", box, (box,), 0.0, None)


# Modules whose tests start servers, browsers or worker clusters, or measure wall-clock pacing:
# they run alone after the rest (`make test`: `pytest -n auto --dist worksteal -m "not serial"`,
# then `pytest -m serial`), so that no other test competes with them for the cores.
SERIAL_MODULES = frozenset({
    "test_api.py", "test_api_fuzz.py", "test_api_hardening.py", "test_api_sweeps.py",
    "test_browser.py", "test_browser_robustness.py", "test_browser_robot.py",
    "test_browser_workflow.py", "test_browser_check.py",
    "test_workbench_door.py",
    "test_live_session.py", "test_pacing.py", "test_sweep_runs.py",
    "test_ros2.py",  # ROS 2 plant + run processes
})  # fmt: skip


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in SERIAL_MODULES:
            item.add_marker(pytest.mark.serial)


@pytest.fixture(scope="session")
def plate() -> Workpiece:
    return _plate()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture(autouse=True)
def _isolated_calibration_store(tmp_path_factory, monkeypatch):
    """Runs never read the developer's accepted base calibrations (`$DUET_CONFIG_DIR`)."""
    monkeypatch.setenv("DUET_CONFIG_DIR", str(tmp_path_factory.mktemp("duet_config")))


@pytest.fixture
def user_presets(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A user preset folder of the test's own (API modules use it for every test)."""
    folder = tmp_path / "user_presets"
    monkeypatch.setenv("DUET_USER_PRESETS", str(folder))
    return folder


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    """The app in-process, without entering its queue: no worker process starts."""
    with TestClient(create_app(data_dir=tmp_path / "data", workers=1)) as c:
        yield c


# --- the browser tests' shared fixtures (a module's `bench` is its workbench: .wb, .live) ------
@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory):
    """One headless Chromium per browser-test module."""
    from browser_helpers import chromium

    with chromium(tmp_path_factory.mktemp("chromium-profile")) as ctx:
        yield ctx


@pytest.fixture
def page(bench, browser):
    """A fresh page on the module's workbench (`bench.wb.url`)."""
    from browser_helpers import open_workbench

    page = open_workbench(browser, bench.wb.url)
    yield page
    page.close()
