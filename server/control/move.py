"""A move compiled for the control tick: every figure in SI, constants of the law folded in.

`compile_move` is the only place that reads a `MoveSpec` (mm, deg, N/mm); the tick and its
stages read only `CompiledMove`. Per direction i of the task frame (x y z rx ry rz):

    velocity_part[i] = setpoint[i]            where i is velocity-controlled, else 0
    force_gain[i]    = k_f / K_c  (k_τ / K_rot) where i is force-controlled,   else 0

so that the hybrid law is one expression over all six directions (`hybrid_law.py`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from scenes.rotations import rpy_to_matrix
from server.control.feed import FeedSettings
from server.control.stop_conditions import StopRule, compile_stop
from task_library.schema import AXES, MoveSpec

TrackingMode = Literal["velocity", "force", "both"]


def normal_axis(force_mask, setpoint) -> int | None:
    """The task's normal: the force-controlled translation with the largest |setpoint| (the
    first of equals), None when no translation is force-controlled. The one rule used by the
    controller (tracking) and the metrics (force error, orientation error)."""
    best = None
    for i in range(3):
        if force_mask[i] and (best is None or abs(setpoint[i]) > abs(setpoint[best])):
            best = i
    return best


def travel_axes(force_mask) -> tuple[int, ...]:
    """The translations along which a move's travel (`stop.distance_mm`, the closed loop's start)
    is measured: the velocity-controlled ones. Along a force-controlled direction the tool only
    follows the part (and jitters with the contact): counting that motion would end a pass
    along an edge short of its length. All three when every translation is force-controlled."""
    axes = tuple(i for i in range(3) if not force_mask[i])
    return axes or (0, 1, 2)


def tangent_axis(force_mask, setpoint) -> int:
    """The velocity-controlled translation with the largest |setpoint| (0 when none is)."""
    best = None
    for i in range(3):
        if not force_mask[i] and (best is None or abs(setpoint[i]) > abs(setpoint[best])):
            best = i
    return 0 if best is None else best


class TrackingSettings(NamedTuple):
    mode: TrackingMode
    gain_per_s: float
    feedforward: bool
    curvature_model: bool  # feed-forward from the curvature filter (`curvature.py`)
    rotation_mask: tuple[bool, bool, bool]  # rx, ry, rz: where tracking may turn the frame
    chord_m: float


@dataclass(frozen=True)
class CompiledMove:
    """A move in SI units with the per-tick constants of the hybrid law folded in."""

    name: str
    attached_to: Literal["tool", "workpiece"]
    R_offset: np.ndarray  # (3, 3) task frame axes in the tool-point / workpiece frame (absolute)
    p_offset: np.ndarray  # (3,) task origin in that frame [m] (absolute)
    force_mask: np.ndarray  # (6,) bool: force-controlled directions
    setpoint: np.ndarray  # (6,) m/s, rad/s for velocity; N, N·m for force
    velocity_part: np.ndarray  # (6,) setpoint where velocity-controlled, else 0
    force_gain: np.ndarray  # (6,) k_f/K_c [m/(N·s)] or k_τ/K_rot where force-controlled, else 0
    compliance_m_n: float  # 1 / K_c, the controller's model of the tool compliance [m/N]
    max_speed_m_s: float
    max_rate_rad_s: float
    max_force_n: float  # safety: contact force above this stops the run
    joint_margin_stop: float  # safety: fraction of a joint's range kept from its limits
    contact_threshold_n: float  # contact is a force above this
    require_contact: bool  # once touched, losing contact stops the run (`contact_lost`)
    tangent_axis: int  # 0..2, see `tangent_axis`
    travel_axes: tuple[int, ...]  # translations whose motion counts as travel, see `travel_axes`
    normal_axis: int | None  # 0..2, see `normal_axis`
    tracking: TrackingSettings | None
    feed: FeedSettings | None  # deburring's feed law (run by `feed.FeedAdapter`), or None
    stop: StopRule
    spec: MoveSpec  # the source, for the session's reports; the controller never reads it

    @property
    def max_duration_s(self) -> float:
        return self.stop.max_duration_s

    @staticmethod
    def from_spec(move: MoveSpec) -> CompiledMove:
        return compile_move(move)


def corner_axis(force_mask, setpoint) -> tuple[float, float, float] | None:
    """The axis (task axes) a convex corner of the contour turns the frame about: the travel
    direction × the direction the tool pushes (the tangent turns towards the part), or None for
    a move without both (`tangent_axis`, `normal_axis`)."""
    t, n = tangent_axis(force_mask, setpoint), normal_axis(force_mask, setpoint)
    if t is None or n is None or t == n or not setpoint[t] or not setpoint[n]:
        return None
    e_t, e_n = np.zeros(3), np.zeros(3)
    e_t[t], e_n[n] = math.copysign(1.0, setpoint[t]), math.copysign(1.0, setpoint[n])
    return tuple(float(v) for v in np.cross(e_t, e_n))  # type: ignore[return-value]


def compile_move(move: MoveSpec) -> CompiledMove:
    mask = np.zeros(6, dtype=bool)
    sp = np.zeros(6)
    for i, ax in enumerate(AXES):
        d = getattr(move.directions, ax)
        mask[i] = d.is_force
        if i < 3:
            sp[i] = d.force_n if d.is_force else d.velocity_mm_s / 1000.0
        else:
            sp[i] = d.torque_nm if d.is_force else np.deg2rad(d.velocity_deg_s)
    g = move.gains
    k_lin = g.force_gain_per_s / (g.compliance_n_mm * 1000.0)
    k_rot = g.torque_gain_per_s / np.rad2deg(g.rotational_compliance_nm_deg)
    gains = np.array([k_lin] * 3 + [k_rot] * 3)
    velocity_part = np.where(mask, 0.0, sp)
    force_gain = np.where(mask, gains, 0.0)
    R_offset = rpy_to_matrix(np.deg2rad(move.task_frame.pose.rpy_deg))
    p_offset = np.array(move.task_frame.pose.xyz_mm) / 1000.0
    for a in (mask, sp, velocity_part, force_gain, R_offset, p_offset):
        a.setflags(write=False)
    tr = move.tracking
    tracking = None
    if tr.mode != "off":
        tracking = TrackingSettings(
            mode=tr.mode,
            gain_per_s=tr.gain_per_s,
            feedforward=tr.feedforward,
            curvature_model=tr.curvature_model,
            rotation_mask=tuple(a in tr.axes for a in ("rx", "ry", "rz")),  # type: ignore[arg-type]
            chord_m=tr.chord_mm / 1000.0,
        )
    return CompiledMove(
        name=move.name,
        attached_to=move.task_frame.attached_to,
        R_offset=R_offset,
        p_offset=p_offset,
        force_mask=mask,
        setpoint=sp,
        velocity_part=velocity_part,
        force_gain=force_gain,
        compliance_m_n=1.0 / (g.compliance_n_mm * 1000.0),
        max_speed_m_s=move.limits.max_speed_mm_s / 1000.0,
        max_rate_rad_s=float(np.deg2rad(move.limits.max_angular_speed_deg_s)),
        max_force_n=move.limits.max_force_n,
        joint_margin_stop=move.limits.joint_margin_stop,
        contact_threshold_n=move.contact_threshold_n,
        require_contact=move.require_contact,
        tangent_axis=tangent_axis(mask, sp),
        travel_axes=travel_axes(mask),
        normal_axis=normal_axis(mask, sp),
        tracking=tracking,
        feed=FeedSettings.from_spec(move.feed) if move.feed.enabled else None,
        stop=compile_stop(move.stop, move.max_duration_s, corner_axis(mask, sp)),
        spec=move,
    )


def normal_sign(move: CompiledMove) -> float:
    """+1 when the normal force setpoint pushes along +axis, −1 against it (1 without normal)."""
    n = move.normal_axis
    return 1.0 if n is None else math.copysign(1.0, move.setpoint[n]) if move.setpoint[n] else 0.0
