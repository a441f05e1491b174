"""Placing a task frame on a surface from a click ray (pure geometry, no viser).

The browser gives a ray in world coordinates; the intersection is computed here with trimesh on
the true workpiece mesh (not on the rendered triangles or MuJoCo's convex pieces), in the
workpiece frame, so the placed frame is exact to the mesh.
"""

from __future__ import annotations

import numpy as np
import trimesh

from scenes.rotations import matrix_to_quat_wxyz, matrix_to_rpy, quat_wxyz_to_matrix, rpy_to_matrix


def pose_matrix(xyz_wxyz: np.ndarray) -> np.ndarray:
    """(7,) xyz + quaternion wxyz → 4×4."""
    T = np.eye(4)
    T[:3, :3] = quat_wxyz_to_matrix(xyz_wxyz[3:7])
    T[:3, 3] = xyz_wxyz[:3]
    return T


def wxyz(R: np.ndarray) -> np.ndarray:
    return matrix_to_quat_wxyz(R)


def frame_on_surface(point: np.ndarray, normal: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """4×4 frame at `point` with z = `normal` and x as close to `x_hint` as the plane allows."""
    z = normal / np.linalg.norm(normal)
    for hint in (x_hint, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        x = hint - z * float(hint @ z)
        if np.linalg.norm(x) > 1e-6:  # the hint is not along the normal
            break
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = point
    return T


def pick_on_mesh(
    mesh: trimesh.Trimesh,
    T_world_mesh: np.ndarray,
    ray_origin_world: np.ndarray,
    ray_direction_world: np.ndarray,
    x_hint_mesh: np.ndarray = np.array([1.0, 0.0, 0.0]),  # noqa: B008 (read-only constant)
) -> np.ndarray | None:
    """First hit of the ray on `mesh` as a frame in the mesh frame (z = outward normal), or None.

    The normal is the face normal oriented against the ray, so clicking a surface always gives
    the side the operator sees.
    """
    T_inv = np.linalg.inv(T_world_mesh)
    o = T_inv[:3, :3] @ np.asarray(ray_origin_world, float) + T_inv[:3, 3]
    d = T_inv[:3, :3] @ np.asarray(ray_direction_world, float)
    d /= np.linalg.norm(d)
    locations, _rays, faces = mesh.ray.intersects_location([o], [d], multiple_hits=True)
    if len(locations) == 0:
        return None
    k = int(np.argmin((locations - o) @ d))  # nearest hit along the ray
    n = np.asarray(mesh.face_normals[faces[k]], float)
    if n @ d > 0:
        n = -n
    return frame_on_surface(locations[k], n, np.asarray(x_hint_mesh, float))


def matrix_to_pose_mm_deg(T: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """4×4 → (xyz_mm, rpy_deg) as the preset writes poses (R = Rz·Ry·Rx, fixed axes)."""
    rpy = np.rad2deg(matrix_to_rpy(T[:3, :3]))
    xyz = tuple(round(float(v) * 1000.0, 4) for v in T[:3, 3])
    return xyz, tuple(round(float(v), 4) for v in rpy)


def pose_mm_deg_to_matrix(xyz_mm: tuple[float, ...], rpy_deg: tuple[float, ...]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(np.deg2rad(rpy_deg))
    T[:3, 3] = np.asarray(xyz_mm, float) / 1000.0
    return T
