"""A seam for an imported mesh: its section by a plane, the loop through a taught point.

An imported mesh comes without ground truth. For a contour taught by a click, the contour the
tool should trace is the section of the true surface by the plane through the click square to the
axis the contour turns about; that loop (metrics and drawing only — the controller never sees it)
lets coverage and force/orientation errors be judged as on the built-in parts.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from scenes.workpiece import Seam, Workpiece, WorkpieceError

SAMPLE_M = 1e-3  # spacing of the resampled loop


def _chain(segments: np.ndarray) -> list[np.ndarray]:
    """(n, 2, 3) segments → closed loops of points (endpoints matched to 1 µm)."""
    keys = np.round(segments / 1e-6).astype(np.int64)
    ends: dict[tuple, list[int]] = {}
    for i, seg in enumerate(keys):
        for end in seg:
            ends.setdefault(tuple(end), []).append(i)
    used = np.zeros(len(segments), bool)
    loops = []
    for start in range(len(segments)):
        if used[start]:
            continue
        used[start] = True
        pts = [segments[start][0]]
        key, closed = tuple(keys[start][1]), False
        first = tuple(keys[start][0])
        while True:
            if key == first:
                closed = True
                break
            nxt = [j for j in ends.get(key, []) if not used[j]]
            if not nxt:
                break
            j = nxt[0]
            used[j] = True
            a, b = (0, 1) if tuple(keys[j][0]) == key else (1, 0)
            pts.append(segments[j][a])
            key = tuple(keys[j][b])
        if closed and len(pts) >= 4:
            loops.append(np.array(pts))
    return loops


def section_seam(mesh, point_m: np.ndarray, plane_normal: np.ndarray) -> Seam:
    """The closed section loop of `mesh` by the plane (point, normal) nearest to `point`,
    resampled every `SAMPLE_M`, with outward normals in the plane."""
    point_m = np.asarray(point_m, float)
    b = np.asarray(plane_normal, float)
    b = b / np.linalg.norm(b)
    # trimesh's `section` builds its paths with networkx, which this project does not install:
    # take the raw segments and chain them here
    segments = trimesh.intersections.mesh_plane(mesh, b, point_m)
    loops = _chain(np.asarray(segments, float))
    if not loops:
        raise WorkpieceError("the seam plane does not cut the mesh in a closed loop")
    loop = min(loops, key=lambda d: float(np.min(np.linalg.norm(d - point_m, axis=1))))
    if np.linalg.norm(loop[0] - loop[-1]) < 1e-9:
        loop = loop[:-1]
    seg = np.linalg.norm(np.diff(np.vstack([loop, loop[:1]]), axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    closed_pts = np.vstack([loop, loop[:1]])
    n = max(8, int(total / SAMPLE_M))
    s_new = np.linspace(0.0, total, n, endpoint=False)
    pts = np.column_stack([np.interp(s_new, s, closed_pts[:, k]) for k in range(3)])
    tang = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    normals = np.cross(tang, b)
    # outward: away from the material, as the mesh's nearest face normal says at one sample
    k = int(np.argmin(np.linalg.norm(pts - point_m, axis=1)))
    _, _, tri = mesh.nearest.on_surface(pts[k : k + 1])
    if float(normals[k] @ mesh.face_normals[tri[0]]) < 0:
        normals = -normals
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return Seam(pts, tang, normals, True, np.zeros(len(pts)))


def with_section_seam(wp: Workpiece, point_m: np.ndarray, plane_normal: np.ndarray) -> Workpiece:
    """`wp` with the section loop as its seam (a part that has a seam keeps its own)."""
    if wp.seam is not None:
        return wp
    return dataclasses.replace(wp, seam=section_seam(wp.mesh, point_m, plane_normal))
