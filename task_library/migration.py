"""Older preset files, brought to the current schema version before they are validated, one
version at a time.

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

Version 2 → 3: the curvature-aware tracker by default. `tracking.curvature_model` defaulted to
false (the integral feed-forward) and defaults to true in version 3. A tracking move (mode not
`off`) of a version-2 file that does not state the key gets `curvature_model = true`, with a
note naming the field (and saying so where it changes nothing: the model applies to one tracked
axis on velocity with the feed-forward on); a file that states the key keeps it. Moves that do
not track are left alone (the key does nothing there).

Rotations are Rz·Ry·Rx fixed-axis roll-pitch-yaw in degrees, as the schema writes them
(`scenes.rotations`).
"""

from __future__ import annotations

import copy
from typing import Any, NamedTuple

import numpy as np

from scenes.rotations import matrix_to_rpy_deg, rpy_deg_to_matrix
from task_library.schema import SCHEMA_VERSION

_EYE = np.eye(3)
_ZERO3 = np.zeros(3)


class Migrated(NamedTuple):
    data: dict[str, Any]  # the preset in the current schema version (not yet validated)
    notes: list[str]  # one line per change, naming the field


def _pose(frame: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    pose = frame.get("pose") or {}
    xyz = np.array([float(v) for v in pose.get("xyz_mm", (0.0, 0.0, 0.0))])
    rpy = [float(v) for v in pose.get("rpy_deg", (0.0, 0.0, 0.0))]
    return rpy_deg_to_matrix(rpy), xyz


def _v1_to_v2(data: dict[str, Any]) -> list[str]:
    notes: list[str] = []
    R_chain, p_chain = _EYE, _ZERO3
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
            R_chain, p_chain = _EYE, _ZERO3
        p_new = p_chain + R_chain @ p_off
        R_new = R_chain @ R_off
        if not (np.array_equal(R_new, R_off) and np.array_equal(p_new, p_off)):
            xyz = [round(float(v), 6) + 0.0 for v in p_new]
            rpy = list(matrix_to_rpy_deg(R_new))
            move["task_frame"] = {**frame, "pose": {"xyz_mm": xyz, "rpy_deg": rpy}}
            notes.append(
                f"moves.{i}.task_frame.pose (move {name!r}, tool-attached): now xyz_mm {xyz}, "
                f"rpy_deg {rpy} — the frame version 1 ran (it continued from the previous move's)"
            )
        R_chain, p_chain, chained = R_new, p_new, True
    return notes


def _v2_to_v3(data: dict[str, Any]) -> list[str]:
    notes: list[str] = []
    for i, move in enumerate(data.get("moves") or []):
        if not isinstance(move, dict):
            continue  # validation will name it
        tracking = move.get("tracking")
        if not isinstance(tracking, dict) or tracking.get("mode", "off") == "off":
            continue
        if "curvature_model" in tracking:
            continue  # stated: kept as written
        move["tracking"] = {**tracking, "curvature_model": True}
        name = move.get("name", f"#{i + 1}")
        axes = tracking.get("axes", ["rz"])
        why = []
        if isinstance(axes, list) and len(axes) != 1:
            why.append(f"it tracks {len(axes)} axes {axes}, the model one")
        if tracking.get("mode") == "force":
            why.append("it tracks on force alone, the model on velocity")
        if tracking.get("feedforward") is False:
            why.append("its feed-forward is off")
        effect = (
            f"no change in what runs ({'; '.join(why)}: the integral feed-forward as before)"
            if why
            else "the curvature-aware tracker instead of version 2's default, the integral "
            "feed-forward (set it to false for that)"
        )
        notes.append(f"moves.{i}.tracking.curvature_model (move {name!r}): now true — {effect}")
    return notes


# version → (its step to the next, what the next version changed)
_STEPS = {
    1: (_v1_to_v2, "task-frame poses are now absolute"),
    2: (_v2_to_v3, "tracking.curvature_model defaults to true"),
}


def migrate(data: dict[str, Any]) -> Migrated:
    """`data` (a parsed preset file) in the current schema version, with notes of what changed.

    Files already at the current version, and files whose version is not a known older one,
    come back unchanged (validation then names a bad version)."""
    version = data.get("schema_version") if isinstance(data, dict) else None
    if version not in _STEPS or isinstance(version, bool):
        return Migrated(data, [])
    out = copy.deepcopy(data)
    notes: list[str] = []
    while version in _STEPS:
        step, what = _STEPS[version]
        notes.append(f"schema_version: {version} → {version + 1} ({what})")
        notes.extend(step(out))
        version += 1
    assert version == SCHEMA_VERSION
    out["schema_version"] = SCHEMA_VERSION
    return Migrated(out, notes)
