"""Run a preset headless and write its results: metrics.json, telemetry.csv, report.html.

Shared by `duet run`, `duet compare` and the API's worker processes, so all of them produce the
same files for the same preset.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from server.cell.robot_cell import RobotCell
from server.session.loop import Session
from server.session.metrics import compute_metrics
from server.session.setup import check_taught_path, prepare
from server.session.warmup import freeze_long_lived
from task_library.schema import Preset

TIMING_KEYS = ("wall_time_s", "realtime_factor", "control_tick_us")


def run_preset(
    preset: Preset,
    out_dir: Path | None = None,
    *,
    base_dir: Path | None = None,
    progress: Callable[[float], None] | None = None,
    on_session: Callable[[Session], None] | None = None,
    cell: RobotCell | None = None,
    identify: bool = False,
) -> tuple[dict[str, Any], Session]:
    """on_session receives the Session before it runs (e.g. to stream its telemetry); `cell`:
    a robot's cell instead of the preset's simulated one; `identify`: identify the payload
    anew instead of reusing a stored identification (`setup.prepare`)."""
    run = prepare(preset, base_dir=base_dir, cell=cell, identify=identify)
    check_taught_path(preset, run.workpiece)  # refused before it starts, with the number
    session = Session(run)
    if on_session is not None:
        on_session(session)
    freeze_long_lived()  # no full garbage-collector pass over the libraries mid-run
    session.run_headless(progress)
    metrics = compute_metrics(session, preset_name=preset.name)
    if out_dir is not None:
        write_results(session, metrics, Path(out_dir))
    return metrics, session


def write_results(session: Session, metrics: dict[str, Any], out_dir: Path) -> Path:
    """The one writer of a run's results (CLI, API workers, the live workbench): metrics.json,
    telemetry.csv and report.html in out_dir (created), metrics first. Returns the report's
    path."""
    write_metrics(metrics, out_dir)
    return write_rest(session, metrics, out_dir)


def write_metrics(metrics: dict[str, Any], out_dir: Path) -> Path:
    """metrics.json in out_dir (created): the run's result, written before anything else."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "metrics.json"
    path.write_text(json.dumps(metrics, indent=2), encoding="utf-8")
    return path


def write_rest(session: Session, metrics: dict[str, Any], out_dir: Path) -> Path:
    """telemetry.csv and report.html beside metrics.json (`write_metrics`); returns the
    report's path. The report's plotting library is imported here, after the result is out."""
    from server.session.report import write_report

    out_dir.mkdir(parents=True, exist_ok=True)
    session.telemetry.write_csv(out_dir / "telemetry.csv")
    return write_report(session, metrics, out_dir)
