"""A run over ROS 2 scored by the plant's truth, with the very metrics code of an in-process run.

A run on a robot has no truth: its `metrics.json` is judged on what was measured (and says so).
Against Duet's own plant the truth exists — on the plant's side. This joins the two records
period by period: the run's telemetry at full precision (`telemetry.npy`, `ros2.json`, written
by `duet run --cell ros2`) and the plant's truth of each period (`truth.npz`, `duet plant --out`),
then runs `server.session.metrics.compute_metrics` on the joined telemetry as on an in-process
run's: coverage, the true force error along the controller's task normal over its tracking
phase, clearances.

    python -m server.ros2.scoring PRESET RUN_DIR PLANT_DIR [--set k=v ...]   → RUN_DIR/metrics_truth.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from server.cell import truth as tr
from server.session.loop import MoveRecord, RunState, Session
from server.session.metrics import compute_metrics
from server.session.telemetry import COLUMNS, SPANS, Telemetry
from task_library.schema import Preset


def session_record(session: Session, cell) -> dict[str, Any]:
    """What a run over ROS 2 leaves beside its telemetry (`ros2.json`)."""
    st = session.state
    return {
        "commands_sent": cell.commands_sent,
        "sync": cell.config.sync,
        "t0_ns": cell.t0_ns,
        "wall_time_s": session.wall_time_s,
        "round_trip": cell.round_trip_stats(),
        "outcome": st.outcome,
        "reason": st.reason,
        "moves": [
            {"name": m.name, "outcome": m.outcome, "reason": m.reason, "start_s": m.start_s,
             "end_s": m.end_s}
            for m in st.moves
        ],
    }  # fmt: skip


def fill_truth(rows: np.ndarray, truth: np.ndarray) -> None:
    """Write the truth values (n, K) into telemetry rows (n, WIDTH) as the loop does
    (`telemetry.write_tick_row`: the workpiece's rotation row-major, then its position)."""

    def put(name: str, values: np.ndarray) -> None:
        a, b = SPANS[name]
        rows[:, a:b] = values.reshape(len(rows), b - a)

    T = truth[:, tr.T_WORKPIECE : tr.CONTACT].reshape(-1, 4, 4)
    put("tool_point_true_world_m", truth[:, tr.TOOL_POINT : tr.TOOL_POINT + 3])
    put("T_world_workpiece_true", np.hstack([T[:, :3, :3].reshape(-1, 9), T[:, :3, 3]]))
    put("contact_true", truth[:, tr.CONTACT])
    put("contact_force_true_n", truth[:, tr.FORCE_N])
    put("contact_force_true_world_n", truth[:, tr.FORCE_WORLD : tr.DEFLECTION])
    put("cutting_force_true_world_n", truth[:, tr.CUTTING : tr.CLEARANCE])
    put("clearance_true_m", truth[:, tr.CLEARANCE :])


def joined_telemetry(run_dir: Path, plant_dir: Path) -> tuple[np.ndarray, dict[str, Any]]:
    """(n, WIDTH) the run's telemetry rows with the plant's truth of the same periods."""
    rows = np.load(run_dir / "telemetry.npy")
    rec = json.loads((run_dir / "ros2.json").read_text(encoding="utf-8"))
    plant = np.load(plant_dir / "truth.npz")
    if rows.shape[1] != sum(COLUMNS.values()):
        raise ValueError(f"{run_dir}/telemetry.npy: {rows.shape[1]} columns, not this version's")
    plant_ns = np.round(plant["time_s"] * 1e9).astype(np.int64)
    run_ns = np.round(rows[:, SPANS["time_s"][0]] * 1e9).astype(np.int64) + int(rec["t0_ns"])
    k = np.searchsorted(plant_ns, run_ns)
    k = np.clip(k, 0, len(plant_ns) - 1)
    off = np.abs(plant_ns[k] - run_ns)
    if np.any(off > 1000):  # 1 µs: the stamps' rounding, never a period
        bad = int(np.argmax(off > 1000))
        raise ValueError(
            f"the run's tick at {rows[bad, 0]:.4f} s has no period of the plant's truth: was "
            f"{plant_dir} the plant this run drove?"
        )
    out = rows.copy()
    fill_truth(out, plant["truth"][k])
    return out, rec


def score(
    preset: Preset, run_dir: Path, plant_dir: Path, *, base_dir: Path | None = None
) -> dict[str, Any]:
    """The run's metrics on the plant's truth (`ground_truth` True)."""
    from server.session.setup import prepare

    rows, rec = joined_telemetry(Path(run_dir), Path(plant_dir))
    run = prepare(preset, base_dir=base_dir)  # the simulated cell: the truth's layout, clearance
    session = Session(run)
    tel = Telemetry(capacity=max(1, len(rows)))
    for r in rows:
        tel.next_row()[:] = r
    session.telemetry = tel
    session.state = RunState(
        outcome=rec["outcome"],
        reason=rec["reason"],
        moves=[MoveRecord(**m) for m in rec["moves"]],
        done=True,
    )
    session.wall_time_s = float(rec["wall_time_s"])
    metrics = compute_metrics(session, preset_name=preset.name)
    metrics["scored_by"] = f"plant truth ({plant_dir}) joined with the run's telemetry"
    return metrics


def main(argv: list[str] | None = None) -> int:
    from task_library.overrides import apply_overrides
    from task_library.storage import load

    p = argparse.ArgumentParser(prog="python -m server.ros2.scoring", description=__doc__)
    p.add_argument("preset")
    p.add_argument("run_dir", type=Path)
    p.add_argument("plant_dir", type=Path)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = p.parse_args(argv)
    preset = load(a.preset)
    if a.set:
        preset = apply_overrides(preset, a.set)
    m = score(preset, a.run_dir, a.plant_dir)
    (a.run_dir / "metrics_truth.json").write_text(json.dumps(m, indent=2), encoding="utf-8")
    t = m.get("tracking", {})
    print(
        f"{preset.name}: outcome {m['outcome']}, coverage {t.get('coverage', float('nan')):.3f}, "
        f"force error RMS true {t.get('force_error_rms_n', float('nan')):.3f} N / measured "
        f"{t.get('measured_force_error_rms_n', float('nan')):.3f} N"
    )
    print(f"wrote {a.run_dir / 'metrics_truth.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
