"""Extrusions with holes (rings, frames, plates with cut-outs): an exact convex partition.

The partition (`scenes.extrusion.convex_partition` with holes) must be convex pieces whose union is
exactly the outline less its holes: checked by area, by sampling points (inside the region ⇔
inside exactly one piece, up to points on a shared edge) and, for the extruded part, by the
project's collision-error measure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from scenes.collision import measure_collision_error
from scenes.extrusion import (
    OutlineError,
    convex_partition,
    extruded_mesh,
    find_extrusion,
    prism_pieces,
    signed_area,
)
from scenes.mesh_import import load_mesh_workpiece


def _ellipse(a: float, b: float, n: int, centre=(0.0, 0.0), rot: float = 0.0) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False) + rot
    return np.column_stack([centre[0] + a * np.cos(t), centre[1] + b * np.sin(t)])


def _rect(x0: float, y0: float, x1: float, y1: float, per_side: int = 1) -> np.ndarray:
    """CCW rectangle; per_side > 1 puts collinear points along every side."""
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    pts = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        for s in range(per_side):
            pts.append(a + (b - a) * s / per_side)
    return np.array(pts)


def _inside_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd crossing test, vectorised over points."""
    x, y = pts[:, 0:1], pts[:, 1:2]
    a, b = poly, np.roll(poly, -1, axis=0)
    straddle = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return (straddle & (x < xi)).sum(axis=1) % 2 == 1


def _depth_in_convex(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Signed distance inside a convex CCW polygon (> 0 inside, < 0 outside)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    e = b - a
    n = np.column_stack([-e[:, 1], e[:, 0]]) / np.linalg.norm(e, axis=1)[:, None]
    return ((pts[:, None, :] - a[None]) * n[None]).sum(axis=2).min(axis=1)


def _check_exact_partition(outer: np.ndarray, holes: list[np.ndarray], n_samples: int = 20000):
    parts = convex_partition(outer, holes)
    pts = np.vstack([outer, *holes])
    area = signed_area(outer) - sum(abs(signed_area(h)) for h in holes)
    for p in parts:  # every piece convex and counter-clockwise
        q = pts[p]
        a, b, c = q, np.roll(q, -1, axis=0), np.roll(q, -2, axis=0)
        cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (
            c[:, 0] - a[:, 0]
        )
        assert cross.min() > -1e-12
    assert sum(signed_area(pts[p]) for p in parts) == pytest.approx(area, rel=1e-12)
    rng = np.random.default_rng(0)
    lo, hi = outer.min(axis=0), outer.max(axis=0)
    sample = rng.uniform(lo - 0.01, hi + 0.01, size=(n_samples, 2))
    region = _inside_polygon(sample, outer)
    for h in holes:
        region &= ~_inside_polygon(sample, h)
    depth = np.column_stack([_depth_in_convex(sample, pts[p]) for p in parts])
    clear = 1e-9  # points this close to an edge can go either way
    inside_count = (depth > clear).sum(axis=1)
    near_edge = (np.abs(depth) <= clear).any(axis=1)
    ok = near_edge | (inside_count == region.astype(int))
    assert ok.all(), f"{(~ok).sum()} sampled points misclassified"
    return parts


def test_elliptical_ring_partition_is_exact_and_minimal():
    outer, hole = _ellipse(0.095, 0.060, 180), _ellipse(0.070, 0.035, 120)
    parts = _check_exact_partition(outer, [hole])
    # every hole edge is reflex at both ends: no convex piece holds two of them
    assert len(parts) == len(hole)


def test_frame_with_collinear_points_and_a_hole_in_line_with_the_corners():
    """A square frame whose hole's rightmost vertices are level with nothing and whose sides are
    split into collinear points: the ray from the hole hits an edge's interior point exactly."""
    outer = _rect(-0.1, -0.1, 0.1, 0.1, per_side=5)
    hole = _rect(-0.06, -0.06, 0.06, 0.06, per_side=3)[::-1]  # given clockwise
    parts = _check_exact_partition(outer, [hole])
    assert len(parts) <= 8


@pytest.mark.parametrize("per_side", [1, 4])
def test_plate_with_a_grid_of_cut_outs(per_side: int):
    """Holes level with each other (the ray from one hits the next hole's corner exactly) and a
    cut landing on a vertex that already carries a cut (two copies: the right one is chosen)."""
    outer = _rect(0.0, 0.0, 0.4, 0.3, per_side=per_side)
    holes = [
        _rect(0.05 + 0.12 * i, 0.05 + 0.09 * j, 0.11 + 0.12 * i, 0.10 + 0.09 * j, per_side)
        for i in range(3)
        for j in range(3)
    ]
    _check_exact_partition(outer, holes)


def test_holes_sharing_a_cut_vertex():
    """Two holes whose rightmost vertices see the same outline vertex first."""
    outer = np.array([[0.0, 0.0], [0.2, 0.0], [0.3, 0.1], [0.2, 0.2], [0.0, 0.2]])
    holes = [
        np.array([[0.10, 0.09], [0.18, 0.10], [0.10, 0.11]])[::-1],
        np.array([[0.02, 0.09], [0.06, 0.10], [0.02, 0.11]]),
    ]
    _check_exact_partition(outer, holes)


@pytest.mark.parametrize("seed", range(6))
def test_random_star_plates_with_random_holes(seed: int):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(12, 40))
    theta = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = rng.uniform(0.12, 0.2, n)
    outer = np.column_stack([r * np.cos(theta), r * np.sin(theta)])
    holes, centres = [], []
    for _ in range(int(rng.integers(1, 5))):
        for _try in range(50):  # a hole well inside the star's inscribed disc, apart from others
            c = rng.uniform(-0.07, 0.07, 2)
            if all(np.hypot(*(c - d)) > 0.05 for d in centres):
                break
        else:
            continue
        centres.append(c)
        k = int(rng.integers(3, 12))
        holes.append(_ellipse(0.02, 0.012, k, c, rot=float(rng.uniform(0, np.pi))))
    _check_exact_partition(outer, holes)


def test_a_hole_outside_the_outline_is_refused():
    with pytest.raises(OutlineError):
        convex_partition(_rect(0, 0, 0.1, 0.1), [_rect(0.2, 0.0, 0.3, 0.1)])


def test_extruded_ring_collides_exactly_and_is_found_again():
    outer, hole = _ellipse(0.095, 0.060, 180), _ellipse(0.070, 0.035, 120)
    mesh = extruded_mesh(outer, 0.0, 0.19, [hole])
    assert mesh.is_watertight
    expected = (signed_area(outer) - signed_area(hole)) * 0.19
    assert mesh.volume == pytest.approx(expected, rel=1e-9)
    pieces = prism_pieces(outer, 0.0, 0.19, [hole])
    assert sum(p.volume for p in pieces) == pytest.approx(expected, rel=1e-9)
    err_max, _ = measure_collision_error(mesh, pieces)
    assert err_max <= 1e-5
    ext = find_extrusion(mesh)
    assert ext is not None and len(ext.holes_xy_m) == 1
    assert signed_area(ext.holes_xy_m[0]) < 0.0  # holes come back clockwise


def _ring_stl_mm(tmp_path: Path, axis: str) -> Path:
    """The issue's elliptical ring: 190 × 120 mm outside, a 140 × 70 mm hole, 190 mm long, in mm,
    its axis along `axis` (x or y: lying on its side)."""
    outer, hole = _ellipse(95.0, 60.0, 180), _ellipse(70.0, 35.0, 120)
    mesh = extruded_mesh(outer, 0.0, 190.0, [hole])
    if axis == "x":
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    elif axis == "y":
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    path = tmp_path / f"ring_{axis}.stl"
    mesh.export(path)
    return path


@pytest.mark.parametrize("axis", ["z", "x", "y"])
def test_imported_ring_in_mm_becomes_exact_prisms(tmp_path: Path, axis: str):
    wp = load_mesh_workpiece(_ring_stl_mm(tmp_path, axis), scale=1e-3, cache_dir=tmp_path / "c")
    assert f"extrusion along {axis}" in wp.description and "1 hole" in wp.description
    # one piece per hole edge, as in the exact partition (float32 rounding may cost one more)
    assert 120 <= len(wp.collision_pieces) <= 124
    assert wp.collision_error_max_m <= 1e-4  # the bound: 0.1 mm
    assert wp.collision_error_max_m <= 1e-6  # measured: float32 rounding of the STL only
    # the pieces fill the part: their volumes add up to its volume
    assert sum(p.volume for p in wp.collision_pieces) == pytest.approx(wp.mesh.volume, rel=1e-6)


def test_two_bodies_or_touching_loops_are_no_extrusion():
    a = extruded_mesh(_rect(0.0, 0.0, 0.1, 0.1), 0.0, 0.05)
    b = extruded_mesh(_rect(0.2, 0.0, 0.3, 0.1), 0.0, 0.05)
    assert find_extrusion(trimesh.util.concatenate([a, b])) is None


@pytest.mark.slow
def test_mujoco_sees_the_ring_with_its_hole(tmp_path: Path):
    """In the simulated cell, rays along the ring's axis pass through the hole and hit the wall,
    0.5 mm either side of the hole's and the outline's edges."""
    import mujoco

    from scenes.cell_mjcf import build_cell_xml

    wp = load_mesh_workpiece(_ring_stl_mm(tmp_path, "x"), scale=1e-3, cache_dir=tmp_path / "c")
    m = mujoco.MjModel.from_xml_string(build_cell_xml(wp, steps_per_period=4))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    body = m.body("workpiece").id
    R, p0 = d.xmat[body].reshape(3, 3), d.xpos[body]
    geoms = [m.geom(f"workpiece/piece{k}").id for k in range(len(wp.collision_pieces))]
    lo, hi = wp.mesh.bounds
    c = 0.5 * (lo + hi)

    def hit(dy: float, dz: float) -> bool:
        start = p0 + R @ np.array([lo[0] - 0.05, c[1] + dy, c[2] + dz])
        direction = R @ np.array([1.0, 0.0, 0.0])
        return any(mujoco.mj_rayMesh(m, d, g, start, direction) >= 0.0 for g in geoms)

    # the hole is 70 mm across along y and 140 mm along z; the outline 120 and 190 mm
    assert not hit(0.0, 0.0)
    assert [hit(dy, 0.0) for dy in (0.0345, 0.0355, 0.0595, 0.0605)] == [False, True, True, False]
    assert [hit(0.0, dz) for dz in (0.0695, 0.0705, 0.0945, 0.0955)] == [False, True, True, False]
