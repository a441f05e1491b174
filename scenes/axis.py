"""The axis a contour through a click turns about, proposed from the part (the new-task flow).

A contour taught by a click runs round an axis â of the part: its tangent is â × n̂ at the click.
Parts do not always stand on their base, so â is read from the part itself, in this order:

1. `extrusion`: the part is an exact extrusion (`scenes.extrusion.find_extrusion`): its axis —
   z first, and of several (a box is an extrusion along each of its axes) one the clicked face
   runs along (its normal within 70° of square to it).
2. `seam plane`: a built-in part with a seam (the contour the metrics use): the normal of the
   plane fitted to the seam's points (SVD), when they lie close to a plane and span it.
3. `curvature`: the face's principal curvature directions at the click, from the normals of the
   faces round it (area weighted, within a radius that grows until the patch is curved): on a
   wall swept along â (a prism, a cylinder) or turned about it (a drafted wall, a cone) every
   normal has the same component along â, so â is the direction in which the normals do not
   vary — the eigenvector of their covariance Σ A (n − n̄)(n − n̄)ᵀ with the smallest eigenvalue
   (on a straight wall, the direction of least curvature along it; on a drafted wall the axis
   itself, where the least curvature would be the slanted generator). The contour runs along
   the direction of most curvature, where the normals vary most (the largest eigenvalue).
4. `part z`: no curvature found (a flat face): the workpiece z, as before.

An axis within `SNAP_DEG` of a coordinate axis of the part is snapped to it (a disc standing on
its base keeps exactly z), and its sign is chosen so that its largest coordinate is positive.
`edge_axis` gives the operator's other choice: the direction of the feature edge of the mesh
nearest the click (two faces meeting at more than `EDGE_ANGLE_DEG`).
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np

from scenes.extrusion import find_extrusion
from scenes.workpiece import Workpiece

AxisSource = Literal["extrusion", "seam plane", "curvature", "part z"]
SNAP_DEG = 0.5
EDGE_ANGLE_DEG = 30.0
# a seam is planar when its points stand off their fitted plane by under this share of its span
_SEAM_FLATNESS = 0.2
# a patch is curved when its normals spread (the largest eigenvalue of their covariance, per
# unit area) by more than ~2°, and turn about one axis: the smallest eigenvalue under a tenth of
# the middle one, which is at least this share of the largest (a sphere: no axis)
_SPREAD = 1e-3
_ONE_AXIS = 0.1
_MIDDLE = 1e-3
_PATCH_RADII_M = (0.01, 0.02, 0.04, 0.08)
_CAP_COS = math.cos(math.radians(20.0))  # a normal this close to an extrusion axis: its cap


class ProposedAxis(NamedTuple):
    axis: np.ndarray  # (3,) unit, workpiece frame
    source: AxisSource


def canonical_axis(v: np.ndarray) -> np.ndarray:
    """`v` made unit, snapped to a coordinate axis within `SNAP_DEG`, its largest coordinate
    positive."""
    a = np.asarray(v, float)
    a = a / np.linalg.norm(a)
    k = int(np.argmax(np.abs(a)))
    if abs(a[k]) >= math.cos(math.radians(SNAP_DEG)):
        a = np.eye(3)[k] * np.sign(a[k])
    return a if a[k] > 0.0 else -a


def _seam_axis(wp: Workpiece) -> np.ndarray | None:
    seam = wp.seam
    if seam is None or len(seam.points_m) < 3:
        return None
    p = np.asarray(seam.points_m, float)
    _, s, vt = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)
    if s[1] <= 1e-9 or s[2] > _SEAM_FLATNESS * s[1]:
        return None  # a straight seam (no plane) or one far from any plane
    return vt[2]


def curvature_directions(
    wp: Workpiece, point_wp_m: np.ndarray, normal_wp: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """(least, most): the directions of least and most curvature of the clicked face at the click,
    or None where the patch round it is flat up to the largest radius tried. The patch keeps the
    faces whose normals are within 60° of the clicked one: the face itself, not a collar or a cap
    beside it (whose normals, along the axis, would swamp the wall's)."""
    mesh = wp.mesh
    centres = mesh.triangles_center
    normals = mesh.face_normals
    areas = mesh.area_faces
    p = np.asarray(point_wp_m, float)
    n0 = np.asarray(normal_wp, float) / np.linalg.norm(normal_wp)
    d = np.linalg.norm(centres - p, axis=1)
    same_face = normals @ n0 > 0.5
    for r in _PATCH_RADII_M:
        near = (d < r) & same_face
        if near.sum() < 3:
            continue
        n, w = normals[near], areas[near] / areas[near].sum()
        dn = n - w @ n
        evals, evecs = np.linalg.eigh((dn * w[:, None]).T @ dn)  # ascending
        if (
            evals[2] >= _SPREAD
            and evals[1] >= _MIDDLE * evals[2]
            and evals[0] <= _ONE_AXIS * evals[1]
        ):
            return evecs[:, 0], evecs[:, 2]
    return None


def propose_axis(wp: Workpiece, point_wp_m: np.ndarray, normal_wp: np.ndarray) -> ProposedAxis:
    """The axis the contour through the click (point, outward normal; workpiece frame) turns
    about, and where it came from (the module docstring)."""
    n = np.asarray(normal_wp, float) / np.linalg.norm(normal_wp)
    first = None
    for k in (2, 0, 1):  # z first: a part standing on its base keeps it (a box is one along all)
        ext = find_extrusion(wp.mesh, axes=(k,))
        if ext is None:
            continue
        a = canonical_axis(ext.R_mesh_ext[:, 2])
        if abs(float(a @ n)) < _CAP_COS:  # the click is on a side wall: its contour runs round a
            return ProposedAxis(a, "extrusion")
        first = a if first is None else first
    if first is not None:  # clicked on a cap: the axis still (no contour runs round it there)
        return ProposedAxis(first, "extrusion")
    a = _seam_axis(wp)
    if a is not None:
        return ProposedAxis(canonical_axis(a), "seam plane")
    dirs = curvature_directions(wp, point_wp_m, normal_wp)
    if dirs is not None:
        return ProposedAxis(canonical_axis(dirs[0]), "curvature")
    return ProposedAxis(np.array([0.0, 0.0, 1.0]), "part z")


def edge_axis(wp: Workpiece, point_wp_m: np.ndarray) -> np.ndarray | None:
    """The direction of the feature edge nearest the click (faces meeting at more than
    `EDGE_ANGLE_DEG`), or None on a mesh without one."""
    mesh = wp.mesh
    sharp = mesh.face_adjacency_angles > math.radians(EDGE_ANGLE_DEG)
    if not sharp.any():
        return None
    edges = mesh.vertices[mesh.face_adjacency_edges[sharp]]  # (E, 2, 3)
    a, b = edges[:, 0], edges[:, 1]
    ab = b - a
    p = np.asarray(point_wp_m, float)
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    dist = np.linalg.norm(a + t[:, None] * ab - p, axis=1)
    return canonical_axis(ab[int(np.argmin(dist))])
