"""Where the collision surface strays from the real one: a per-vertex map and a path check.

MuJoCo collides the union of a part's convex pieces, not its mesh. The distance between the two
(`collision.distance_to_collision_surface`, measured from the true surface) says where a ball
pressed on the part would stop off the real surface: a bridge over a concavity, a notch between
two hulls. The map samples that distance at the vertices of the mesh subdivided to
`MAP_EDGE_M` (long side faces of an STL have vertices only at their ends), for drawing as a colour
map; `path_error` evaluates it on the points a task will touch, so that a run whose path lies
where the error exceeds a bound is refused before it starts.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import trimesh

from scenes.collision import TRACKING_COLLISION_ERROR_M, distance_to_collision_surface
from scenes.workpiece import Workpiece

MAP_EDGE_M = 0.004  # map resolution: well below the 5 mm ball, few enough vertices to draw
MAP_MAX_VERTICES = 60_000
# The colour scale saturates at twice the bound a run's path is checked against (what tracking
# tolerates, `scenes.collision.collision_error_bound`): yellow there, red beyond twice it
COLOUR_FULL_SCALE_M = 2.0 * TRACKING_COLLISION_ERROR_M


class CollisionErrorMap(NamedTuple):
    vertices_m: np.ndarray  # (V, 3) workpiece frame
    faces: np.ndarray  # (F, 3)
    error_m: np.ndarray  # (V,) distance to the collision surface [m]

    @property
    def max_m(self) -> float:
        return float(self.error_m.max()) if len(self.error_m) else 0.0


def collision_error_map(wp: Workpiece, *, max_edge_m: float = MAP_EDGE_M) -> CollisionErrorMap:
    """The part's surface, subdivided, with the collision error at every vertex."""
    v, f = np.asarray(wp.mesh.vertices), np.asarray(wp.mesh.faces)
    edge = max_edge_m
    while True:
        sv, sf = trimesh.remesh.subdivide_to_size(v, f, max_edge=edge, max_iter=12)
        if len(sv) <= MAP_MAX_VERTICES:
            break
        edge *= 1.5  # a large part: coarser map rather than a slow one
    err = distance_to_collision_surface(sv, wp.collision_pieces)
    return CollisionErrorMap(np.asarray(sv), np.asarray(sf), err)


def error_colours(error_m: np.ndarray, full_scale_m: float = COLOUR_FULL_SCALE_M) -> np.ndarray:
    """(V, 3) uint8: grey-green where exact, through yellow to red at `full_scale_m` and beyond."""
    t = np.clip(np.asarray(error_m) / full_scale_m, 0.0, 1.0)[:, None]
    exact = np.array([120, 190, 120], dtype=float)
    mid = np.array([235, 200, 40], dtype=float)
    bad = np.array([220, 30, 30], dtype=float)
    c = np.where(t < 0.5, exact + (mid - exact) * (2 * t), mid + (bad - mid) * (2 * t - 1))
    return c.round().astype(np.uint8)


class PathError(NamedTuple):
    max_m: float
    where_m: np.ndarray  # (3,) the path point with the largest error, workpiece frame
    fraction_over: float  # of the path points, those above the bound


def path_error(wp: Workpiece, points_m: np.ndarray, bound_m: float) -> PathError:
    """Collision error at the nearest true-surface points of `points_m` (workpiece frame)."""
    pts = np.asarray(points_m, dtype=np.float64)
    on_surface, _, _ = trimesh.proximity.closest_point(wp.mesh, pts)
    err = distance_to_collision_surface(on_surface, wp.collision_pieces)
    k = int(np.argmax(err))
    return PathError(float(err[k]), on_surface[k], float(np.mean(err > bound_m)))


def section_path(wp: Workpiece, point_m: np.ndarray, normal: np.ndarray, spacing_m: float = 1e-3):
    """Points along the part's section by the plane through `point_m` with `normal` (the plane
    a 2-D contour task moves in), at about `spacing_m`; (0, 3) when the plane misses the part."""
    lines = trimesh.intersections.mesh_plane(wp.mesh, np.asarray(normal, float), point_m)
    if len(lines) == 0:
        return np.zeros((0, 3))
    a, b = lines[:, 0], lines[:, 1]
    n = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / spacing_m)).astype(int)
    t = np.concatenate([np.arange(k) / k for k in n])
    seg = np.repeat(np.arange(len(lines)), n)
    return a[seg] + (b[seg] - a[seg]) * t[:, None]
