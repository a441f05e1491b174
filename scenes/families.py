"""Seeded families of parts nobody tuned for, with ground-truth seams (the generality suite).

Each family draws its shape from a seed (`numpy.random.default_rng(seed)`), so a seed names a
part for good. Every part is an extruded outline (or two), collided exactly through
`scenes.extrusion.prism_pieces`, and its seam is sampled from the analytic curve, not the mesh:

    star           r(θ) = R (1 + a cos(kθ + φ) + b cos(jθ + ψ)); a past 1/(k²+1) makes the
                   valleys concave
    ellipse        semi-axes A, B = A·aspect, turned by a random angle
    wall           a steep open wall: one face x = −g(y), g a sum of two sines; the seam is that
                   face at mid-height between the ends (open contour)
    profiled_ring  the thesis part with a non-circular cylinder (a star-like cross-section) under
                   a circular collar; held by the part arm, seam just under the collar
    holed_ring     an elliptical ring with a hole (exact prisms of a partition with a hole);
                   seam the outer face at mid-height; taught lying on its side, in the part arm

`min_radius_m(seam)` is the smallest radius of curvature along a seam (concave or convex): the
suite's figures are judged on shapes where it is at least 25 mm.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import trimesh

from scenes.extrusion import extruded_mesh, prism_pieces
from scenes.generator_kit import (
    SEAM_SPACING_M,
    cached,
    circle_xy,
    exact_workpiece,
    params_checked,
    prism,
    require_positive,
)
from scenes.generators import disc
from scenes.workpiece import Seam, Workpiece, WorkpieceError, seam_from_samples

# Outline tessellation: a chord of length c on radius ρ stands c²/(8ρ) off the arc; keep that
# below 5 µm (a 0.01 mm collision budget with margin) but never space vertices over 4 mm.
_SAGITTA_M = 5e-6
_MAX_SPACING_M = 4e-3
_DENSE = 20_000  # parameter samples for arc length and curvature

Curve = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]  # u → p, p', p''


def _curvature(d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Signed curvature [1/m] of a plane curve from its first and second derivatives."""
    num = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    return num / np.linalg.norm(d1, axis=1) ** 3


def _resample(
    curve: Curve,
    u0: float,
    u1: float,
    closed: bool,
    sagitta_m: float = _SAGITTA_M,
    max_spacing_m: float = _MAX_SPACING_M,
):
    """(seam params at SEAM_SPACING_M, outline params at the `sagitta_m`-bound spacing)."""
    u = np.linspace(u0, u1, _DENSE + 1)
    p, d1, d2 = curve(u)
    ds = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(ds)])
    n_seam = math.ceil(s[-1] / SEAM_SPACING_M)
    s_seam = np.linspace(0.0, s[-1], n_seam, endpoint=not closed)
    kappa = np.abs(_curvature(d1, d2))
    spacing = np.minimum(max_spacing_m, np.sqrt(8.0 * sagitta_m / np.maximum(kappa, 1e-9)))
    budget = np.concatenate([[0.0], np.cumsum(ds / spacing[1:])])  # vertices needed so far
    n_out = max(16, math.ceil(budget[-1]))
    b_out = np.linspace(0.0, budget[-1], n_out, endpoint=not closed)
    return np.interp(s_seam, s, u), np.interp(b_out, budget, u)


def _seam_from_curve(curve: Curve, u: np.ndarray, z_m: float, *, closed: bool) -> Seam:
    """Seam on a CCW outline at height z: tangent p'/|p'|, outward normal to its right."""
    p, d1, _ = curve(u)
    t = d1 / np.linalg.norm(d1, axis=1, keepdims=True)
    zeros = np.zeros(len(u))
    return seam_from_samples(
        np.column_stack([p, np.full(len(u), z_m)]),
        np.column_stack([t, zeros]),
        np.column_stack([t[:, 1], -t[:, 0], zeros]),
        closed=closed,
    )


def min_radius_m(seam: Seam) -> float:
    """Smallest radius of curvature along the seam [m] (from the turn of its tangents)."""
    t = seam.tangents
    if seam.closed:
        t2 = np.roll(t, -1, axis=0)
        ds = np.linalg.norm(np.roll(seam.points_m, -1, axis=0) - seam.points_m, axis=1)
    else:
        t2 = t[1:]
        t = t[:-1]
        ds = np.linalg.norm(np.diff(seam.points_m, axis=0), axis=1)
    turn = np.arccos(np.clip(np.einsum("ij,ij->i", t, t2), -1.0, 1.0))
    # over a few samples: a single pair is noisy at 0.5 mm spacing
    w = 9
    turn_w = np.convolve(turn, np.ones(w), mode="same")
    ds_w = np.convolve(ds, np.ones(w), mode="same")
    kappa = turn_w / np.maximum(ds_w, 1e-12)
    return float(1.0 / kappa.max()) if kappa.max() > 0 else math.inf


def _polar(radius_m: float, terms: tuple[tuple[int, float, float], ...]) -> Curve:
    """r(θ) = R (1 + Σ a cos(kθ + φ)), CCW."""

    def curve(u: np.ndarray):
        r, dr, ddr = np.ones_like(u), np.zeros_like(u), np.zeros_like(u)
        for k, a, ph in terms:
            r = r + a * np.cos(k * u + ph)
            dr = dr - a * k * np.sin(k * u + ph)
            ddr = ddr - a * k * k * np.cos(k * u + ph)
        r, dr, ddr = radius_m * r, radius_m * dr, radius_m * ddr
        c, s = np.cos(u), np.sin(u)
        p = np.column_stack([r * c, r * s])
        d1 = np.column_stack([dr * c - r * s, dr * s + r * c])
        d2 = np.column_stack([ddr * c - 2 * dr * s - r * c, ddr * s + 2 * dr * c - r * s])
        return p, d1, d2

    return curve


def _check_seed(seed: int) -> None:
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**31:
        raise WorkpieceError(f"seed must be an integer in 0 … 2³¹−1, got {seed!r}")


def _closed_extrusion(
    name: str,
    curve: Curve,
    thickness_m: float,
    description: str,
    params: dict[str, Any],
    collision_sagitta_m: float = 0.0,
) -> Workpiece:
    """`collision_sagitta_m` > 0: the collision prism's outline is a coarser polygon inscribed in
    the curve, its chords that far inside it at most (vertices as far apart as that allows), the
    mesh and the seam as exact as ever: a collision model off by a known error, to measure what
    tracking needs of one (`benchmarks/bench_collision_bound.py`)."""
    u_seam, u_out = _resample(curve, 0.0, 2.0 * math.pi, closed=True)
    outline = curve(u_out)[0]
    mesh = extruded_mesh(outline, 0.0, thickness_m)
    chord = _SAGITTA_M
    if collision_sagitta_m > 0.0:
        _, u_col = _resample(
            curve, 0.0, 2.0 * math.pi, closed=True, sagitta_m=collision_sagitta_m,
            max_spacing_m=math.inf,
        )  # fmt: skip
        pieces = prism_pieces(curve(u_col)[0], 0.0, thickness_m)
        chord = max(chord, collision_sagitta_m)
        description += f"; collision model coarsened to a {collision_sagitta_m * 1e3:g} mm sagitta"
    else:
        pieces = prism_pieces(outline, 0.0, thickness_m)
    seam = _seam_from_curve(curve, u_seam, 0.5 * thickness_m, closed=True)
    return exact_workpiece(name, mesh, pieces, seam, chord, description, params)


@cached
def star(seed: int = 0, thickness_m: float = 0.03) -> Workpiece:
    """Seeded star-shaped outline with concave valleys (R 80–105 mm, k = 3…6 lobes), extruded."""
    _check_seed(seed)
    require_positive(thickness_m=thickness_m)
    params_checked()
    rng = np.random.default_rng([14, 1, seed])
    k = int(rng.integers(3, 7))
    a = float(rng.uniform(1.2, 2.2)) / (k * k + 1)  # > 1/(k²+1): the valleys are concave
    j = k + int(rng.integers(1, 3))
    b = float(rng.uniform(0.0, 0.3)) * a
    R = float(rng.uniform(0.08, 0.105))
    ph, ps = (float(x) for x in rng.uniform(0.0, 2.0 * math.pi, 2))
    curve = _polar(R, ((k, a, ph), (j, b, ps)))
    desc = (
        f"star seed {seed}: R {R * 1e3:.0f} mm, {k} lobes ±{a * 100:.1f} % (+{j}: {b * 100:.1f} %)"
    )
    return _closed_extrusion(
        "star", curve, thickness_m, desc, {"seed": seed, "thickness_m": thickness_m}
    )


MAX_COLLISION_SAGITTA_M = 0.005


@cached
def ellipse(
    seed: int = 0, thickness_m: float = 0.03, collision_sagitta_m: float = 0.0
) -> Workpiece:
    """Seeded ellipse (semi-major 80–120 mm, aspect 0.45–0.9), extruded. `collision_sagitta_m`
    > 0 coarsens its collision model by that much (see `_closed_extrusion`)."""
    _check_seed(seed)
    require_positive(thickness_m=thickness_m)
    if not 0.0 <= collision_sagitta_m <= MAX_COLLISION_SAGITTA_M:
        raise WorkpieceError(
            f"collision_sagitta_m must be in 0 … {MAX_COLLISION_SAGITTA_M:g} m (0: exact), got "
            f"{collision_sagitta_m!r}"
        )
    params_checked()
    rng = np.random.default_rng([14, 2, seed])
    A = float(rng.uniform(0.08, 0.12))
    B = A * float(rng.uniform(0.45, 0.9))
    rot = float(rng.uniform(0.0, math.pi))
    c, s = math.cos(rot), math.sin(rot)
    Rm = np.array([[c, -s], [s, c]])

    def curve(u: np.ndarray):
        cu, su = np.cos(u), np.sin(u)
        p = np.column_stack([A * cu, B * su]) @ Rm.T
        d1 = np.column_stack([-A * su, B * cu]) @ Rm.T
        return p, d1, -p

    desc = f"ellipse seed {seed}: {2 * A * 1e3:.0f} × {2 * B * 1e3:.0f} mm, turned {math.degrees(rot):.0f}°"
    params: dict[str, Any] = {"seed": seed, "thickness_m": thickness_m}
    if collision_sagitta_m > 0.0:
        params["collision_sagitta_m"] = collision_sagitta_m
    return _closed_extrusion("ellipse", curve, thickness_m, desc, params, collision_sagitta_m)


WALL_END_MARGIN_M = 0.02  # the seam stops this far from either end of the wall
END_BLOCK_LENGTH_M = 0.03


@cached
def wall(
    seed: int = 0,
    length_m: float = 0.3,
    height_m: float = 0.04,
    thickness_m: float = 0.03,
    end_block_m: float = 0.0,
) -> Workpiece:
    """Seeded steep open wall: a wavy face (two sines, 3–10 mm) facing −x, extruded 40 mm up.

    end_block_m > 0 stands a block that far proud of the face over the wall's last 30 mm: a
    tool tracking the face towards +y runs into it (the seam stops a ball radius short of it)."""
    _check_seed(seed)
    require_positive(length_m=length_m, height_m=height_m, thickness_m=thickness_m)
    if not (isinstance(end_block_m, int | float) and 0.0 <= end_block_m <= 0.1):
        raise WorkpieceError(f"end_block_m must be in [0, 0.1] m, got {end_block_m!r}")
    if length_m <= 2.0 * WALL_END_MARGIN_M + 0.01:
        raise WorkpieceError(
            f"length_m must exceed {2 * WALL_END_MARGIN_M + 0.01} m, got {length_m}"
        )
    params_checked()
    rng = np.random.default_rng([14, 3, seed])
    lam = rng.uniform(0.07, 0.16, 2)
    amp = rng.uniform(0.003, 0.010, 2) * np.array([1.0, 0.4])
    ph = rng.uniform(0.0, 2.0 * math.pi, 2)
    w = 2.0 * math.pi / lam

    def g(y):  # face at x = −g(y): g > 0 pushes the face towards the tool
        return (amp[:, None] * np.sin(w[:, None] * y[None, :] + ph[:, None])).sum(axis=0)

    def curve(u: np.ndarray):
        # The solid lies at x ≥ −g(y); walked CCW (interior on the left) its −x face runs in −y:
        # p(u) = (−g(−u), −u).
        y = -u
        gy = g(y)
        dg = (amp[:, None] * w[:, None] * np.cos(w[:, None] * y[None, :] + ph[:, None])).sum(axis=0)
        ddg = -(amp[:, None] * w[:, None] ** 2 * np.sin(w[:, None] * y[None, :] + ph[:, None])).sum(
            axis=0
        )
        p = np.column_stack([-gy, y])
        d1 = np.column_stack([dg, -np.ones_like(u)])  # d/du of (−g(−u), −u)
        d2 = np.column_stack([-ddg, np.zeros_like(u)])
        return p, d1, d2

    half = 0.5 * length_m
    _, u_face = _resample(curve, -half, half, closed=False)
    face = curve(u_face)[0]  # from y = +half down to y = −half
    back = np.array([[thickness_m, -half], [thickness_m, half]])
    outline = np.vstack([face, back])
    mesh = extruded_mesh(outline, 0.0, height_m)
    pieces = prism_pieces(outline, 0.0, height_m)
    m_end = half - WALL_END_MARGIN_M
    if end_block_m > 0.0:
        x_face = float(-g(np.linspace(half - END_BLOCK_LENGTH_M, half, 200)).max())
        block = trimesh.creation.box(
            bounds=[
                [x_face - end_block_m, half - END_BLOCK_LENGTH_M, 0.0],
                [x_face + 1e-3, half, height_m],
            ]
        )
        mesh = trimesh.boolean.union([mesh, block], engine="manifold")
        pieces = pieces + (block,)
        m_end = half - END_BLOCK_LENGTH_M - 0.005
    # The seam runs the other way (+y), the way the tool tracks it: tangents reversed, normals kept.
    m = half - WALL_END_MARGIN_M
    u_seam, _ = _resample(curve, -m_end, m, closed=False)
    fwd = _seam_from_curve(curve, u_seam[::-1], 0.5 * height_m, closed=False)
    seam = seam_from_samples(fwd.points_m, -fwd.tangents, fwd.normals, closed=False)
    desc = (
        f"wall seed {seed}: {length_m * 1e3:.0f} mm long, {height_m * 1e3:.0f} mm high, face waves "
        f"{amp[0] * 1e3:.1f} mm / {lam[0] * 1e3:.0f} mm + {amp[1] * 1e3:.1f} mm / {lam[1] * 1e3:.0f} mm"
    )
    params = {"seed": seed, "length_m": length_m, "height_m": height_m, "thickness_m": thickness_m,
              "end_block_m": end_block_m}  # fmt: skip
    return exact_workpiece("wall", mesh, pieces, seam, _SAGITTA_M, desc, params)


def _face_wall(
    name: str,
    g: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
    length_m: float,
    height_m: float,
    thickness_m: float,
    description: str,
    params: dict[str, Any],
) -> Workpiece:
    """A wall whose face is x = −g(y), |y| ≤ length/2, facing −x, extruded `height_m` up, its
    back flat `thickness_m` behind the face's farthest point; g(y) → (g, g', g''). The seam: the
    face at mid-height, `WALL_END_MARGIN_M` short of either end, running +y."""

    def curve(u: np.ndarray):  # walked CCW (the solid on the left): p(u) = (−g(−u), −u)
        gy, dg, ddg = g(-u)
        p = np.column_stack([-gy, -u])
        d1 = np.column_stack([dg, -np.ones_like(u)])
        d2 = np.column_stack([-ddg, np.zeros_like(u)])
        return p, d1, d2

    half = 0.5 * length_m
    _, u_face = _resample(curve, -half, half, closed=False)
    face = curve(u_face)[0]  # from y = +half down to y = −half
    x_back = float(face[:, 0].max()) + thickness_m
    outline = np.vstack([face, [[x_back, -half], [x_back, half]]])
    mesh = extruded_mesh(outline, 0.0, height_m)
    pieces = prism_pieces(outline, 0.0, height_m)
    m = half - WALL_END_MARGIN_M
    u_seam, _ = _resample(curve, -m, m, closed=False)
    fwd = _seam_from_curve(curve, u_seam[::-1], 0.5 * height_m, closed=False)
    seam = seam_from_samples(fwd.points_m, -fwd.tangents, fwd.normals, closed=False)
    return exact_workpiece(name, mesh, pieces, seam, _SAGITTA_M, description, params)


def _check_wall(length_m: float, height_m: float, thickness_m: float) -> None:
    require_positive(length_m=length_m, height_m=height_m, thickness_m=thickness_m)
    if not 2.0 * WALL_END_MARGIN_M + 0.01 < length_m <= 1.5:
        raise WorkpieceError(
            f"length_m must be in ({2 * WALL_END_MARGIN_M + 0.01}, 1.5] m, got {length_m}"
        )


@cached
def sine_wall(
    length_m: float = 0.8,
    periods: float = 2.0,
    amplitude_m: float = 0.1,
    height_m: float = 0.04,
    thickness_m: float = 0.03,
) -> Workpiece:
    """Open wall with a sinusoidal face, x = −A sin(2π·periods·(y + L/2)/L): by default the
    public contour-following benchmark wall (0.8 m, two periods, A = 0.1 m: slopes to
    atan(2πA·periods/L) = 57.5°, smallest radius L²/(4π²·periods²·A) = 40.5 mm). A = 0 is a
    straight wall."""
    _check_wall(length_m, height_m, thickness_m)
    if not (isinstance(periods, int | float) and 0.0 < periods <= 10.0):
        raise WorkpieceError(f"periods must be in (0, 10], got {periods!r}")
    if not (isinstance(amplitude_m, int | float) and 0.0 <= amplitude_m <= 0.3):
        raise WorkpieceError(f"amplitude_m must be in [0, 0.3] m, got {amplitude_m!r}")
    params_checked()
    w = 2.0 * math.pi * periods / length_m
    y0 = -0.5 * length_m

    def g(y):
        a = w * (y - y0)
        return (
            amplitude_m * np.sin(a),
            amplitude_m * w * np.cos(a),
            -amplitude_m * w * w * np.sin(a),
        )

    slope = math.degrees(math.atan(amplitude_m * w))
    desc = (
        f"sinusoidal wall: {length_m * 1e3:.0f} mm long, {periods:g} periods, amplitude "
        f"{amplitude_m * 1e3:.0f} mm (slopes to {slope:.1f}°), {height_m * 1e3:.0f} mm high"
        if amplitude_m > 0
        else f"straight wall: {length_m * 1e3:.0f} mm long, {height_m * 1e3:.0f} mm high"
    )
    params = {"length_m": length_m, "periods": periods, "amplitude_m": amplitude_m,
              "height_m": height_m, "thickness_m": thickness_m}  # fmt: skip
    return _face_wall("sine_wall", g, length_m, height_m, thickness_m, desc, params)


@cached
def arc_wall(
    radius_m: float = 0.3, length_m: float = 0.4, height_m: float = 0.04, thickness_m: float = 0.03
) -> Workpiece:
    """Open wall curved about a vertical axis: its face a circular arc of `radius_m` bulging
    towards −x (convex to the tool), `length_m` long across its chord."""
    _check_wall(length_m, height_m, thickness_m)
    if not (isinstance(radius_m, int | float) and 0.55 * length_m <= radius_m <= 10.0):
        raise WorkpieceError(
            f"radius_m must be in [0.55·length_m, 10] m ({0.55 * length_m:g}), got {radius_m!r}"
        )
    params_checked()

    half_sagitta = 0.5 * (radius_m - math.sqrt(radius_m**2 - 0.25 * length_m**2))

    def g(y):  # x = R − √(R² − y²) − h/2: bending back (+x) towards the ends, centred on x = 0
        r = np.sqrt(radius_m**2 - y * y)
        return r - radius_m + half_sagitta, -y / r, -(radius_m**2) / r**3

    desc = (
        f"curved wall: arc of radius {radius_m * 1e3:.0f} mm, {length_m * 1e3:.0f} mm across, "
        f"{height_m * 1e3:.0f} mm high"
    )
    params = {"radius_m": radius_m, "length_m": length_m, "height_m": height_m,
              "thickness_m": thickness_m}  # fmt: skip
    return _face_wall("arc_wall", g, length_m, height_m, thickness_m, desc, params)


# open walls with a set shape (no seed): the taught open-contour cases of the generality suite
OPEN_WALLS: dict[str, Callable[..., Workpiece]] = {"sine_wall": sine_wall, "arc_wall": arc_wall}


RING_COLLAR_Z_M = 0.10
RING_SEAM_BELOW_COLLAR_M = 0.006


@cached
def profiled_ring(
    seed: int = 0, length_m: float = 0.2, collar_thickness_m: float = 0.02
) -> Workpiece:
    """Seeded thesis part with a non-circular cylinder (R 45–60 mm, 2–4 lobes) under a collar."""
    _check_seed(seed)
    require_positive(length_m=length_m, collar_thickness_m=collar_thickness_m)
    if RING_COLLAR_Z_M + collar_thickness_m > length_m:
        raise WorkpieceError("the collar must end at or below the part's top (length_m)")
    params_checked()
    rng = np.random.default_rng([14, 4, seed])
    k = int(rng.integers(2, 5))
    a = float(rng.uniform(0.3, 1.6)) / (k * k + 1)
    R = float(rng.uniform(0.045, 0.06))
    ph = float(rng.uniform(0.0, 2.0 * math.pi))
    curve = _polar(R, ((k, a, ph),))
    u_seam, u_out = _resample(curve, 0.0, 2.0 * math.pi, closed=True)
    outline = curve(u_out)[0]
    body = extruded_mesh(outline, 0.0, length_m)
    collar_r = R * (1.0 + a) + 0.025
    z0, z1 = RING_COLLAR_Z_M, RING_COLLAR_Z_M + collar_thickness_m
    segments = 256
    collar = prism(circle_xy(collar_r, segments), z0, z1)
    mesh = trimesh.boolean.union([body, collar], engine="manifold")
    pieces = prism_pieces(outline, 0.0, length_m) + (collar,)
    seam = _seam_from_curve(curve, u_seam, z0 - RING_SEAM_BELOW_COLLAR_M, closed=True)
    chord = max(_SAGITTA_M, collar_r * (1.0 - math.cos(math.pi / segments)))
    desc = (
        f"profiled ring seed {seed}: cross-section R {R * 1e3:.0f} mm, {k} lobes "
        f"±{a * 100:.1f} %, collar r {collar_r * 1e3:.0f} mm; seam just under the collar"
    )
    params = {"seed": seed, "length_m": length_m, "collar_thickness_m": collar_thickness_m}
    return exact_workpiece("profiled_ring", mesh, pieces, seam, chord, desc, params)


HOLE_VERTICES = 48


@cached
def holed_ring(seed: int = 0, height_m: float = 0.06) -> Workpiece:
    """Seeded elliptical ring with a hole (outer semi-major 75–95 mm, aspect 0.6–0.85, wall
    15–25 mm at the axes; the hole a polygon inscribed in the inner ellipse), extruded `height_m` along z; exact convex prisms (a partition with the hole);
    seam: the outer face at mid-height."""
    _check_seed(seed)
    require_positive(height_m=height_m)
    params_checked()
    rng = np.random.default_rng([27, 7, seed])
    A = float(rng.uniform(0.075, 0.095))
    B = A * float(rng.uniform(0.6, 0.85))
    wall = float(rng.uniform(0.015, 0.025))

    def curve(u: np.ndarray):
        cu, su = np.cos(u), np.sin(u)
        p = np.column_stack([A * cu, B * su])
        return p, np.column_stack([-A * su, B * cu]), -p

    u_seam, u_out = _resample(curve, 0.0, 2.0 * math.pi, closed=True)
    outline = curve(u_out)[0]
    # the hole: a 48-gon on the ellipse of semi-axes A − wall, B − wall, clockwise (strictly
    # inside). Nothing touches it, so it is no finer: every hole vertex is reflex and costs a
    # convex piece (at the outline's spacing the ring was 270 pieces, here ~50)
    t = np.linspace(0.0, 2.0 * math.pi, HOLE_VERTICES, endpoint=False)[::-1]
    hole = np.column_stack([(A - wall) * np.cos(t), (B - wall) * np.sin(t)])
    mesh = extruded_mesh(outline, 0.0, height_m, holes=[hole])
    pieces = prism_pieces(outline, 0.0, height_m, holes=[hole])
    seam = _seam_from_curve(curve, u_seam, 0.5 * height_m, closed=True)
    desc = (
        f"ring with a hole seed {seed}: {2 * A * 1e3:.0f} × {2 * B * 1e3:.0f} mm outside, wall "
        f"{wall * 1e3:.0f} mm (a {HOLE_VERTICES}-gon hole), {height_m * 1e3:.0f} mm high; seam: "
        "the outer face at mid-height"
    )
    params = {"seed": seed, "height_m": height_m}
    return exact_workpiece("holed_ring", mesh, pieces, seam, _SAGITTA_M, desc, params)


def lying_on_side(wp: Workpiece, name: str, description: str) -> Workpiece:
    """`wp` laid on its side: turned −90° about x (its z becomes +y), resting on z = 0 and centred
    over the origin in x and y (mesh, collision pieces and seam turned alike)."""
    R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # z → +y, y → −z
    p = wp.mesh.vertices @ R.T
    lo, hi = p.min(axis=0), p.max(axis=0)
    shift = np.array([-(lo[0] + hi[0]) / 2.0, -(lo[1] + hi[1]) / 2.0, -lo[2]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, shift

    def moved(m: trimesh.Trimesh) -> trimesh.Trimesh:
        return trimesh.Trimesh(m.vertices @ R.T + shift, m.faces.copy(), process=False)

    seam = wp.seam
    assert seam is not None
    turned = seam_from_samples(
        seam.points_m @ R.T + shift,
        seam.tangents @ R.T,
        seam.normals @ R.T,
        closed=seam.closed,
        burr_height_m=np.asarray(seam.burr_height_m),
    )
    return Workpiece(
        name=name,
        mesh=moved(wp.mesh),
        collision_pieces=tuple(moved(m) for m in wp.collision_pieces),
        collision_error_max_m=wp.collision_error_max_m,
        collision_error_median_m=wp.collision_error_median_m,
        seam=turned,
        description=description,
        params=dict(wp.params),
    )


@cached
def disc_on_side(radius_m: float = 0.08, thickness_m: float = 0.03) -> Workpiece:
    """A disc lying on its side: its axis along +y, its rim resting on z = 0 (parts on their side)."""
    require_positive(radius_m=radius_m, thickness_m=thickness_m)
    params_checked()
    return lying_on_side(
        disc(radius_m=radius_m, thickness_m=thickness_m),
        "disc_on_side",
        f"disc r={radius_m * 1e3:.0f} mm, {thickness_m * 1e3:.0f} mm thick, lying on its side "
        "(axis +y); seam: rim",
    )


@cached
def ellipse_on_side(seed: int = 0, thickness_m: float = 0.03) -> Workpiece:
    """The seeded `ellipse` lying on its side: axis along +y (parts on their side)."""
    base = ellipse(seed=seed, thickness_m=thickness_m)  # checks the parameters
    params_checked()
    return lying_on_side(
        base, "ellipse_on_side", base.description + ", lying on its side (axis +y)"
    )


@cached
def ring_on_side(seed: int = 0) -> Workpiece:
    """The seeded `profiled_ring` lying on its side: axis along +y (parts on their side)."""
    base = profiled_ring(seed=seed)  # checks the parameters
    params_checked()
    return lying_on_side(base, "ring_on_side", base.description + ", lying on its side (axis +y)")


@cached
def holed_ring_on_side(seed: int = 0) -> Workpiece:
    """The seeded `holed_ring` lying on its side: axis along +y (parts on their side)."""
    base = holed_ring(seed=seed)  # checks the parameters
    params_checked()
    return lying_on_side(
        base, "holed_ring_on_side", base.description + ", lying on its side (axis +y)"
    )


FAMILIES: dict[str, Callable[..., Workpiece]] = {
    "star": star,
    "ellipse": ellipse,
    "wall": wall,
    "profiled_ring": profiled_ring,
}
# outlines with holes (exact prisms of a partition with holes), standing
WITH_HOLES: dict[str, Callable[..., Workpiece]] = {"holed_ring": holed_ring}
# parts lying on their side (their axis horizontal, +y): the new-task flow proposes their axis
ON_SIDE: dict[str, Callable[..., Workpiece]] = {
    "disc_on_side": disc_on_side,
    "ellipse_on_side": ellipse_on_side,
    "ring_on_side": ring_on_side,
    "holed_ring_on_side": holed_ring_on_side,
}
