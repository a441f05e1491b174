"""Extruded outlines: exact convex collision pieces for a prism over a 2-D polygon, holes allowed.

MuJoCo collides every mesh geom as its convex hull. A part that is a 2-D outline extruded along
one axis (walls, plates, profiles, brackets) splits *exactly* into convex prisms: partition the
outline into convex polygons and extrude each. The union of the prisms is the part itself, so the
collision surface is the true surface (error 0 up to float rounding) — no decomposition heuristic,
no notches between hulls.

The partition is Hertel–Mehlhorn: an ear-clipping triangulation, then every diagonal whose
removal keeps both neighbours' union convex is removed. It is at most four times the minimum
number of pieces, which here is bounded below by half the number of reflex vertices anyway.

Holes (rings, frames, plates with cut-outs) are bridged first: each hole, rightmost first, is
joined to the outline (or to a hole already joined) by a cut from its rightmost vertex to a
vertex it sees (Eberly's ray-and-reflex-vertex rule), which leaves one weakly simple polygon whose
cut vertices appear twice. Ear clipping treats a copy of a triangle's own corner as no obstacle;
mapped back to the original vertices the two sides of a cut are an ordinary diagonal, so
Hertel–Mehlhorn removes cuts like any other diagonal. The partition is checked before use: every
piece convex and the pieces' areas summing to the outline's less its holes'.

`find_extrusion` recognises an extrusion in an imported mesh: every face is either a cap (normal
along the axis, at one of two levels) or a side (normal perpendicular to it), and the top cap's
boundary is one outer loop and any number of hole loops inside it, none touching another.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import trimesh

from scenes.collision import convex_piece  # shared robust hull (scipy qhull)
from scenes.errors import DuetError

# A vertex that deviates from the line through its neighbours by less than this counts as
# straight for convexity: the hull of a piece with such a vertex bulges at most this far beyond
# the outline, far below the 0.01 mm the exact decomposition promises.
STRAIGHT_TOL_M = 1e-7


class OutlineError(DuetError, ValueError):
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
    """Ear clipping of a CCW polygon (N, 2) → N − 2 CCW triangles (vertex indices).

    The polygon is simple, or weakly simple as `bridge_holes` makes it: a point may appear more
    than once (the two ends of a cut), and a copy of a candidate ear's own corner does not count
    as a vertex inside the ear (it is that corner)."""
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
        corner = (
            ((px == x[i]) & (py == y[i]))
            | ((px == x[j]) & (py == y[j]))
            | ((px == x[k]) & (py == y[k]))
        )
        px, py = px[~corner], py[~corner]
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


def _ccw_angle(u: np.ndarray, v: np.ndarray) -> float:
    """Angle [rad] in [0, 2π) turning counter-clockwise from direction u to direction v."""
    a = math.atan2(u[0] * v[1] - u[1] * v[0], u[0] * v[0] + u[1] * v[1])
    return a if a >= 0.0 else a + 2.0 * math.pi


def bridge_holes(xy: np.ndarray, holes: list[np.ndarray]) -> list[int]:
    """One weakly simple CCW polygon, as indices into `np.vstack([xy, *holes])`, that is the
    CCW outline `xy` less its holes (each strictly inside it, none touching another; any
    orientation), every hole joined by a cut to a vertex it sees.

    Holes go rightmost first (largest x). From a hole's rightmost vertex M a ray along +x hits the
    polygon built so far at I on edge (A, B); the cut goes to the endpoint P of larger x, unless a
    reflex vertex lies in the triangle (M, I, P): then to the one of those at the least angle from
    the ray (the nearest among equals), which M sees. A vertex already on a cut has two copies;
    the cut leaves from the copy whose interior wedge holds the direction to M."""
    pts = np.vstack([xy, *holes]) if holes else np.asarray(xy, dtype=np.float64)
    poly = list(range(len(xy)))
    loops, start = [], len(xy)
    for h in holes:
        ids = list(range(start, start + len(h)))
        start += len(h)
        if signed_area(h) > 0.0:
            ids.reverse()  # holes run clockwise
        loops.append(ids)
    loops.sort(key=lambda ids: -float(pts[ids, 0].max()))
    for hole in loops:
        hx = pts[hole]
        m_at = int(np.lexsort((hx[:, 1], -hx[:, 0]))[0])  # largest x, then smallest y
        M = hx[m_at]
        P = pts[poly]
        Q = np.roll(P, -1, axis=0)
        # nearest crossing of the ray y = My, x > Mx with the polygon's edges
        best_x, best_e = math.inf, -1
        for e in range(len(poly)):
            (ax, ay), (bx, by) = P[e], Q[e]
            if (ay - M[1]) * (by - M[1]) > 0.0:
                continue
            if ay == by:  # an edge along the ray: its nearer end
                xi = min(v for v in (ax, bx) if v > M[0]) if max(ax, bx) > M[0] else math.inf
            elif by == M[1]:  # through an end: exactly that end's x (no rounding)
                xi = bx
            elif ay == M[1]:
                xi = ax
            else:
                xi = ax + (M[1] - ay) * (bx - ax) / (by - ay)
            if M[0] < xi < best_x:
                best_x, best_e = xi, e
        if best_e < 0:
            raise OutlineError("a hole is not inside the outline")
        A, B = P[best_e], Q[best_e]
        I = np.array([best_x, M[1]])
        if A[1] == M[1] and A[0] == best_x:
            target = A
        elif B[1] == M[1] and B[0] == best_x:
            target = B
        else:
            target = A if A[0] > B[0] else B
            # reflex vertices in or on the triangle (M, I, target) hide it from M
            prv, nxt = np.roll(P, 1, axis=0), Q
            turn = (P[:, 0] - prv[:, 0]) * (nxt[:, 1] - prv[:, 1]) - (P[:, 1] - prv[:, 1]) * (
                nxt[:, 0] - prv[:, 0]
            )
            tri = np.array([M, I, target])
            if signed_area(tri) < 0.0:
                tri = tri[::-1]
            s = [
                (tri[(c + 1) % 3, 0] - tri[c, 0]) * (P[:, 1] - tri[c, 1])
                - (tri[(c + 1) % 3, 1] - tri[c, 1]) * (P[:, 0] - tri[c, 0])
                for c in range(3)
            ]
            inside = (s[0] >= 0.0) & (s[1] >= 0.0) & (s[2] >= 0.0) & (turn < 0.0)
            inside &= ~np.all(P == target, axis=1)
            if inside.any():
                cand = P[inside]
                d = cand - M
                angle = np.arctan2(np.abs(d[:, 1]), d[:, 0])
                order = np.lexsort((np.hypot(d[:, 0], d[:, 1]), angle))
                target = cand[order[0]]
        copies = [k for k in range(len(poly)) if P[k, 0] == target[0] and P[k, 1] == target[1]]
        k = copies[0]
        if len(copies) > 1:  # the copy whose interior wedge holds the direction to M
            for c in copies:
                d_next, d_prev = Q[c] - P[c], P[c - 1] - P[c]
                if 0.0 < _ccw_angle(d_next, M - P[c]) < _ccw_angle(d_next, d_prev):
                    k = c
                    break
        hole_from_m = hole[m_at:] + hole[:m_at]
        poly = poly[: k + 1] + hole_from_m + [hole[m_at], poly[k]] + poly[k + 1 :]
    return poly


def triangulate_with_holes(xy: np.ndarray, holes: list[np.ndarray]) -> list[tuple[int, int, int]]:
    """CCW triangles, as indices into `np.vstack([xy, *holes])`, covering the CCW outline `xy`
    less its holes (see `bridge_holes`); triangles without area from a cut's copies are left out."""
    if not holes:
        return triangulate(xy)
    pts = np.vstack([xy, *holes])
    poly = bridge_holes(xy, holes)
    tris = []
    for a, b, c in triangulate(pts[poly]):
        t = (poly[a], poly[b], poly[c])
        if len(set(t)) == 3:
            tris.append(t)
    return tris


def convex_partition(xy: np.ndarray, holes: list[np.ndarray] | None = None) -> list[list[int]]:
    """Hertel–Mehlhorn: convex CCW polygons (index lists into `np.vstack([xy, *holes])`) whose
    union is the CCW outline `xy` less its holes; raises OutlineError if the result is not a
    partition (a piece not convex, or the areas not adding up)."""
    holes = [np.asarray(h, dtype=np.float64) for h in holes or ()]
    pts = np.vstack([xy, *holes]) if holes else np.asarray(xy, dtype=np.float64)
    polys: dict[int, list[int]] = {
        k: list(t) for k, t in enumerate(triangulate_with_holes(xy, holes))
    }
    owner: dict[tuple[int, int], int] = {}
    for k, p in polys.items():
        for a, b in zip(p, p[1:] + p[:1], strict=True):
            owner[(a, b)] = k
    # a diagonal is an edge two triangles share (an outline or hole edge has one triangle)
    diagonals = [(a, b) for (a, b) in owner if (b, a) in owner and a < b]

    def convex_at(poly: list[int], pos: int) -> bool:
        m = len(poly)
        a, b, c = pts[poly[pos - 1]], pts[poly[pos]], pts[poly[(pos + 1) % m]]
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
    parts = list(polys.values())
    _check_partition(pts, len(xy), holes, parts)
    return parts


def _check_partition(
    pts: np.ndarray, n_outer: int, holes: list[np.ndarray], parts: list[list[int]]
) -> None:
    """Raise OutlineError unless every part is convex and the parts' areas sum to the region's."""
    area = signed_area(pts[:n_outer]) - sum(abs(signed_area(h)) for h in holes)
    total = 0.0
    for p in parts:
        q = pts[p]
        total += signed_area(q)
        m = len(q)
        if any(_turn(q[i - 1], q[i], q[(i + 1) % m]) < -STRAIGHT_TOL_M for i in range(m)):
            raise OutlineError("the outline could not be partitioned (a piece is not convex)")
    if not area > 0.0 or abs(total - area) > 1e-9 * area + 1e-14:
        raise OutlineError(
            f"the outline could not be partitioned (pieces {total:.6g} m² of {area:.6g} m²): "
            "are the holes inside it and apart?"
        )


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


def clean_hole(xy: np.ndarray) -> np.ndarray:
    """A hole's loop cleaned like an outline (`clean_outline`), clockwise."""
    return clean_outline(xy)[::-1].copy()


def prism_pieces(
    xy: np.ndarray, z0_m: float, z1_m: float, holes: list[np.ndarray] | None = None
) -> tuple[trimesh.Trimesh, ...]:
    """Exact convex prisms whose union is the extrusion of the outline, less its holes (each
    strictly inside it, none touching another), between z0 and z1."""
    xy = clean_outline(xy)
    holes = [clean_hole(h) for h in holes or ()]
    pts = np.vstack([xy, *holes]) if holes else xy
    pieces = []
    for poly in convex_partition(xy, holes):
        p = pts[poly]
        both = np.vstack([np.column_stack([p, np.full(len(p), z0_m)]),
                          np.column_stack([p, np.full(len(p), z1_m)])])  # fmt: skip
        piece = convex_piece(both)
        if piece is not None:
            pieces.append(piece)
    return tuple(pieces)


def extruded_mesh(
    xy: np.ndarray, z0_m: float, z1_m: float, holes: list[np.ndarray] | None = None
) -> trimesh.Trimesh:
    """Watertight mesh of the outline, less its holes, extruded between z0 and z1 (caps by ear
    clipping)."""
    xy = clean_outline(xy)
    holes = [clean_hole(h) for h in holes or ()]
    loops = [xy, *holes]  # outline CCW, holes CW: each loop's sides face out of the material
    pts = np.vstack(loops)
    m = len(pts)
    vertices = np.vstack([np.column_stack([pts, np.full(m, z0_m)]),
                          np.column_stack([pts, np.full(m, z1_m)])])  # fmt: skip
    tris = np.array(triangulate_with_holes(xy, holes), dtype=np.int64)
    sides, start = [], 0
    for loop in loops:
        i = start + np.arange(len(loop))
        j = start + (np.arange(len(loop)) + 1) % len(loop)
        sides += [np.column_stack([i, j, m + j]), np.column_stack([i, m + j, m + i])]
        start += len(loop)
    faces = np.vstack([
        tris[:, ::-1],  # bottom cap faces −z
        tris + m,  # top cap faces +z
        *sides,
    ])  # fmt: skip
    return trimesh.Trimesh(vertices, faces, process=False)


class Extrusion(NamedTuple):
    """An extrusion found in a mesh: `R_mesh_ext` has the extrusion axis as its third column."""

    R_mesh_ext: np.ndarray  # (3, 3) extrusion frame axes in mesh coordinates
    outline_xy_m: np.ndarray  # (N, 2) CCW outline in the extrusion frame's x, y
    z0_m: float
    z1_m: float
    holes_xy_m: tuple[np.ndarray, ...] = ()  # (Nh, 2) CW loops of the holes, same frame


def find_extrusion(
    mesh: trimesh.Trimesh, *, tol_m: float = 1e-5, axes: tuple[int, ...] = (0, 1, 2)
) -> Extrusion | None:
    """The mesh as an extrusion along x, y or z of its own coordinates (the first of `axes` it
    is one along), or None.

    Every face must be a cap (normal ±axis, all its vertices within tol of the lowest or the
    highest level) or a side (normal ⟂ axis); the top cap's boundary must be one outer loop and
    any holes (loops wound the other way; no two sharing a vertex) whose extrusion has the mesh's
    volume. The outline and holes are taken from those loops, so they are exact."""
    normals = mesh.face_normals
    for axis in axes:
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
        loops = _boundary_loops(mesh.faces[top])
        if loops is None:
            continue
        # seen from +axis the cap's boundary runs CCW round the outline, CW round each hole
        xys = [(mesh.vertices[loop] @ R)[:, :2] for loop in loops]
        areas = [signed_area(xy) for xy in xys]
        outer = [k for k, s in enumerate(areas) if s > 0.0]
        if len(outer) != 1:
            continue  # several bodies side by side (or no outline)
        try:
            xy = clean_outline(xys[outer[0]])
            holes = tuple(clean_hole(xys[k]) for k in range(len(xys)) if k != outer[0])
        except OutlineError:
            continue
        area = signed_area(xy) - sum(abs(signed_area(q)) for q in holes)
        prism_volume = area * (z1 - z0)
        if abs(prism_volume - abs(mesh.volume)) > 1e-4 * abs(mesh.volume):
            continue  # the caps differ, or there are several bodies
        return Extrusion(R, xy, z0, z1, holes)
    return None


def _boundary_loops(faces: np.ndarray) -> list[np.ndarray] | None:
    """The closed loops of edges used by exactly one face, each in order (oriented as in the
    faces); None unless they are disjoint simple loops (no vertex starting two boundary edges)."""
    edges = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = edges[counts[inverse.ravel()] == 1]
    if len(boundary) < 3:
        return None
    nxt = dict(zip(boundary[:, 0].tolist(), boundary[:, 1].tolist(), strict=True))
    if len(nxt) != len(boundary):
        return None  # a vertex starts two boundary edges: loops touch
    loops, seen = [], set()
    for start in boundary[:, 0].tolist():
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        v = nxt[start]
        while v != start:
            if v in seen or v not in nxt:
                return None
            loop.append(v)
            seen.add(v)
            v = nxt[v]
        if len(loop) < 3:
            return None
        loops.append(np.array(loop))
    return loops
