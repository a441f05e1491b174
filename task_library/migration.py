"""Older preset files, brought to the current schema version before they are validated.

Version 1 → 2: one meaning of a task-frame pose. In version 1 the controller composed a move's
`task_frame.pose` with the frame that ran before it: a tool-attached move continued from the
previous tool-attached move's frame with its pose applied on top (so `track` inherited the
`approach` frame's turn), and a workpiece-attached move applied its pose on top of wherever the
task frame was at that moment. In version 2 the pose is absolute in the frame it is attached to.

The migration rewrites each tool-attached pose as the composition version 1 ran (the chain of
consecutive tool-attached moves, which version 1 restarted after a workpiece-attached move), so a
migrated file runs as before. A workpiece-attached pose is kept as written: its version-1 result
depended on where the tool happened to be at run time, which no file can express, and the
workbench that wrote such poses meant them in the workpiece frame — which is what version 2
runs. Every change is reported as a note; nothing is changed silently.

Rotations are Rz·Ry·Rx fixed-axis roll-pitch-yaw in degrees, as the schema writes them (plain
floats: this layer stays free of numerical libraries it does not need).
"""

from __future__ import annotations

import copy
import math
from typing import Any, NamedTuple

from task_library.schema import SCHEMA_VERSION

Mat3 = tuple[tuple[float, float, float], ...]
Vec3 = tuple[float, float, float]
_EYE: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


class Migrated(NamedTuple):
    data: dict[str, Any]  # the preset in the current schema version (not yet validated)
    notes: list[str]  # one line per change, naming the field


def _matmul(a: Mat3, b: Mat3) -> Mat3:
    return tuple(
        tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)) for i in range(3)
    )  # type: ignore[return-value]


def _apply(a: Mat3, v: Vec3) -> Vec3:
    return tuple(sum(a[i][k] * v[k] for k in range(3)) for i in range(3))  # type: ignore[return-value]


def rpy_deg_to_matrix(rpy_deg: Vec3) -> Mat3:
    r, p, y = (math.radians(float(a)) for a in rpy_deg)
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def matrix_to_rpy_deg(R: Mat3) -> Vec3:
    """Inverse of `rpy_deg_to_matrix`; at pitch ±90° the roll is set to 0."""
    sp = max(-1.0, min(1.0, -R[2][0]))
    pitch = math.asin(sp)
    if abs(sp) < 1.0 - 1e-9:
        roll = math.atan2(R[2][1], R[2][2])
        yaw = math.atan2(R[1][0], R[0][0])
    else:  # gimbal lock: only roll − yaw (or roll + yaw) is defined
        roll = 0.0
        yaw = math.atan2(-R[0][1], R[1][1])
    return tuple(round(math.degrees(a), 6) + 0.0 for a in (roll, pitch, yaw))  # type: ignore[return-value]


def _pose(frame: dict[str, Any]) -> tuple[Mat3, Vec3]:
    pose = frame.get("pose") or {}
    xyz = tuple(float(v) for v in pose.get("xyz_mm", (0.0, 0.0, 0.0)))
    rpy = tuple(float(v) for v in pose.get("rpy_deg", (0.0, 0.0, 0.0)))
    return rpy_deg_to_matrix(rpy), xyz  # type: ignore[arg-type]


def _v1_to_v2(data: dict[str, Any]) -> list[str]:
    notes: list[str] = []
    R_chain, p_chain = _EYE, (0.0, 0.0, 0.0)
    chained = False  # the previous move was tool-attached
    for i, move in enumerate(data.get("moves") or []):
        if not isinstance(move, dict):
            continue  # validation will name it
        frame = move.get("task_frame") or {}
        attached = frame.get("attached_to", "tool")
        name = move.get("name", f"#{i + 1}")
        R_off, p_off = _pose(frame)
        if attached != "tool":
            if frame.get("pose"):
                notes.append(
                    f"moves.{i}.task_frame.pose (move {name!r}, workpiece-attached): kept as "
                    "written; it is now the frame's pose in the workpiece frame (version 1 "
                    "applied it on top of the frame running when the move began)"
                )
            chained = False
            continue
        if not chained:
            R_chain, p_chain = _EYE, (0.0, 0.0, 0.0)
        p_new = tuple(p + d for p, d in zip(p_chain, _apply(R_chain, p_off), strict=True))
        R_new = _matmul(R_chain, R_off)
        if R_new != R_off or p_new != p_off:
            xyz = [round(v, 6) + 0.0 for v in p_new]
            rpy = list(matrix_to_rpy_deg(R_new))
            move["task_frame"] = {**frame, "pose": {"xyz_mm": xyz, "rpy_deg": rpy}}
            notes.append(
                f"moves.{i}.task_frame.pose (move {name!r}, tool-attached): now xyz_mm {xyz}, "
                f"rpy_deg {rpy} — the frame version 1 ran (it continued from the previous move's)"
            )
        R_chain, p_chain, chained = R_new, p_new, True  # type: ignore[assignment]
    return notes


def migrate(data: dict[str, Any]) -> Migrated:
    """`data` (a parsed preset file) in the current schema version, with notes of what changed.

    Files already at the current version, and files whose version is not a known older one,
    come back unchanged (validation then names a bad version)."""
    version = data.get("schema_version") if isinstance(data, dict) else None
    if version != 1 or isinstance(version, bool):
        return Migrated(data, [])
    out = copy.deepcopy(data)
    notes = _v1_to_v2(out)
    out["schema_version"] = SCHEMA_VERSION
    notes.insert(0, f"schema_version: 1 → {SCHEMA_VERSION} (task-frame poses are now absolute)")
    return Migrated(out, notes)
