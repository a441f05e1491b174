"""The task frame: its pose, the relative Jacobian at its origin, and the measurements in it.

The task frame t is attached to the tool point (it moves with the tool) or to the workpiece. Its
axes in the attachment frame are R_att_task = Rz(ψ) R0 on the tool, R0 on the workpiece: R0 is
the move's taught pose, ψ the frame spin — the part of the commanded rotation about the
axisymmetric tool's own axis, which turns the frame on the tool instead of the wrist
(`hybrid_law.split_spin`), kept from move to move (`start_frame`).

The relative Jacobian maps [q̇_tool_arm; q̇_part_arm] to the twist [v; ω] of the tool relative
to the workpiece at the task origin, world axes:

    J_rel = shift(J_tool_point, p_t − p_tp) − shift(J_workpiece, p_t − p_wp)      (6, 12)

(the workpiece term only when the part arm holds it). The measured contact wrench, at the
sensor origin in sensor axes, is moved to the task origin in task axes by
`spatial.wrench_to_frame`; the sensor frame has the tool point's axes (it sits back along the
tool's z), so R_task_sensor = R_att_taskᵀ for a tool frame.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numba
import numpy as np

from server.control.spatial import shift_jacobian_into, wrench_to_frame_into
from server.control.wrench import contact_wrench_into


class TaskPose(NamedTuple):
    R_world_task: np.ndarray  # (3, 3)
    p_world_task: np.ndarray  # (3,) task origin [m]


class FrameOnAttachment:
    """Task axes and origin in the attachment frame (tool point or workpiece), spin included."""

    def __init__(
        self,
        attached_to: Literal["tool", "workpiece"],
        R_att_task0: np.ndarray,
        p_att_task_m: np.ndarray,
    ) -> None:
        self.attached_to = attached_to
        self.R0 = R_att_task0  # (3, 3)
        self.p_m = p_att_task_m  # (3,)
        self.has_offset = bool(p_att_task_m.any())  # origin away from the attachment origin
        self.at_tool_point = attached_to == "tool" and not self.has_offset
        self.state = np.zeros(1)  # the spin ψ [rad] (the tick's compiled pass advances it)
        # the tool's z axis in task axes: the spin axis, constant during the move
        self.z_tool_in_task: tuple[float, float, float] = tuple(R_att_task0[2].tolist())

    @property
    def R_att_task(self) -> np.ndarray:
        """(3, 3) Rz(ψ) R0 on the tool; R0 on the workpiece (it does not spin)."""
        if not self.spin_rad or self.attached_to != "tool":
            return self.R0
        out = np.empty((3, 3))
        _spun_into(self.R0, self.spin_rad, out)
        return out

    spin_rad = property(
        lambda self: float(self.state[0]), lambda self, v: self.state.__setitem__(0, v)
    )

    def spin(self, rate_rad_s: float, dt: float) -> None:
        self.state[0] += rate_rad_s * dt


def start_frame(
    attached_to: Literal["tool", "workpiece"],
    R_offset: np.ndarray,
    p_offset: np.ndarray,
    previous: FrameOnAttachment | None,
) -> FrameOnAttachment:
    """The frame of a new move: its pose, absolute in the frame it is attached to (the workpiece
    frame or the tool-point frame; `task_library.schema.TaskFrameSpec`), never composed with the
    frame that ran before. The one thing carried from move to move is the frame spin ψ: the turn
    about the (axisymmetric) tool's own axis that tracking gives the frame instead of A6 — it
    stands for a turn of the tool, so a tool frame keeps it, as it would keep a turn of A6; a
    workpiece frame stays as taught (and leaves ψ as it was)."""
    frame = FrameOnAttachment(attached_to, R_offset, p_offset)
    frame.spin_rad = previous.spin_rad if previous is not None else 0.0
    return frame


def task_pose(
    frame: FrameOnAttachment,
    R_att_task: np.ndarray,
    R_world_tp: np.ndarray,
    p_world_tp: np.ndarray,
    R_world_wp: np.ndarray,
    p_world_wp: np.ndarray,
) -> TaskPose:
    """Pose of the task frame in world from the attachment frame's pose."""
    R, p = np.empty((3, 3)), np.empty(3)
    _task_pose_into(
        frame.attached_to == "tool", R_att_task, frame.p_m, R_world_tp, p_world_tp, R_world_wp,
        p_world_wp, R, p,
    )  # fmt: skip
    return TaskPose(R, p)


def relative_jacobian(
    J_tool_point: np.ndarray,
    J_workpiece: np.ndarray | None,
    p_task: np.ndarray,
    p_tool_point: np.ndarray,
    p_workpiece: np.ndarray,
    *,
    at_tool_point: bool,
) -> np.ndarray:
    """(6, 12) twist of the tool relative to the workpiece at the task origin, world axes.

    J_tool_point, J_workpiece: (6, 12) frame Jacobians at their origins, world axes (None: the
    workpiece does not move). at_tool_point: the task origin is the tool point (no shift)."""
    J = np.empty_like(J_tool_point, dtype=float)
    has_wp = J_workpiece is not None
    _relative_jacobian_into(
        J_tool_point, J_workpiece if has_wp else J_tool_point, has_wp, p_task, p_tool_point,
        p_workpiece, J,
    )  # fmt: skip
    return J


def twist_in_task(J_rel: np.ndarray, qd: np.ndarray, R_world_task: np.ndarray) -> np.ndarray:
    """(2, 3) rows Rᵀv, Rᵀω: the measured relative twist at the task origin, task axes."""
    out = np.empty(6)
    _twist_in_task_into(J_rel, qd, R_world_task, out)
    return out.reshape(2, 3)


def wrench_in_task(
    wrench_sensor: np.ndarray,
    R_task_sensor: np.ndarray,
    p_sensor_in_tool_point: np.ndarray,
    R_world_task: np.ndarray,
    p_task_minus_tool_point_world: np.ndarray | None,
) -> np.ndarray:
    """(6,) contact wrench [f; m] at the task origin, task axes, from the sensor's.

    p_sensor_in_tool_point: sensor origin in the tool-point frame [m];
    p_task_minus_tool_point_world: task origin minus tool point, world axes [m] (None: the task
    origin is the tool point)."""
    out = np.empty(6)
    d = np.zeros(3) if p_task_minus_tool_point_world is None else p_task_minus_tool_point_world
    _wrench_in_task_into(
        np.asarray(wrench_sensor, float), np.asarray(R_task_sensor, float),
        np.asarray(p_sensor_in_tool_point, float), R_world_task, np.asarray(d, float), out,
    )  # fmt: skip
    return out


class Measurement(NamedTuple):
    """The task frame at this tick's q and what is measured in it (`measure`)."""

    R: np.ndarray  # (3, 3) task axes in world
    p: np.ndarray  # (3,) task origin, world [m]
    R_w_wp: np.ndarray  # (3, 3) workpiece axes in world
    p_w_wp: np.ndarray  # (3,) workpiece origin, world [m]
    J_rel: np.ndarray  # (6, 12) relative twist at the task origin, world axes
    twist: np.ndarray  # (6,) v, ω: measured relative twist, task axes
    wrench: np.ndarray  # (6,) contact wrench, tool on workpiece, task axes
    force_n: float  # |contact force| [N]
    contact: bool  # the force above the move's contact threshold
    p_tp_wp: np.ndarray  # (3,) tool point in the workpiece frame [m]
    on_tool: bool  # the frame is attached to the tool
    at_tool_point: bool  # … with its origin at the tool point


def measure(
    frame: FrameOnAttachment,
    R_world_tp: np.ndarray,
    p_world_tp: np.ndarray,
    J_tool_point: np.ndarray,
    R_world_wp: np.ndarray,
    p_world_wp: np.ndarray,
    J_workpiece: np.ndarray | None,
    qd: np.ndarray,
    wrench_raw: np.ndarray,
    bias: np.ndarray,
    payload: tuple[float, np.ndarray],
    p_sensor_in_tool_point: np.ndarray,
    contact_threshold_n: float,
) -> Measurement:
    """The whole stage in one compiled pass: the frame's axes (`FrameOnAttachment.R_att_task`),
    `task_pose`, `relative_jacobian`, `twist_in_task`, the contact wrench
    (`wrench.contact_wrench_into`: raw − bias − the payload (mass, centre of mass in the sensor
    frame)) moved by `wrench_in_task`, and the tool point in the workpiece frame. The tool
    point's frame has the sensor's axes. J_workpiece None: the workpiece does not move."""
    R, p, J, tw, w, p_tp_wp = (
        np.empty((3, 3)), np.empty(3), np.empty((6, 12)), np.empty(6), np.empty(6), np.empty(3)
    )  # fmt: skip
    has_wp = J_workpiece is not None
    on_tool = frame.attached_to == "tool"
    force_n = measure_into(
        on_tool, frame.R0, frame.spin_rad if on_tool else 0.0, frame.p_m, R_world_tp, p_world_tp,
        J_tool_point, R_world_wp, p_world_wp, J_workpiece if has_wp else J_tool_point, has_wp, qd,
        wrench_raw, bias, payload[0], payload[1], p_sensor_in_tool_point, R, p, J, tw, w, p_tp_wp,
    )  # fmt: skip
    return Measurement(
        R, p, R_world_wp, p_world_wp, J, tw, w, force_n, force_n > contact_threshold_n, p_tp_wp,
        on_tool, frame.at_tool_point,
    )  # fmt: skip


# --- the compiled stage (arrays in, arrays out; numba) ----------------------------------------
@numba.njit(cache=True)
def _spun_into(R0, spin_rad, out):
    """out = Rz(ψ) R0."""
    c, s = math.cos(spin_rad), math.sin(spin_rad)
    for j in range(3):
        out[0, j] = c * R0[0, j] - s * R0[1, j]
        out[1, j] = s * R0[0, j] + c * R0[1, j]
        out[2, j] = R0[2, j]


@numba.njit(cache=True)
def _task_pose_into(on_tool, R_att, p_att, R_w_tp, p_w_tp, R_w_wp, p_w_wp, R, p):
    R_a, p_a = (R_w_tp, p_w_tp) if on_tool else (R_w_wp, p_w_wp)
    for i in range(3):
        for j in range(3):
            R[i, j] = R_a[i, 0] * R_att[0, j] + R_a[i, 1] * R_att[1, j] + R_a[i, 2] * R_att[2, j]
        p[i] = p_a[i] + (R_a[i, 0] * p_att[0] + R_a[i, 1] * p_att[1] + R_a[i, 2] * p_att[2])


@numba.njit(cache=True)
def _relative_jacobian_into(J_tp, J_wp, has_wp, p_task, p_tp, p_wp, J):
    """J = shift(J_tp, p_task − p_tp) − shift(J_wp, p_task − p_wp) (`spatial.shift_jacobian`)."""
    shift_jacobian_into(J_tp, p_task - p_tp, J)
    if has_wp:
        J_wp_task = np.empty_like(J)
        shift_jacobian_into(J_wp, p_task - p_wp, J_wp_task)
        J -= J_wp_task


@numba.njit(cache=True)
def _twist_in_task_into(J_rel, qd, R, out):
    """out (6,) = Rᵀ (J_rel q̇)[:3], Rᵀ (J_rel q̇)[3:]."""
    t = np.zeros(6)
    for i in range(6):
        for j in range(J_rel.shape[1]):
            t[i] += J_rel[i, j] * qd[j]
    for k in range(2):
        for i in range(3):
            out[3 * k + i] = R[0, i] * t[3 * k] + R[1, i] * t[3 * k + 1] + R[2, i] * t[3 * k + 2]


@numba.njit(cache=True)
def _wrench_in_task_into(w_s, R_t_s, p_sensor_tp, R_w_t, d_world, out):
    """out (6,): the wrench w_s at the sensor origin, sensor axes → at the task origin, task axes
    (`spatial.wrench_to_frame`). The sensor origin in task coordinates is R_t_s p_sensor_tp −
    R_w_tᵀ d_world (d: task origin − tool point, world)."""
    p = R_t_s.dot(p_sensor_tp) - R_w_t.T.dot(d_world)
    wrench_to_frame_into(w_s, R_t_s, p, out)


@numba.njit(cache=True)
def measure_into(
    on_tool, R0, spin_rad, p_att, R_w_tp, p_w_tp, J_tp, R_w_wp, p_w_wp, J_wp, has_wp, qd, w_raw, bias,
    mass_kg, com, p_sensor_tp, R, p, J, tw, w, p_tp_wp,
):  # fmt: skip
    R_att = np.empty((3, 3))  # Rz(ψ) R0 (ψ = 0: R0 itself, exactly)
    _spun_into(R0, spin_rad, R_att)
    _task_pose_into(on_tool, R_att, p_att, R_w_tp, p_w_tp, R_w_wp, p_w_wp, R, p)
    _relative_jacobian_into(J_tp, J_wp, has_wp, p, p_w_tp, p_w_wp, J)
    _twist_in_task_into(J, qd, R, tw)
    w_s = np.empty(6)
    contact_wrench_into(w_raw, bias, mass_kg, com, R_w_tp, w_s)  # sensor axes = tool point's
    R_t_s = np.empty((3, 3))  # sensor (tool point) axes → task axes: R_attᵀ on the tool
    for i in range(3):
        for j in range(3):
            if on_tool:
                R_t_s[i, j] = R_att[j, i]
            else:  # Rᵀ R_w_tp
                R_t_s[i, j] = (
                    R[0, i] * R_w_tp[0, j] + R[1, i] * R_w_tp[1, j] + R[2, i] * R_w_tp[2, j]
                )
    _wrench_in_task_into(w_s, R_t_s, p_sensor_tp, R, p - p_w_tp, w)
    for i in range(3):  # Rᵀ_w_wp (p_tp − p_wp)
        p_tp_wp[i] = (R_w_wp[0, i] * (p_w_tp[0] - p_w_wp[0]) + R_w_wp[1, i] * (p_w_tp[1] - p_w_wp[1])
                      + R_w_wp[2, i] * (p_w_tp[2] - p_w_wp[2]))  # fmt: skip
    return math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
