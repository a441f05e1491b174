"""The generality suite: one preset per seeded part of `scenes.families`, run like any other.

The presets copy the shipped ones (`disc_single` for parts on the table, `ring_3d_dual` for the
part held by the part arm) with the same gains, limits and moves; only the part, the start pose
and the end of the tracking move change. The start is 15 mm off the seam along its normal at the
family's usual side (the normal nearest −x on the table, nearest +y on the part arm, within 45°
of θ = 180° / 90°; the wall's first seam point),
with the stylus turned so that its approach axis points along −normal. The seam is used to place
the start (as an operator teaching the part would) and for the metrics; the controller never
sees it.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from scenes.families import FAMILIES, min_radius_m
from scenes.rotations import matrix_to_rpy_deg, rot_z, rpy_to_matrix
from scenes.workpieces import build_workpiece
from server.session.runner import run_preset
from task_library.migration import migrate
from task_library.schema import Preset

START_STANDOFF_M = 0.015
# disc_single's stylus at θ = 180° (normal −x) and ring_3d_dual's at θ = 90° (normal +y)
_R_TABLE_AT_MINUS_X = rpy_to_matrix(np.deg2rad([180.0, 0.0, 90.0]))
_R_RING_AT_PLUS_Y = rpy_to_matrix(np.deg2rad([-90.0, 0.0, 180.0]))
_RING_PART_ARM_DEG = [0.0, 0.0, 10.0, 0.0, 75.0, 180.0]


class Case(NamedTuple):
    family: str
    seed: int
    speed_mm_s: float


def _start_index(family: str, seam) -> int:
    pts = seam.points_m
    if family == "wall":
        return 0
    # near the usual side, where the normal faces the arm as the shipped preset's does
    want = math.pi / 2 if family == "profiled_ring" else math.pi
    ang = np.arctan2(pts[:, 1], pts[:, 0])
    near = np.abs(np.angle(np.exp(1j * (ang - want)))) < math.radians(45.0)
    facing = seam.normals[:, :2] @ np.array([math.cos(want), math.sin(want)])
    return int(np.argmax(np.where(near, facing, -np.inf)))


def generality_preset(
    case: Case, *, curvature_model: bool = True, **part_params: float
) -> dict[str, Any]:
    """The preset (as TOML-shaped data) for one case, the part built with `part_params` on top
    of the seed; validate with `Preset.model_validate`."""
    if case.family not in FAMILIES:
        raise ValueError(f"unknown family {case.family!r}; valid: {', '.join(FAMILIES)}")
    wp = build_workpiece(case.family, seed=case.seed, **part_params)
    seam = wp.seam
    k = _start_index(case.family, seam)
    p, n = seam.points_m[k], seam.normals[k]
    heading = math.atan2(float(n[1]), float(n[0]))
    on_arm = case.family == "profiled_ring"
    if on_arm:
        R = rot_z(heading - math.pi / 2) @ _R_RING_AT_PLUS_Y
    else:
        R = rot_z(heading - math.pi) @ _R_TABLE_AT_MINUS_X
    start = (p + START_STANDOFF_M * n) * 1000.0
    v = float(case.speed_mm_s)
    length_mm = seam.length_m * 1000.0
    # time for the contour at a quarter of the speed (the override slows tight stretches down)
    track_time_s = round(4.0 * length_mm / v + 10.0, 1)
    if seam.closed:
        stop: dict[str, Any] = {"closed_loop": True}
    else:  # open: the operator taught its length (no further: beyond the seam's end there is
        # no normal to judge the frame by)
        stop = {"distance_mm": round(length_mm, 3)}
    track: dict[str, Any] = {
        "name": "track",
        "require_contact": True,
        "max_duration_s": track_time_s,
        "directions": {"x": {"velocity_mm_s": v}, "y": {"force_n": 20.0}},
        "tracking": {"mode": "velocity", "gain_per_s": 8.0, "curvature_model": curvature_model},
        "stop": stop,
    }
    approach: dict[str, Any] = {
        "name": "approach",
        "directions": {"y": {"velocity_mm_s": 10.0}},
        "stop": {"force_above_n": 5.0},
        "max_duration_s": 5.0,
    }
    retract: dict[str, Any] = {
        "name": "retract",
        "directions": {"y": {"velocity_mm_s": -20.0}},
        "stop": {"distance_mm": 20.0},
        "max_duration_s": 5.0,
    }
    preset: dict[str, Any] = {
        "schema_version": 1,
        "name": f"gen_{case.family}_{case.seed}_{int(v)}",
        "description": f"generality suite: {wp.description} at {v:g} mm/s",
        "cell": {
            "workpiece": case.family,
            "workpiece_params": {"seed": case.seed, **part_params},
            "holder": "part_arm" if on_arm else "table",
            "tool": "stylus",
            "compliance_n_mm": 5.0,
            "friction": 0.1,
        },
        "start": {
            "tool_in_workpiece": {
                "xyz_mm": start.round(6).tolist(),
                "rpy_deg": matrix_to_rpy_deg(R),
            }
        },
        "redundancy": {"mode": "single"},
        "moves": [approach, track, retract],
    }
    if on_arm:  # ring_3d_dual: relative mode, the ring's gains and the lean on the collar
        preset["start"]["part_arm_deg"] = _RING_PART_ARM_DEG
        preset["redundancy"] = {
            "mode": "relative",
            "min_manipulability": 0.02,
            "tool_arm_weight": 1.0,
            "part_arm_weight": 1.0,
            "objectives": {"joint_limits": 1.0, "posture": 1.0, "wrist": 0.2, "elbow": 0.2,
                           "shoulder": 0.2},
        }  # fmt: skip
        frame = {"attached_to": "tool", "pose": {"rpy_deg": [90.0, 0.0, 0.0]}}
        approach["task_frame"] = frame
        track["directions"]["z"] = {"force_n": 5.0}
        track["tracking"] = {"mode": "velocity", "axes": ["rz"], "gain_per_s": 4.0, "chord_mm": 3.0,
                             "curvature_model": curvature_model}  # fmt: skip
        track["limits"] = {"max_angular_speed_deg_s": 30.0}
    # written as the version-1 presets it copies (a tool frame's pose chains from move to move);
    # migrated like any version-1 file, so its frames run as they were written
    return migrate(preset).data


def run_case(case: Case, curvature_model: bool = True) -> dict[str, Any]:
    """Run one case headless; the figures the suite prints (fractions and degrees)."""
    preset = Preset.model_validate(generality_preset(case, curvature_model=curvature_model))
    metrics, session = run_preset(preset)
    tr = metrics.get("tracking", {})
    f_set = tr.get("force_setpoint_n") or 1.0
    seam = session.run.workpiece.seam
    return {
        "family": case.family,
        "seed": case.seed,
        "speed_mm_s": case.speed_mm_s,
        "min_radius_mm": min_radius_m(seam) * 1000.0,
        "outcome": metrics["outcome"],
        "reason": metrics["reason"],
        "coverage": tr.get("coverage", 0.0),
        "force_error_rms": tr.get("force_error_rms_n", math.nan) / f_set,
        "force_error_max": tr.get("force_error_max_n", math.nan) / f_set,
        "orientation_error_rms_deg": tr.get("orientation_error_rms_deg", math.nan),
        "orientation_error_max_deg": tr.get("orientation_error_max_deg", math.nan),
        "speed_override_min": tr.get("speed_override_min", math.nan),
        "speed_mean_mm_s": tr.get("speed_mean_m_s", math.nan) * 1000.0,
        "wall_time_s": metrics.get("wall_time_s", math.nan),
    }


# The suite's verdict on shapes whose smallest radius is at least this (issue 14's figures).
JUDGED_MIN_RADIUS_MM = 25.0


def meets_figures(row: dict[str, Any]) -> bool:
    return (
        row["outcome"] == "completed"
        and row["coverage"] >= 0.99
        and row["force_error_rms"] <= 0.05
        and row["orientation_error_rms_deg"] <= 2.0
        and row["orientation_error_max_deg"] <= 6.0
    )
