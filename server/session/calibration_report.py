"""Headless base calibration for `duet calibrate`: run, print, write `calibration.json`."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from server.cell.robot_cell import RobotCell
from server.session.calibration import (
    CalibrationError,
    CalibrationResult,
    CalibrationRoutine,
    PoseEvent,
    TouchEvent,
    calibrate_from_points,
)
from task_library.calibration import CalibrationSpec


def _mm(v: np.ndarray) -> str:
    return "[" + ", ".join(f"{x * 1000:.3f}" for x in v) + "]"


def describe(result: CalibrationResult) -> list[str]:
    """The transform, its residuals and uncertainty, and (in simulation) its error."""
    s = result.summary()
    u = s["uncertainty"]
    lines = [
        "part-arm base in the tool-arm base frame:",
        "  xyz_mm  " + ", ".join(f"{v:.3f}" for v in s["xyz_mm"]),
        "  rpy_deg " + ", ".join(f"{v:.4f}" for v in s["rpy_deg"]),
        "  T = "
        + np.array2string(result.T_toolbase_partbase, precision=6, suppress_small=True).replace(
            "\n", "\n      "
        ),
        f"residuals: RMS {s['residual_rms_mm']:.4f} mm, max {s['residual_max_mm']:.4f} mm over "
        f"{len(s['points'])} points",
    ]
    lines += [
        f"  pose {p['pose_index'] + 1}: {p['residual_mm']:.4f} mm "
        f"(sphere fit RMS {p['sphere_fit_rms_mm']:.4f} mm)"
        for p in s["points"]
    ]
    lines.append(
        "uncertainty (1σ): translation "
        + ", ".join(f"{v:.3f}" for v in u["translation_std_mm"])
        + " mm, rotation "
        + ", ".join(f"{v:.4f}" for v in u["rotation_std_deg"])
        + "°"
    )
    bt, br = result.bound_95
    lines.append(
        f"95 % bound: {bt:.3f} mm, {br:.4f}° (the touches' scatter and the error sources the fit "
        "does not estimate)"
    )
    e = s.get("estimated") or {}
    if e.get("compliance_n_mm") is not None and math.isfinite(e["compliance_n_mm"]):
        lines.append(
            f"estimated: compliance {e['compliance_n_mm']:.3f} ± {e['compliance_std_n_mm']:.3f} "
            f"N/mm (two hold forces), payload {e['payload_kg']:.4f} ± {e['payload_std_kg']:.4f} kg "
            "(free-air readings)"
        )
    if s.get("sources"):
        top = sorted(s["sources"], key=lambda x: -x["translation_1sigma_mm"])[:4]
        lines.append(
            "largest sources (1σ): "
            + ", ".join(
                f"{x['name']} {x['translation_1sigma_mm']:.3f} mm / {x['rotation_1sigma_deg']:.4f}°"
                for x in top
            )
        )
    ez = s.get("encoder_zeros") or {}
    if ez.get("singular_values"):
        lines.append(
            f"encoder zeros: {ez['estimated_directions']} of 12 directions estimated, "
            f"{ez['not_estimable']} not estimable (singular value below {ez['observable_above']:g}"
            "× the touches' noise: "
            + ", ".join(f"{v:.2g}" for v in ez["singular_values"])
            + "); what is left propagated into the bound"
        )
    if result.beyond_tolerance:
        lines.append(f"FLAGGED: {result.beyond_tolerance}")
    effects = s.get("task_effect") or []
    if effects:
        lines.append("effect on the two-arm presets (95 % bound at the task frame, at its speed):")
        lines += [
            f"  {e['preset']}: frame {e['frame_translation_mm']:.2f} mm / "
            f"{e['frame_rotation_deg']:.3f}°, spurious normal velocity "
            f"{e['normal_velocity_mm_s']:.3f} mm/s at {e['speed_mm_s']:g} mm/s → force error "
            f"≈ {e['force_error_n']:.3f} N (setpoint {e['force_setpoint_n']:g} N)"
            for e in effects
        ]
    if "translation_error_mm" in s:
        lines.append(
            f"against the simulated truth: {s['translation_error_mm']:.3f} mm, "
            f"{s['rotation_error_deg']:.4f}°"
        )
    return lines


def _touch_record(ev: TouchEvent) -> dict[str, Any]:
    return {
        "pose_index": ev.pose_index,
        "touch_index": ev.touch_index,
        "direction_tool_base": ev.direction_tool_base.tolist(),
        "contact": ev.contact,
        "ball_centre_tool_base_mm": None
        if ev.ball_centre_tool_base_m is None
        else (ev.ball_centre_tool_base_m * 1000.0).tolist(),
        "contact_force_n": ev.contact_force_n,
        "sim_time_s": ev.sim_time_s,
        "search": ev.search,
    }


def calibrate(
    spec: CalibrationSpec,
    out_dir: Path,
    *,
    accept: bool,
    out: TextIO,
    quiet: bool = False,
    cell: RobotCell | None = None,
) -> bool:
    """Run the routine (on `cell`, a robot's, or the simulated cell); write
    out_dir/calibration.json (also when it fails). True on success."""
    routine = CalibrationRoutine(spec, cell=cell)
    touches: list[dict[str, Any]] = []
    print(routine.prior_note, file=out)
    payload_note = f"payload {routine.payload[0]:.4f} kg: {routine.payload_source}"
    print(payload_note, file=out)
    record: dict[str, Any] = {
        "cell": routine.cell_key,
        "prior": routine.prior_note,
        "payload": payload_note,
    }
    ok = False
    try:
        for ev in routine.events():
            if isinstance(ev, TouchEvent):
                touches.append(_touch_record(ev))
            elif isinstance(ev, PoseEvent) and not quiet:
                probes = [t for t in touches if t["search"] and t["pose_index"] == ev.pose_index]
                if probes:
                    hits = sum(t["contact"] for t in probes)
                    print(
                        f"pose {ev.pose_index + 1}: coarse search: {len(probes)} probes, "
                        f"{hits} hits",
                        file=out,
                    )
                print(
                    f"pose {ev.pose_index + 1}: sphere centre {_mm(ev.centre_tool_base_m)} mm "
                    f"from {ev.touches} touches (fit RMS {ev.sphere_fit_rms_mm:.4f} mm)",
                    file=out,
                )
        result = routine.result
        assert result is not None
        ok = _say_and_keep(result, record, accept=accept, out=out)
    except CalibrationError as e:
        print(f"error: calibration failed: {e}; the previous calibration is kept", file=out)
        record.update(status="failed", error=str(e))
    record["touches"] = touches
    record["sim_time_s"] = routine.cell.read().time_s
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "calibration.json"
    path.write_text(json.dumps(_finite(record), indent=2), encoding="utf-8")
    print(f"wrote {path}", file=out)
    return ok


def _say_and_keep(result, record: dict[str, Any], *, accept: bool, out: TextIO) -> bool:
    """A calibration's result printed, saved when accepted, added to the record: True unless
    an Accept was asked for and refused."""
    for line in describe(result):
        print(line, file=out)
    if accept:
        try:
            stored = result.accept()
            print(f"accepted: saved for {result.cell_key} ({stored.accepted_at})", file=out)
        except CalibrationError as e:
            print(f"error: {e}", file=out)
    else:
        print("not saved: pass --accept to use this calibration from now on", file=out)
    record.update(result.summary())
    return result.status == "accepted" or not accept


def calibrate_points(
    spec: CalibrationSpec, points_file: Path, out_dir: Path, *, accept: bool, out: TextIO
) -> bool:
    """`duet calibrate --points FILE`: the manual path (marks jogged to by both arms' tips);
    the same printout, calibration.json, Accept and refusals as the touch routine."""
    from server.session.calibration_fit import read_points_file

    record: dict[str, Any] = {"points_file": str(points_file)}
    ok = False
    try:
        try:
            q_deg = read_points_file(points_file)
        except (OSError, ValueError) as e:
            raise CalibrationError(str(e)) from None
        result = calibrate_from_points(spec, q_deg)
        print(f"{len(q_deg)} marks from {points_file}", file=out)
        ok = _say_and_keep(result, record, accept=accept, out=out)
    except CalibrationError as e:
        print(f"error: calibration refused: {e}; the previous calibration is kept", file=out)
        record.update(status="failed", error=str(e))
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "calibration.json"
    path.write_text(json.dumps(_finite(record), indent=2), encoding="utf-8")
    print(f"wrote {path}", file=out)
    return ok


def _finite(x: Any) -> Any:
    """JSON has no NaN: report unknown figures as null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x
