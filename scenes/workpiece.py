"""Workpiece data: a mesh, its convex collision pieces and its ground-truth seam.

Everything is expressed in the *workpiece frame* (metres). The seam is ground truth for metrics and
drawing only: the controller never sees it, it tracks with forces. Also here, for every module
that builds or loads a part: its errors, `seam_from_samples` and `copy_workpiece`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import trimesh

from scenes.errors import DuetError


class WorkpieceError(DuetError, ValueError):
    """A workpiece cannot be built or loaded as asked."""


class UnknownWorkpieceError(WorkpieceError):
    """No built-in workpiece has that name."""


@dataclass(frozen=True)
class Seam:
    """The contour a task follows, sampled densely, in the workpiece frame.

    points_m:      (N, 3) positions on the surface [m]
    tangents:      (N, 3) unit tangents, in the direction of increasing index
    normals:       (N, 3) unit outward surface normals (pointing away from the material)
    closed:        True when the last point connects back to the first
    burr_height_m: (N,) burr height along the seam [m] (deburring parts; zeros otherwise)
    """

    points_m: np.ndarray
    tangents: np.ndarray
    normals: np.ndarray
    closed: bool
    burr_height_m: np.ndarray

    def __post_init__(self) -> None:
        for name in ("points_m", "tangents", "normals", "burr_height_m"):
            getattr(self, name).setflags(write=False)

    @property
    def length_m(self) -> float:
        d = np.diff(self.points_m, axis=0)
        total = float(np.linalg.norm(d, axis=1).sum())
        if self.closed:
            total += float(np.linalg.norm(self.points_m[0] - self.points_m[-1]))
        return total

    @property
    def arc_length_m(self) -> np.ndarray:
        """(N,) cumulative arc length at each point, starting at 0."""
        d = np.linalg.norm(np.diff(self.points_m, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(d)])


@dataclass(frozen=True)
class Workpiece:
    """A part the cell can hold.

    mesh:              the true surface (watertight), workpiece frame [m]
    collision_pieces:  convex meshes whose union MuJoCo collides with (it uses convex hulls)
    collision_error_max_m: largest distance found between the collision surface and `mesh`
    seam:              ground-truth contour (metrics only), or None for imported meshes
    collision_error_median_m: median of the same distance over the surface samples (NaN: unknown)
    visual_pieces:     display-only meshes that are neither `mesh` nor collided with (e.g. a burr
                       that a process model removes, which MuJoCo geometry cannot do)
    """

    name: str
    mesh: trimesh.Trimesh
    collision_pieces: tuple[trimesh.Trimesh, ...]
    collision_error_max_m: float
    seam: Seam | None
    description: str = ""
    params: dict = field(default_factory=dict)
    collision_error_median_m: float = float("nan")
    visual_pieces: tuple[trimesh.Trimesh, ...] = ()


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def seam_from_samples(
    points_m: np.ndarray,
    tangents: np.ndarray,
    normals: np.ndarray,
    *,
    closed: bool,
    burr_height_m: np.ndarray | None = None,
) -> Seam:
    """A `Seam` from sampled points, tangents and normals (any length: they are made unit), with
    no burr unless `burr_height_m` is given."""
    points_m = np.ascontiguousarray(points_m, dtype=np.float64)
    burr = np.zeros(len(points_m)) if burr_height_m is None else np.asarray(burr_height_m, float)
    return Seam(
        points_m=points_m,
        tangents=_unit(np.asarray(tangents, dtype=np.float64)),
        normals=_unit(np.asarray(normals, dtype=np.float64)),
        closed=closed,
        burr_height_m=np.ascontiguousarray(burr),
    )


def copy_workpiece(wp: Workpiece) -> Workpiece:
    """`wp` with its own meshes and params: trimesh meshes are mutable (apply_transform...), so a
    caller must not edit a cached instance."""
    return replace(
        wp,
        mesh=wp.mesh.copy(),
        collision_pieces=tuple(p.copy() for p in wp.collision_pieces),
        visual_pieces=tuple(p.copy() for p in wp.visual_pieces),
        params=dict(wp.params),
    )
