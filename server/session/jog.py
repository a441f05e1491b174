"""Jogging the tool arm while the cell is idle, like a teach pendant.

A jog is a step of the *loaded* tool point (where the ball really is under the tool's weight,
the same point a preset's start pose names) in the tool frame or the world: a translation and
a rotation about the tool point. The target is solved by IK within the joint limits and refused
when it would put the tool tip in the part; in free air the plant is simply set to the solution
(the jog's path does not matter there, and a paced move would hold up the operator).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from scenes.arms import TOOLS, rpy_to_matrix
from scenes.errors import DuetError
from server.control.ik import solve_frame_ik
from server.control.wrench import GRAVITY_WORLD
from server.session.setup import PreparedRun

JogFrame = Literal["tool", "world"]
_MIN_GAP_M = 1e-3  # the tip must stay at least this far off the surface (the sensor is tared)


class JogRefused(DuetError, ValueError):
    """The jog cannot be made; the message says why and what to do."""


def sag_m(run: PreparedRun) -> np.ndarray:
    """(3,) world: the loaded tool point minus the rigid model's (the compliance gives way)."""
    tool = TOOLS[run.preset.cell.tool]
    return tool.payload_mass_kg * GRAVITY_WORLD / (run.preset.moves[0].gains.compliance_n_mm * 1e3)


def loaded_tool_in_workpiece(run: PreparedRun, q: np.ndarray) -> np.ndarray:
    """(4, 4) the loaded tool point in the workpiece frame at q (controller model)."""
    T_w_tp = run.kin.forward(q, "tool_arm/tool_point").copy()
    T_w_tp[:3, 3] += sag_m(run)
    T_w_wp = run.kin.forward(q, "workpiece")
    return np.linalg.inv(T_w_wp) @ T_w_tp


def jog(
    run: PreparedRun,
    q: np.ndarray,
    *,
    translation_m: tuple[float, float, float],
    rotation_rad: tuple[float, float, float],
    frame: JogFrame,
) -> np.ndarray:
    """Joint configuration after the jog (only the tool arm's joints change)."""
    import trimesh

    T_w_tp = run.kin.forward(q, "tool_arm/tool_point").copy()
    R, p = T_w_tp[:3, :3], T_w_tp[:3, 3]
    d = np.asarray(translation_m, float)
    R_d = rpy_to_matrix(np.asarray(rotation_rad, float))
    target = np.eye(4)
    if frame == "tool":
        target[:3, :3], target[:3, 3] = R @ R_d, p + R @ d
    else:
        target[:3, :3], target[:3, 3] = R_d @ R, p + d
    res = solve_frame_ik(run.kin, "tool_arm/tool_point", target, q, margin_fraction=0.01)
    if not res.converged:
        raise JogRefused(
            "the jog leaves the tool arm's reach or its joint limits: jog the other way or "
            "take a smaller step"
        )
    q_new = np.array(q, float)
    cols = run.kin.arms["tool_arm"].cols
    q_new[cols] = res.q[cols]
    T_wp_tool = loaded_tool_in_workpiece(run, q_new)
    tip = T_wp_tool[:3, 3]
    gap = -float(trimesh.proximity.signed_distance(run.workpiece.mesh, tip[None, :])[0])
    gap -= TOOLS[run.preset.cell.tool].tip_radius_m
    if gap < _MIN_GAP_M:
        raise JogRefused(
            f"the jog would put the tool tip {gap * 1e3:.1f} mm from the part (negative: in "
            "it): jog away from the part, or touch it with a guarded move instead"
        )
    return q_new
