"""The built-in workpieces: parametric parts with an exact ground-truth seam.

Every part is built in its own workpiece frame: origin at the centre of the face it stands on (the
one that sits on a fixture or in a gripper), +z pointing away from it, metres throughout. Sizes
suit industrial arms with ~1.4 m reach and a 5 mm ball stylus.

Seams are sampled from the *analytic* shape (not from the tessellated mesh) at ≤ 0.5 mm spacing, so
they are ground truth; the mesh approximates that shape within its chordal error, which is folded
into `collision_error_max_m` together with the measured distance to the collision pieces. The
registry that names these and the seeded families is `scenes.workpieces`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import trimesh

from scenes.collision import convex_piece
from scenes.generator_kit import (
    SEAM_SPACING_M,
    cached,
    circle_xy,
    exact_workpiece,
    freeze,
    params_checked,
    prism,
    require_positive,
)
from scenes.workpiece import Seam, Workpiece, WorkpieceError, seam_from_samples

# Ranges of the generators' parameters beyond `MAX_LENGTH_M` (no request can ask for a gigabyte
# mesh).
MIN_SEGMENTS, MAX_SEGMENTS = 16, 1024
MAX_SECTORS = 256
MIN_CHORD_ERROR_M = 1e-6


def _chord_error_m(radius_m: float, segments: int) -> float:
    """Sagitta: how far a circle bulges beyond its inscribed regular `segments`-gon."""
    return radius_m * (1.0 - math.cos(math.pi / segments))


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z-component of the cross products of (N,2) vectors (numpy 2 deprecates 2-D np.cross)."""
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def _left(u: np.ndarray) -> np.ndarray:
    """(N,2) directions turned +90°: for a CCW contour, towards the interior."""
    return np.column_stack([-u[:, 1], u[:, 0]])


def _horizontal_circle_seam(radius_m: float, z_m: float) -> Seam:
    """CCW circle about +z at height z, normals radially outward."""
    n = math.ceil(2.0 * math.pi * radius_m / SEAM_SPACING_M)
    theta = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    c, s = np.cos(theta), np.sin(theta)
    zeros = np.zeros(n)
    return seam_from_samples(
        np.column_stack([radius_m * c, radius_m * s, np.full(n, z_m)]),
        np.column_stack([-s, c, zeros]),
        np.column_stack([c, s, zeros]),
        closed=True,
    )


def _require_segments(segments: int) -> None:
    # Fewer than 16 sides would be a polygon, not a circle, as far as the stylus is concerned; more
    # than 1024 buys nothing a 5 mm ball can feel (2 µm chord at r = 0.5 m) and costs time and
    # memory (4096 took 19 s for a disc, 20000 4.4 GB).
    if not isinstance(segments, int) or not MIN_SEGMENTS <= segments <= MAX_SEGMENTS:
        raise WorkpieceError(
            f"segments must be an integer in {MIN_SEGMENTS}…{MAX_SEGMENTS}, got {segments!r}"
        )


@cached
def disc(radius_m: float = 0.10, thickness_m: float = 0.03, segments: int = 256) -> Workpiece:
    """A cylinder standing on its base (z from 0 to thickness); seam: the rim at mid-height.

    Convex, so the single collision piece is the mesh itself. 256 segments keep the chordal error
    at 7.5 µm for r = 0.1 m, far below what the 5 mm stylus can feel.
    """
    require_positive(radius_m=radius_m, thickness_m=thickness_m)
    _require_segments(segments)
    params_checked()
    mesh = prism(circle_xy(radius_m, segments), 0.0, thickness_m)
    return exact_workpiece(
        "disc",
        mesh,
        (mesh,),
        _horizontal_circle_seam(radius_m, 0.5 * thickness_m),
        _chord_error_m(radius_m, segments),
        f"disc r={radius_m * 1e3:.0f} mm, {thickness_m * 1e3:.0f} mm thick; seam: rim",
        {"radius_m": radius_m, "thickness_m": thickness_m, "segments": segments},
    )


# An irregular convex pentagon ~0.25 m across with five different corner radii, so curvature along
# the rim steps between 0 (edges) and 1/30 … 1/60 mm⁻¹ (arcs).
_PENTAGON_M = ((0.125, -0.02), (0.05, 0.11), (-0.09, 0.085), (-0.12, -0.05), (0.01, -0.115))
_PENTAGON_RADII_M = (0.03, 0.045, 0.06, 0.035, 0.05)


@cached
def rounded_polygon(
    vertices_m: Sequence[tuple[float, float]] = _PENTAGON_M,
    corner_radii_m: float | Sequence[float] = _PENTAGON_RADII_M,
    thickness_m: float = 0.03,
    max_chord_error_m: float = 5e-6,
) -> Workpiece:
    """A convex polygon with filleted corners, extruded; seam: the rim at mid-height.

    `vertices_m` are the sharp corners (either orientation), each rounded by an arc of its
    `corner_radii_m` tangent to both edges. The result is recentred on its area centroid, so the
    vertices give the shape, not its placement. Convex → one exact collision piece.
    """
    require_positive(thickness_m=thickness_m, max_chord_error_m=max_chord_error_m)
    if max_chord_error_m < MIN_CHORD_ERROR_M:  # finer would tessellate into millions of faces
        raise WorkpieceError(
            f"max_chord_error_m must be at least {MIN_CHORD_ERROR_M:g} m, got {max_chord_error_m!r}"
        )
    corners = np.asarray(vertices_m, dtype=np.float64)
    if corners.ndim != 2 or corners.shape[1] != 2 or len(corners) < 3:
        raise WorkpieceError(f"vertices_m must be ≥ 3 (x, y) pairs, got shape {corners.shape}")
    k = len(corners)
    radii = np.asarray(corner_radii_m, dtype=np.float64)
    if radii.shape not in ((), (k,)) or not np.all(radii > 0.0):
        raise WorkpieceError(f"corner_radii_m must be one or {k} radii > 0, got {corner_radii_m}")
    radii = np.broadcast_to(radii, (k,)).copy()
    if _cross2(corners, np.roll(corners, -1, axis=0)).sum() < 0.0:  # clockwise: flip to CCW
        corners, radii = corners[::-1].copy(), radii[::-1].copy()
    edges = np.roll(corners, -1, axis=0) - corners
    edge_len = np.linalg.norm(edges, axis=1)
    if not np.all(edge_len > 1e-6):
        raise WorkpieceError("vertices_m has repeated (or < 1 µm apart) consecutive vertices")
    u_out = edges / edge_len[:, None]  # direction of the edge leaving each corner
    u_in = np.roll(u_out, 1, axis=0)  # direction of the edge arriving at it
    turn = np.arctan2(_cross2(u_in, u_out), np.einsum("ij,ij->i", u_in, u_out))
    # Every corner turning left and one full turn in all: convex and not self-intersecting.
    if not (np.all(turn > 1e-9) and abs(turn.sum() - 2.0 * np.pi) < 1e-6):
        raise WorkpieceError("vertices_m must form a strictly convex simple polygon")
    tangent_len = radii * np.tan(0.5 * turn)  # corner → arc start/end, along each edge
    room = edge_len - tangent_len - np.roll(tangent_len, -1)
    if np.any(room < -1e-12):
        bad = int(np.argmin(room))
        raise WorkpieceError(
            f"corner radii too large: the fillets at corners {bad} and {(bad + 1) % k} overlap "
            f"on their shared edge ({edge_len[bad] * 1e3:.1f} mm long)"
        )
    params_checked()
    arc_start = corners - u_in * tangent_len[:, None]
    arc_end = corners + u_out * tangent_len[:, None]
    centres = arc_start + _left(u_in) * radii[:, None]
    start_angle = np.arctan2(*(arc_start - centres).T[::-1])

    # Rim as a closed sequence of parts, starting with corner 0's arc: arc i, then edge i → i+1.
    parts: list[tuple[str, int, float]] = []
    for i in range(k):
        parts.append(("arc", i, radii[i] * turn[i]))
        parts.append(("line", i, max(0.0, room[i])))
    lengths = np.array([p[2] for p in parts])
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    total = float(lengths.sum())
    n = math.ceil(total / SEAM_SPACING_M)
    s = np.arange(n) * (total / n)
    which = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(parts) - 1)
    xy = np.empty((n, 2))
    tangent = np.empty((n, 2))
    for idx, (kind, i, _) in enumerate(parts):
        sel = which == idx
        local = s[sel] - starts[idx]
        if kind == "arc":
            phi = start_angle[i] + local / radii[i]
            radial = np.column_stack([np.cos(phi), np.sin(phi)])
            xy[sel] = centres[i] + radii[i] * radial
            tangent[sel] = _left(radial)
        else:
            xy[sel] = arc_end[i] + u_out[i] * local[:, None]
            tangent[sel] = u_out[i]

    # Tessellated rim for the mesh: arcs split finely enough for `max_chord_error_m`.
    contour: list[np.ndarray] = []
    chord = 0.0
    for i in range(k):
        dphi_max = 2.0 * math.acos(1.0 - min(1.0, max_chord_error_m / radii[i]))
        steps = max(1, math.ceil(turn[i] / dphi_max))
        phi = start_angle[i] + np.linspace(0.0, turn[i], steps + 1)
        contour.append(centres[i] + radii[i] * np.column_stack([np.cos(phi), np.sin(phi)]))
        chord = max(chord, radii[i] * (1.0 - math.cos(0.5 * turn[i] / steps)))  # sagitta
    rim = np.vstack(contour)
    keep = np.linalg.norm(rim - np.roll(rim, 1, axis=0), axis=1) > 1e-9  # zero-length edges
    rim = rim[keep]

    # Recentre on the area centroid (shoelace) of the tessellated rim: the base's centre.
    x, y = rim.T
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    w = x * y1 - x1 * y
    area = 0.5 * w.sum()
    centroid = np.array([((x + x1) * w).sum(), ((y + y1) * w).sum()]) / (6.0 * area)
    rim -= centroid
    xy -= centroid

    z = 0.5 * thickness_m
    mesh = prism(rim, 0.0, thickness_m)
    seam = seam_from_samples(
        np.column_stack([xy, np.full(n, z)]),
        np.column_stack([tangent, np.zeros(n)]),
        np.column_stack([tangent[:, 1], -tangent[:, 0], np.zeros(n)]),  # right of CCW = outward
        closed=True,
    )
    return exact_workpiece(
        "rounded_polygon",
        mesh,
        (mesh,),
        seam,
        chord,
        f"rounded {k}-gon, corner radii {', '.join(f'{r * 1e3:.0f}' for r in radii)} mm, "
        f"{thickness_m * 1e3:.0f} mm thick; seam: rim",
        {
            "vertices_m": freeze(vertices_m),
            "corner_radii_m": freeze(corner_radii_m),
            "thickness_m": thickness_m,
            "max_chord_error_m": max_chord_error_m,
        },
    )


@cached
def ring_3d(
    cylinder_radius_m: float = 0.05,
    length_m: float = 0.20,
    collar_radius_m: float = 0.075,
    collar_thickness_m: float = 0.02,
    collar_z_m: float = 0.10,
    seam_below_collar_m: float = 0.006,
    segments: int = 256,
) -> Workpiece:
    """The thesis case: a cylinder (axis +z, standing on its end) with a collar part-way up.

    The seam circles the cylinder just under the collar, so the tool has to reach every side.
    It lies on the cylinder wall `seam_below_collar_m` under the collar's lower face: a 5 mm ball
    touching both wall and face touches the wall 5 mm under it; the 1 mm extra keeps the ball
    clear of the face when it tracks the wall. Collision: cylinder + collar, both exact.
    """
    require_positive(
        cylinder_radius_m=cylinder_radius_m,
        length_m=length_m,
        collar_radius_m=collar_radius_m,
        collar_thickness_m=collar_thickness_m,
        collar_z_m=collar_z_m,
        seam_below_collar_m=seam_below_collar_m,
    )
    if collar_radius_m <= cylinder_radius_m:
        raise WorkpieceError("collar_radius_m must exceed cylinder_radius_m")
    if collar_z_m + collar_thickness_m > length_m:
        raise WorkpieceError("the collar must end at or below the cylinder's top (length_m)")
    if seam_below_collar_m >= collar_z_m:
        raise WorkpieceError("seam_below_collar_m must be less than collar_z_m")
    _require_segments(segments)
    params_checked()
    cylinder = prism(circle_xy(cylinder_radius_m, segments), 0.0, length_m)
    collar = prism(
        circle_xy(collar_radius_m, segments), collar_z_m, collar_z_m + collar_thickness_m
    )
    mesh = trimesh.boolean.union([cylinder, collar], engine="manifold")
    return exact_workpiece(
        "ring_3d",
        mesh,
        (cylinder, collar),
        _horizontal_circle_seam(cylinder_radius_m, collar_z_m - seam_below_collar_m),
        _chord_error_m(collar_radius_m, segments),
        f"cylinder r={cylinder_radius_m * 1e3:.0f} mm × {length_m * 1e3:.0f} mm with a "
        f"r={collar_radius_m * 1e3:.0f} mm collar; seam: all round, just under the collar",
        {
            "cylinder_radius_m": cylinder_radius_m,
            "length_m": length_m,
            "collar_radius_m": collar_radius_m,
            "collar_thickness_m": collar_thickness_m,
            "collar_z_m": collar_z_m,
            "seam_below_collar_m": seam_below_collar_m,
            "segments": segments,
        },
    )


def _ruled_solid(
    radius_m: float,
    z_lo,
    z_hi,
    segments: int,
    sectors: int,
) -> tuple[trimesh.Trimesh, list[trimesh.Trimesh]]:
    """A solid over the disc r ≤ radius between two surfaces z_lo(f, θ) < z_hi(f, θ), f = r/R,
    both straight along every ray: its watertight mesh and one convex hull per angular sector.

    Both caps carry rings (radial step R/8) instead of one fan from the centre: the surface is
    the same (straight along rays, so ring points lie on the fan's triangles), but 90 mm-long
    slivers make proximity queries slow.
    """
    m, rings = segments, 8
    theta = np.linspace(0.0, 2.0 * np.pi, m, endpoint=False)
    unit = np.column_stack([np.cos(theta), np.sin(theta)])
    frac = np.arange(1, rings + 1) / rings
    layers = [np.array([[0.0, 0.0, float(z_lo(0.0, 0.0))]])]
    layers += [np.column_stack([f * radius_m * unit, z_lo(f, theta)]) for f in frac]
    layers += [np.array([[0.0, 0.0, float(z_hi(0.0, 0.0))]])]
    layers += [np.column_stack([f * radius_m * unit, z_hi(f, theta)]) for f in frac]
    vertices = np.vstack(layers)
    top0 = 1 + rings * m  # index of the upper apex

    def ring_idx(cap0: int, q: int) -> np.ndarray:  # ring q = 1 … rings of the cap at cap0
        return cap0 + 1 + (q - 1) * m + np.arange(m)

    def cap_faces(cap0: int) -> np.ndarray:  # wound for +z; the lower cap flips them
        first = ring_idx(cap0, 1)
        faces = [np.column_stack([np.full(m, cap0), first, np.roll(first, -1)])]
        for q in range(1, rings):
            a, b = ring_idx(cap0, q), ring_idx(cap0, q + 1)
            a1, b1 = np.roll(a, -1), np.roll(b, -1)
            faces += [np.column_stack([a, b, b1]), np.column_stack([a, b1, a1])]
        return np.vstack(faces)

    rim_lo, rim_hi = ring_idx(0, rings), ring_idx(top0, rings)
    rl1, rh1 = np.roll(rim_lo, -1), np.roll(rim_hi, -1)
    faces = np.vstack(
        [
            cap_faces(0)[:, ::-1],
            cap_faces(top0),
            np.column_stack([rim_lo, rl1, rh1]),
            np.column_stack([rim_lo, rh1, rim_hi]),
        ]
    )
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    per = m // sectors
    pieces = []
    for k in range(sectors):
        idx = np.arange(k * per, k * per + per + 1) % m
        corners = np.vstack([vertices[rim_lo[idx]], vertices[rim_hi[idx]], vertices[[0, top0]]])
        piece = convex_piece(corners)
        assert piece is not None  # a sector of a solid always has volume
        pieces.append(piece)
    return mesh, pieces


@cached
def saddle(
    radius_m: float = 0.09,
    height_m: float = 0.05,
    amplitude_m: float = 0.015,
    collar_radius_m: float = 0.11,
    collar_thickness_m: float = 0.012,
    seam_below_collar_m: float = 0.006,
    segments: int = 512,
    sectors: int = 64,
) -> Workpiece:
    """A disc-like body under a saddle-shaped collar that rises and falls twice per turn: the
    non-planar 3-D contour, all the way round.

    The body's top (= the collar's underside) is z = h0 + A·(r/R)·cos 2θ: at the wall h0 + A·cos 2θ,
    and being straight along every ray (linear in r) each angular sector is convex up to the small
    sag across it (≈ A·Δθ²/2 = 0.07 mm for 64 sectors); a quadratic saddle would bow radially
    instead. The collar (radius R_c > R, thickness t) follows the same surface. Seam: on the body's
    vertical wall `seam_below_collar_m` under the collar — the inner corner a ball can lean into
    (wall and collar both push back, so tracking it is stable; a convex rim is not: a ball pressed
    onto an edge slides off it). Normals radial, tangents the true 3-D tangent. Collision:
    `sectors` convex hulls for the body and for the collar; the error is measured.
    """
    require_positive(
        radius_m=radius_m,
        height_m=height_m,
        amplitude_m=amplitude_m,
        collar_radius_m=collar_radius_m,
        collar_thickness_m=collar_thickness_m,
        seam_below_collar_m=seam_below_collar_m,
    )
    if height_m - amplitude_m - seam_below_collar_m <= 0.0:
        raise WorkpieceError("height_m must exceed amplitude_m + seam_below_collar_m")
    if collar_radius_m <= radius_m:
        raise WorkpieceError("collar_radius_m must exceed radius_m")
    _require_segments(segments)
    if not isinstance(sectors, int) or sectors < 3 or segments % sectors:
        raise WorkpieceError(f"sectors must be an integer ≥ 3 dividing segments, got {sectors}")
    if segments < 4 * sectors:
        raise WorkpieceError("segments must be at least 4 × sectors (each sector spans ≥ 4)")
    if sectors > MAX_SECTORS:
        raise WorkpieceError(f"sectors must be at most {MAX_SECTORS}, got {sectors}")
    params_checked()

    def z_top(r_over_radius, theta):  # the body's top, extended outwards under the collar
        return height_m + amplitude_m * r_over_radius * np.cos(2.0 * theta)

    scale = collar_radius_m / radius_m
    # the body reaches half-way into the collar: coincident faces would leave a boolean union
    # with slivers; this way the wall meets the collar's underside across it
    body, body_pieces = _ruled_solid(
        radius_m, lambda f, th: np.zeros_like(np.asarray(f * th, dtype=float)),
        lambda f, th: z_top(f, th) + 0.5 * collar_thickness_m, segments, sectors,
    )  # fmt: skip
    collar, collar_pieces = _ruled_solid(
        collar_radius_m,
        lambda f, th: z_top(f * scale, th),
        lambda f, th: z_top(f * scale, th) + collar_thickness_m,
        segments,
        sectors,
    )
    mesh = trimesh.boolean.union([body, collar], engine="manifold")

    # Seam: uniform in θ at a step that keeps the 3-D spacing ≤ SEAM_SPACING_M everywhere.
    speed_max = math.hypot(radius_m, 2.0 * amplitude_m)  # max |dc/dθ|
    n = math.ceil(2.0 * math.pi * speed_max / SEAM_SPACING_M)
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    seam = seam_from_samples(
        np.column_stack([radius_m * c, radius_m * s, z_top(1.0, t) - seam_below_collar_m]),
        np.column_stack([-radius_m * s, radius_m * c, -2.0 * amplitude_m * np.sin(2.0 * t)]),
        np.column_stack([c, s, np.zeros(n)]),
        closed=True,
    )
    dtheta = 2.0 * math.pi / segments
    chord = _chord_error_m(collar_radius_m, segments) + 0.5 * amplitude_m * scale * dtheta**2
    return exact_workpiece(
        "saddle",
        mesh,
        tuple(body_pieces + collar_pieces),
        seam,
        chord,
        f"saddle r={radius_m * 1e3:.0f} mm under a r={collar_radius_m * 1e3:.0f} mm collar at "
        f"{height_m * 1e3:.0f} ± {amplitude_m * 1e3:.0f} mm; seam: all round the wall, just under "
        f"the collar; {2 * sectors} sector hulls",
        {
            "radius_m": radius_m,
            "height_m": height_m,
            "amplitude_m": amplitude_m,
            "collar_radius_m": collar_radius_m,
            "collar_thickness_m": collar_thickness_m,
            "seam_below_collar_m": seam_below_collar_m,
            "segments": segments,
            "sectors": sectors,
        },
    )


def _burr_strip(
    x_m: np.ndarray, height_m: np.ndarray, y_edge_m: float, z_m: float, thickness_m: float
) -> trimesh.Trimesh:
    """A closed strip along x standing `height_m` proud of the face y = y_edge, centred on z.

    It starts 0.2 mm inside the plate so that it has volume (and renders without z-fighting)
    where the burr height is zero.
    """
    n = len(x_m)
    y0 = np.full(n, y_edge_m - 0.2e-3)
    y1 = y_edge_m + height_m
    z0, z1 = np.full(n, z_m - 0.5 * thickness_m), np.full(n, z_m + 0.5 * thickness_m)
    # 4 vertices per station, going round the cross-section: inner-low, outer-low, outer-high,
    # inner-high.
    section = np.stack(
        [
            np.column_stack([x_m, y0, z0]),
            np.column_stack([x_m, y1, z0]),
            np.column_stack([x_m, y1, z1]),
            np.column_stack([x_m, y0, z1]),
        ],
        axis=1,
    ).reshape(-1, 3)
    faces = []
    for a in range(4):
        b = (a + 1) % 4
        st = np.arange(n - 1) * 4
        faces.append(np.column_stack([st + a, st + 4 + a, st + 4 + b]))
        faces.append(np.column_stack([st + a, st + 4 + b, st + b]))
    last = 4 * (n - 1)
    faces.append(
        np.array([[0, 1, 2], [0, 2, 3], [last, last + 2, last + 1], [last, last + 3, last + 2]])
    )
    strip = trimesh.Trimesh(section, np.vstack(faces), process=False)
    if strip.volume < 0.0:
        strip.invert()
    return strip


@cached
def deburr_edge(
    length_m: float = 0.30,
    width_m: float = 0.12,
    thickness_m: float = 0.02,
    burr_height_max_m: float = 0.002,
    end_margin_m: float = 0.01,
    burr_thickness_m: float = 0.002,
    burr_height_min_m: float = 0.0,
) -> Workpiece:
    """A plate whose straight working edge (+y side, along +x) carries a burr 0 → max → 0.

    Burr height along the seam: h_min + (h_max − h_min)·sin²(πu), u ∈ [0, 1], which is smooth and
    starts and ends at h_min (default 0) with zero slope; h_min = h_max gives a constant burr and
    both 0 none at all (process-model checks). Choice: `mesh` and the single collision piece are the nominal (deburred)
    plate, and the burr is a separate `visual_pieces` strip. MuJoCo geometry cannot be removed while
    the simulation runs, so the process model (`server/cell/cutting.py`) keeps the burr as a
    height map from `seam.burr_height_m` and makes it material in contact with a box it moves
    under the cutter at the uncut burr's support, cutting the map as fast as the thrust allows. The seam
    is the nominal edge at mid-thickness (the target), stopping `end_margin_m` short of the ends so
    the stylus never rides off a corner; not closed.
    """
    require_positive(
        length_m=length_m,
        width_m=width_m,
        thickness_m=thickness_m,
        end_margin_m=end_margin_m,
        burr_thickness_m=burr_thickness_m,
    )
    if not (0.0 <= burr_height_min_m <= burr_height_max_m <= 0.5 * width_m):
        raise WorkpieceError(
            "burr heights must satisfy 0 ≤ burr_height_min_m ≤ burr_height_max_m ≤ width_m / 2, "
            f"got {burr_height_min_m!r}, {burr_height_max_m!r}"
        )
    if 2.0 * end_margin_m >= length_m:
        raise WorkpieceError("end_margin_m must be less than half of length_m")
    if burr_thickness_m >= thickness_m:
        raise WorkpieceError("burr_thickness_m must be less than thickness_m")
    params_checked()
    plate = trimesh.creation.box(extents=(length_m, width_m, thickness_m))
    plate.apply_translation((0.0, 0.0, 0.5 * thickness_m))

    seam_len = length_m - 2.0 * end_margin_m
    n = 2 * math.ceil(0.5 * seam_len / SEAM_SPACING_M) + 1  # odd: the peak is sampled exactly
    u = np.linspace(0.0, 1.0, n)
    burr = burr_height_min_m + (burr_height_max_m - burr_height_min_m) * np.sin(np.pi * u) ** 2
    x = -0.5 * seam_len + seam_len * u
    y_edge, z_mid = 0.5 * width_m, 0.5 * thickness_m
    seam = seam_from_samples(
        np.column_stack([x, np.full(n, y_edge), np.full(n, z_mid)]),
        np.tile([1.0, 0.0, 0.0], (n, 1)),
        np.tile([0.0, 1.0, 0.0], (n, 1)),
        closed=False,
        burr_height_m=burr,
    )
    strip = _burr_strip(x, burr, y_edge, z_mid, burr_thickness_m)
    return exact_workpiece(
        "deburr_edge",
        plate,
        (plate,),
        seam,
        0.0,
        f"plate {length_m * 1e3:.0f} × {width_m * 1e3:.0f} × {thickness_m * 1e3:.0f} mm with a "
        f"burr up to {burr_height_max_m * 1e3:.1f} mm on its +y edge (the burr: a plant-side material model, cutting.py)",
        {
            "length_m": length_m,
            "width_m": width_m,
            "thickness_m": thickness_m,
            "burr_height_max_m": burr_height_max_m,
            "end_margin_m": end_margin_m,
            "burr_thickness_m": burr_thickness_m,
            "burr_height_min_m": burr_height_min_m,
        },
        visual_pieces=(strip,),
    )


GENERATORS: dict[str, Callable[..., Workpiece]] = {
    "disc": disc,
    "rounded_polygon": rounded_polygon,
    "ring_3d": ring_3d,
    "saddle": saddle,
    "deburr_edge": deburr_edge,
}
