"""Extruded outlines: exact convex collision pieces for a prism over any simple 2-D polygon.

MuJoCo collides every mesh geom as its convex hull. A part that is a 2-D outline extruded along
one axis (walls, plates, profiles, brackets) splits *exactly* into convex prisms: partition the
outline into convex polygons and extrude each. The union of the prisms is the part itself, so the
collision surface is the true surface (error 0 up to float rounding) — no decomposition heuristic,
no notches between hulls.

The partition is Hertel–Mehlhorn: an ear-clipping triangulation, then every diagonal whose
removal keeps both neighbours' union convex is removed. It is at most four times the minimum
number of pieces, which here is bounded below by half the number of reflex vertices anyway.

`find_extrusion` recognises an extrusion in an imported mesh: every face is either a cap (normal
along the axis, at one of two levels) or a side (normal perpendicular to it), and the top cap's
boundary is one simple loop (holes are not supported: they need a partition with holes).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import trimesh

# A vertex that deviates from the line through its neighbours by less than this counts as
# straight for convexity: the hull of a piece with such a vertex bulges at most this far beyond
# the outline, far below the 0.01 mm the exact decomposition promises.
STRAIGHT_TOL_M = 1e-7


class OutlineError(ValueError):
    """The outline is not a simple polygon with area."""


def signed_area(xy: np.ndarray) -> float:
    """Shoelace area [m²], positive for a counter-clockwise outline."""
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _turn(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Signed distance [m] of c to the left of the line a→b (times |ab|/|ab|: a length)."""
    ab = b - a
    n = math.hypot(ab[0], ab[1])
    return float((ab[0] * (c[1] - a[1]) - ab[1] * (c[0] - a[0])) / n) if n > 0 else 0.0


def triangulate(xy: np.ndarray) -> list[tuple[int, int, int]]:
    """Ear clipping of a simple CCW polygon (N, 2) → N − 2 CCW triangles (vertex indices)."""
    n = len(xy)
    prev = [(i - 1) % n for i in range(n)]
    nxt = [(i + 1) % n for i in range(n)]
    alive = np.ones(n, dtype=bool)
    x, y = xy[:, 0], xy[:, 1]

    def cross(i: int, j: int, k: int) -> float:
        return (x[j] - x[i]) * (y[k] - y[i]) - (y[j] - y[i]) * (x[k] - x[i])

    def is_ear(j: int) -> bool:
        i, k = prev[j], nxt[j]
        if cross(i, j, k) <= 0.0:  # reflex or degenerate: not an ear
            return False
        # no other live vertex inside or on the triangle (vectorised over all of them)
        idx = np.flatnonzero(alive)
        idx = idx[(idx != i) & (idx != j) & (idx != k)]
        px, py = x[idx], y[idx]
        d1 = (x[j] - x[i]) * (py - y[i]) - (y[j] - y[i]) * (px - x[i])
        d2 = (x[k] - x[j]) * (py - y[j]) - (y[k] - y[j]) * (px - x[j])
        d3 = (x[i] - x[k]) * (py - y[k]) - (y[i] - y[k]) * (px - x[k])
        inside = (d1 >= 0.0) & (d2 >= 0.0) & (d3 >= 0.0)
        return not bool(inside.any())

    tris: list[tuple[int, int, int]] = []

    def clip(j: int) -> int:
        """Cut the triangle at j off the polygon; returns j's previous neighbour."""
        i, k = prev[j], nxt[j]
        tris.append((i, j, k))
        alive[j] = False
        nxt[i], prev[k] = k, i
        return i

    remaining = n
    j = 0
    misses = 0
    while remaining > 3:
        if is_ear(j):
            j = clip(j)  # the neighbours' ear status changed: look there next
            remaining -= 1
            misses = 0
        else:
            misses += 1
            if misses > remaining:
                # only collinear vertices left to clip (new ones appear as ears go): their
                # triangle has no area, and removing the vertex leaves the same polygon
                flat = [v for v in np.flatnonzero(alive) if abs(cross(prev[v], v, nxt[v])) < 1e-18]
                if not flat:
                    raise OutlineError("the outline is not a simple polygon (no ear left to clip)")
                j = int(flat[0])
                clip(j)
                remaining -= 1
                misses = 0
                continue
            j = nxt[j]
    i = j
    tris.append((prev[i], i, nxt[i]))
    return tris


def convex_partition(xy: np.ndarray) -> list[list[int]]:
    """Hertel–Mehlhorn: convex CCW polygons (index lists into xy) whose union is the outline."""
    polys: dict[int, list[int]] = {k: list(t) for k, t in enumerate(triangulate(xy))}
    owner: dict[tuple[int, int], int] = {}
    for k, p in polys.items():
        for a, b in zip(p, p[1:] + p[:1], strict=True):
            owner[(a, b)] = k
    n = len(xy)
    diagonals = [
        (a, b) for (a, b) in owner if (b, a) in owner and a < b and (b - a) % n not in (1, n - 1)
    ]

    def convex_at(poly: list[int], pos: int) -> bool:
        m = len(poly)
        a, b, c = xy[poly[pos - 1]], xy[poly[pos]], xy[poly[(pos + 1) % m]]
        return _turn(a, b, c) >= -STRAIGHT_TOL_M

    for a, b in diagonals:
        kp, kq = owner.get((a, b)), owner.get((b, a))
        if kp is None or kq is None or kp == kq:
            continue
        P, Q = polys[kp], polys[kq]
        # P has edge a→b, Q has b→a. Merged: P from b round to a, then Q from a round to b.
        ip = P.index(b)
        p_path = P[ip:] + P[:ip]  # b … a
        iq = Q.index(a)
        q_path = Q[iq:] + Q[:iq]  # a … b
        merged = p_path + q_path[1:-1]
        ia, ib = merged.index(a), 0
        if not (convex_at(merged, ia) and convex_at(merged, ib)):
            continue
        del polys[kq]
        polys[kp] = merged
        del owner[(a, b)], owner[(b, a)]
        for u, v in zip(merged, merged[1:] + merged[:1], strict=True):
            owner[(u, v)] = kp
    return list(polys.values())


def clean_outline(xy: np.ndarray) -> np.ndarray:
    """CCW outline without repeated points or a closing duplicate; raises OutlineError."""
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 3 or not np.all(np.isfinite(xy)):
        raise OutlineError(f"an outline needs ≥ 3 finite (x, y) points, got shape {xy.shape}")
    keep = np.linalg.norm(xy - np.roll(xy, 1, axis=0), axis=1) > 1e-9
    xy = xy[keep]
    # straight-through vertices (a side split into several faces) add nothing but slivers
    a, b, c = np.roll(xy, 1, axis=0), xy, np.roll(xy, -1, axis=0)
    ab = b - a
    off = (ab[:, 0] * (c[:, 1] - a[:, 1]) - ab[:, 1] * (c[:, 0] - a[:, 0])) / np.maximum(
        np.linalg.norm(ab, axis=1), 1e-300
    )
    forward = np.einsum("ij,ij->i", ab, c - b) > 0.0
    xy = xy[~((np.abs(off) < 1e-9) & forward)]
    if len(xy) < 3:
        raise OutlineError("the outline has no area")
    area = signed_area(xy)
    if abs(area) < 1e-10:
        raise OutlineError("the outline has no area")
    return xy if area > 0 else xy[::-1].copy()


def prism_pieces(xy: np.ndarray, z0_m: float, z1_m: float) -> tuple[trimesh.Trimesh, ...]:
    """Exact convex prisms whose union is the extrusion of the outline between z0 and z1."""
    from scenes.workpieces import convex_piece  # shared robust hull (scipy qhull)

    xy = clean_outline(xy)
    pieces = []
    for poly in convex_partition(xy):
        p = xy[poly]
        pts = np.vstack([np.column_stack([p, np.full(len(p), z0_m)]),
                         np.column_stack([p, np.full(len(p), z1_m)])])  # fmt: skip
        piece = convex_piece(pts)
        if piece is not None:
            pieces.append(piece)
    return tuple(pieces)


def extruded_mesh(xy: np.ndarray, z0_m: float, z1_m: float) -> trimesh.Trimesh:
    """Watertight mesh of the outline extruded between z0 and z1 (caps by ear clipping)."""
    xy = clean_outline(xy)
    m = len(xy)
    vertices = np.vstack([np.column_stack([xy, np.full(m, z0_m)]),
                          np.column_stack([xy, np.full(m, z1_m)])])  # fmt: skip
    tris = np.array(triangulate(xy), dtype=np.int64)
    i = np.arange(m)
    j = (i + 1) % m
    faces = np.vstack([
        tris[:, ::-1],  # bottom cap faces −z
        tris + m,  # top cap faces +z
        np.column_stack([i, j, m + j]),
        np.column_stack([i, m + j, m + i]),
    ])  # fmt: skip
    return trimesh.Trimesh(vertices, faces, process=False)


class Extrusion(NamedTuple):
    """An extrusion found in a mesh: `R_mesh_ext` has the extrusion axis as its third column."""

    R_mesh_ext: np.ndarray  # (3, 3) extrusion frame axes in mesh coordinates
    outline_xy_m: np.ndarray  # (N, 2) CCW outline in the extrusion frame's x, y
    z0_m: float
    z1_m: float


def find_extrusion(mesh: trimesh.Trimesh, *, tol_m: float = 1e-5) -> Extrusion | None:
    """The mesh as an extrusion along x, y or z of its own coordinates, or None.

    Every face must be a cap (normal ±axis, all its vertices within tol of the lowest or the
    highest level) or a side (normal ⟂ axis); the top cap's boundary must be one loop whose
    extrusion has the mesh's volume. The outline is taken from that loop, so it is exact."""
    normals = mesh.face_normals
    for axis in range(3):
        a = normals[:, axis]
        cap = np.abs(np.abs(a) - 1.0) < 1e-6
        side = np.abs(a) < 1e-6
        if not np.all(cap | side) or not cap.any():
            continue
        h = mesh.vertices[:, axis]
        z0, z1 = float(h.min()), float(h.max())
        tri_h = h[mesh.faces]
        top = cap & (a > 0)
        bottom = cap & (a < 0)
        if not (
            np.all(np.abs(tri_h[top] - z1) < tol_m) and np.all(np.abs(tri_h[bottom] - z0) < tol_m)
        ):
            continue
        R = np.eye(3)[:, [(axis + 1) % 3, (axis + 2) % 3, axis]]
        loop = _boundary_loop(mesh.faces[top])
        if loop is None:
            continue
        xy = (mesh.vertices[loop] @ R)[:, :2]
        try:
            xy = clean_outline(xy)
        except OutlineError:
            continue
        prism_volume = abs(signed_area(xy)) * (z1 - z0)
        if abs(prism_volume - abs(mesh.volume)) > 1e-4 * abs(mesh.volume):
            continue  # the caps differ, or there are holes or several bodies
        return Extrusion(R, xy, z0, z1)
    return None


def _boundary_loop(faces: np.ndarray) -> np.ndarray | None:
    """The one closed loop of edges used by exactly one face, in order; None if not one loop."""
    edges = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = edges[counts[inverse.ravel()] == 1]  # oriented as in the faces: CCW seen from +axis
    if len(boundary) < 3:
        return None
    nxt = dict(zip(boundary[:, 0].tolist(), boundary[:, 1].tolist(), strict=True))
    if len(nxt) != len(boundary):
        return None  # a vertex starts two boundary edges: not one simple loop
    start = int(boundary[0, 0])
    loop = [start]
    v = nxt[start]
    while v != start:
        loop.append(v)
        if len(loop) > len(boundary):
            return None
        v = nxt.get(v, start)
    if len(loop) != len(boundary):
        return None  # more than one loop (holes, or several outlines)
    return np.array(loop)
