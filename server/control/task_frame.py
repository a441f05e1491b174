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

import numpy as np

from server.control.spatial import rotate_back, shift_jacobian, skew, wrench_to_frame_floats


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
        self.spin_rad = 0.0
        # the tool's z axis in task axes: the spin axis, constant during the move
        self.z_tool_in_task: tuple[float, float, float] = tuple(R_att_task0[2].tolist())

    @property
    def R_att_task(self) -> np.ndarray:
        """(3, 3) Rz(ψ) R0 on the tool; R0 on the workpiece (it does not spin)."""
        if not self.spin_rad or self.attached_to != "tool":
            return self.R0
        c, s = math.cos(self.spin_rad), math.sin(self.spin_rad)
        return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))).dot(self.R0)

    def spin(self, rate_rad_s: float, dt: float) -> None:
        self.spin_rad += rate_rad_s * dt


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
    if frame.attached_to == "tool":
        R = R_world_tp.dot(R_att_task)
        # (a copy at the tool point: p_world_tp may be the kinematics' view, and the pose is kept)
        p = p_world_tp + R_world_tp.dot(frame.p_m) if frame.has_offset else p_world_tp.copy()
        return TaskPose(R, p)
    return TaskPose(R_world_wp.dot(R_att_task), p_world_wp + R_world_wp.dot(frame.p_m))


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
    J = J_tool_point if at_tool_point else shift_jacobian(J_tool_point, p_task - p_tool_point)
    if J_workpiece is None:
        return J
    # J − shift(J_wp, r) without the copy shift_jacobian makes (this runs every tick):
    # v_wp at the task origin = v_wp + ω_wp × r = v_wp − [r]× ω_wp
    J = J - J_workpiece  # (6, 12)
    J[:3] += skew(p_task - p_workpiece).dot(J_workpiece[3:])
    return J


def twist_in_task(J_rel: np.ndarray, qd: np.ndarray, R_world_task: np.ndarray) -> np.ndarray:
    """(2, 3) rows Rᵀv, Rᵀω: the measured relative twist at the task origin, task axes."""
    return np.array(twist_in_task_floats(J_rel, qd, R_world_task.tolist())).reshape(2, 3)


def twist_in_task_floats(
    J_rel: np.ndarray, qd: np.ndarray, R_world_task: list[list[float]]
) -> list[float]:
    """`twist_in_task` as 6 floats Rᵀv, Rᵀω (R as 3 rows of 3 floats: the tick's form)."""
    t = J_rel.dot(qd).tolist()
    return rotate_back(R_world_task, t[:3]) + rotate_back(R_world_task, t[3:])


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
    return np.array(
        wrench_in_task_floats(
            wrench_sensor.tolist(), R_task_sensor.tolist(), p_sensor_in_tool_point.tolist(),
            R_world_task, p_task_minus_tool_point_world,
        )
    )  # fmt: skip


def wrench_in_task_floats(
    wrench_sensor: list[float],
    R_task_sensor: list[list[float]],
    p_sensor_in_tool_point: list[float],
    R_world_task: np.ndarray,
    p_task_minus_tool_point_world: np.ndarray | None,
) -> list[float]:
    """`wrench_in_task` with the wrench, R_task_sensor and the sensor offset as plain floats
    (the tick's form)."""
    # sensor origin in task coordinates: R_task_sensor p
    x, y, z = p_sensor_in_tool_point
    p_task_sensor = [r[0] * x + r[1] * y + r[2] * z for r in R_task_sensor]
    if p_task_minus_tool_point_world is not None:
        d = R_world_task.T.dot(p_task_minus_tool_point_world).tolist()
        p_task_sensor = [p_task_sensor[i] - d[i] for i in range(3)]
    return wrench_to_frame_floats(wrench_sensor, R_task_sensor, p_task_sensor)
