"""Rotations, in one place: elementary rotations, roll-pitch-yaw, quaternions, axis-angle.

Conventions (the project's, README "Conventions"): roll-pitch-yaw is fixed-axis x, then y, then
z, i.e. R = Rz(yaw) Ry(pitch) Rx(roll) — the `rpy_deg` of every pose in a preset; quaternions are
(w, x, y, z). Angles in rad. Pure numpy, at the bottom of the layers (scenes, the controller, the
session and the panels all use it).
"""

from __future__ import annotations

import math

import numpy as np


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rpy_to_matrix(rpy_rad) -> np.ndarray:
    """Fixed-axis roll-pitch-yaw (x, then y, then z about the fixed frame): R = Rz Ry Rx."""
    r, p, y = rpy_rad
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """(3,) roll, pitch, yaw [rad] of R = Rz Ry Rx; pitch in [−π/2, π/2]. At pitch ±π/2 (gimbal
    lock) roll and yaw are not separable; the split returned then still rebuilds R."""
    R = np.asarray(R, dtype=float)
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(R[2, 0]) < 1.0 - 1e-12:
        return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])
    # cos(pitch) = 0: only yaw ∓ roll is defined; take roll = 0
    return np.array([0.0, pitch, math.atan2(-R[0, 1], R[1, 1])])


def rpy_deg_to_matrix(rpy_deg) -> np.ndarray:
    """`rpy_to_matrix` of a preset's `rpy_deg`."""
    return rpy_to_matrix(np.deg2rad(np.asarray(rpy_deg, dtype=float)))


def matrix_to_rpy_deg(R, decimals: int = 6) -> tuple[float, float, float]:
    """A preset's `rpy_deg` for R (rounded to `decimals`, no −0.0): the inverse of
    `rpy_deg_to_matrix`."""
    return tuple(round(math.degrees(a), decimals) + 0.0 for a in matrix_to_rpy(R))  # type: ignore[return-value]


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Rotation matrix → unit quaternion (w, x, y, z), w ≥ 0."""
    R = np.asarray(R, dtype=float)
    t = np.trace(R)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k]) * 2
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def quat_wxyz_to_matrix(q_wxyz) -> np.ndarray:
    """Quaternion (w, x, y, z), normalised here → rotation matrix."""
    w, x, y, z = np.asarray(q_wxyz, dtype=float) / np.linalg.norm(q_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def axis_angle_to_matrix(axis, angle_rad: float) -> np.ndarray:
    """Rodrigues: rotation by angle_rad about `axis` (normalised here)."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1.0 - np.cos(angle_rad)) * (K @ K)


def rotation_angle(R: np.ndarray) -> float:
    """Angle [rad] of a rotation matrix, in [0, π]; robust near 0 and π (atan2 of the
    antisymmetric and symmetric parts, where acos of the trace alone loses precision)."""
    R = np.asarray(R, dtype=float)
    v = (R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
    return float(math.atan2(math.hypot(*v) / 2.0, (np.trace(R) - 1.0) / 2.0))
