"""The function a Dask worker runs for one variant: a normal headless run, as `duet run` does.

It imports the simulation lazily, so that the sweep package can be imported (by the workbench,
the API) without MuJoCo; the worker process pays that import once.
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path
from typing import Any

# Columns that describe how a run ran, not what it did: they differ between machines and runs.
TIMING_COLUMNS = (
    "wall_time_s",
    "realtime_factor",
    "control_tick_us.median",
    "control_tick_us.p99",
    "worker",
    "elapsed_s",
)


def flatten(metrics: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Scalar metrics as dotted columns (`tracking.coverage`, `arms.tool_arm.min_joint_margin`);
    lists (per-move records) are left out: the table has one row per run."""
    out: dict[str, Any] = {}
    for k, v in metrics.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        elif isinstance(v, bool | int | float | str) or v is None:
            out[name] = v
    return out


def worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def run_variant(
    preset_data: dict[str, Any],
    sets: list[str],
    *,
    base_dir: str | None,
    out_dir: str | None,
) -> dict[str, Any]:
    """Validate the preset with its `--set`s and run it; returns its metrics as one table row.

    A preset error becomes outcome `error` with the message (the plan checked every variant, so
    this is only reached when a worker's task library differs from the client's)."""
    from server.session.runner import run_preset
    from task_library.overrides import apply_overrides
    from task_library.storage import PresetError, validate

    t0 = time.perf_counter()
    try:
        preset = apply_overrides(validate(preset_data, source="sweep preset"), list(sets))
        metrics, _ = run_preset(
            preset,
            Path(out_dir) if out_dir else None,
            base_dir=Path(base_dir) if base_dir else None,
        )
    except PresetError as e:
        return {"outcome": "error", "error": str(e), "worker": worker_name()}
    row = flatten(metrics)
    row.pop("preset", None)
    row["worker"] = worker_name()
    row["elapsed_s"] = time.perf_counter() - t0
    return row
