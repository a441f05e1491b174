"""Workpieces: the built-in parts (mesh, seam, collision pieces), the registry and mesh import."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from scenes import mesh_import
from scenes.collision import convex_piece
from scenes.mesh_import import DecompositionWork, MeshImportError, load_mesh_workpiece
from scenes.workpiece import Workpiece
from scenes.workpieces import WORKPIECES, UnknownWorkpieceError, WorkpieceError, build_workpiece

STYLUS_RADIUS_M = 0.005
OPEN_SEAMS = {"deburr_edge", "wall", "sine_wall", "arc_wall"}


@pytest.fixture(scope="module", params=sorted(WORKPIECES))
def built(request: pytest.FixtureRequest) -> Workpiece:
    return build_workpiece(request.param)


# --- built-ins ----------------------------------------------------------------------------------


def test_mesh_is_watertight_and_stands_on_its_base(built: Workpiece) -> None:
    assert built.mesh.is_watertight
    assert built.mesh.volume > 0.0
    lo, hi = built.mesh.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-12)
    # Base centred on the origin: the footprint's bounding box straddles it.
    assert np.all(lo[:2] < 0.0) and np.all(hi[:2] > 0.0)


def test_seam_frames_are_unit_and_orthogonal(built: Workpiece) -> None:
    seam = built.seam
    assert seam is not None
    n = len(seam.points_m)
    for arr in (seam.points_m, seam.tangents, seam.normals):
        assert arr.shape == (n, 3)
    assert seam.burr_height_m.shape == (n,)
    np.testing.assert_allclose(np.linalg.norm(seam.tangents, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(seam.normals, axis=1), 1.0, atol=1e-12)
    assert np.abs(np.einsum("ij,ij->i", seam.tangents, seam.normals)).max() < 1e-6


def test_seam_tangents_follow_the_points(built: Workpiece) -> None:
    seam = built.seam
    assert seam is not None
    step = np.diff(seam.points_m, axis=0)
    # The chord to the next point is nearly along the tangent (spacing ≪ radius of curvature).
    cos = np.einsum(
        "ij,ij->i", step / np.linalg.norm(step, axis=1, keepdims=True), seam.tangents[:-1]
    )
    assert cos.min() > 0.99


def test_seam_is_dense_and_closed_as_expected(built: Workpiece) -> None:
    seam = built.seam
    assert seam is not None
    assert seam.closed == (built.name not in OPEN_SEAMS)
    pts = np.vstack([seam.points_m, seam.points_m[:1]]) if seam.closed else seam.points_m
    assert np.linalg.norm(np.diff(pts, axis=0), axis=1).max() <= 1e-3


def test_seam_lies_on_the_mesh_surface(built: Workpiece) -> None:
    seam = built.seam
    assert seam is not None
    _, dist, _ = trimesh.proximity.closest_point(built.mesh, seam.points_m)
    assert dist.max() < 0.2e-3


def test_seam_normals_point_out_of_the_material(built: Workpiece) -> None:
    seam = built.seam
    assert seam is not None
    assert not built.mesh.contains(seam.points_m + 1e-3 * seam.normals).any()
    assert built.mesh.contains(seam.points_m - 1e-3 * seam.normals).all()


def test_stylus_touching_the_seam_fits(built: Workpiece) -> None:
    # A 5 mm ball touching each seam point along its normal must not cut into the part anywhere
    # else (a seam in a groove narrower than the ball would be untrackable).
    seam = built.seam
    assert seam is not None
    centres = seam.points_m[::5] + STYLUS_RADIUS_M * seam.normals[::5]
    _, dist, _ = trimesh.proximity.closest_point(built.mesh, centres)
    assert dist.min() > STYLUS_RADIUS_M - 0.1e-3


def test_collision_pieces_are_convex_and_exact(built: Workpiece) -> None:
    assert built.collision_pieces
    for piece in built.collision_pieces:
        hull = convex_piece(piece.vertices)
        assert hull is not None
        assert piece.volume == pytest.approx(hull.volume, rel=1e-9)
    assert 0.0 <= built.collision_error_max_m < 0.5e-3
    assert built.collision_error_median_m <= built.collision_error_max_m


def test_cached_results_are_independent_copies() -> None:
    first = build_workpiece("disc")
    first.mesh.apply_translation((1.0, 0.0, 0.0))
    again = build_workpiece("disc")
    assert again.mesh.bounds[0, 0] == pytest.approx(-0.10)
    assert again.mesh is not first.mesh


def test_disc_matches_its_parameters() -> None:
    wp = build_workpiece("disc", radius_m=0.08, thickness_m=0.02)
    np.testing.assert_allclose(np.linalg.norm(wp.seam.points_m[:, :2], axis=1), 0.08)
    np.testing.assert_allclose(wp.seam.points_m[:, 2], 0.01)
    # CCW about +z: z-component of r × t is positive.
    assert np.all(np.cross(wp.seam.points_m, wp.seam.tangents)[:, 2] > 0.0)


def test_ring_seam_sits_just_under_the_collar() -> None:
    wp = build_workpiece("ring_3d")
    np.testing.assert_allclose(np.linalg.norm(wp.seam.points_m[:, :2], axis=1), 0.05)
    np.testing.assert_allclose(wp.seam.points_m[:, 2], 0.10 - 0.006)
    assert len(wp.collision_pieces) == 2


def test_saddle_seam_is_not_planar() -> None:
    wp = build_workpiece("saddle")
    z = wp.seam.points_m[:, 2]
    assert z.max() - z.min() == pytest.approx(2 * 0.015, rel=1e-3)
    assert np.abs(wp.seam.tangents[:, 2]).max() > 0.1  # the tangent really climbs


def test_rounded_polygon_mixes_straight_edges_and_arcs() -> None:
    wp = build_workpiece("rounded_polygon")
    t = wp.seam.tangents
    turn = np.abs(t[:-1, 0] * t[1:, 1] - t[:-1, 1] * t[1:, 0])  # ≈ curvature × spacing
    assert (turn < 1e-9).mean() > 0.2  # straight stretches
    assert turn.max() == pytest.approx(0.5e-3 / 0.03, rel=0.05)  # tightest arc: r = 30 mm


def test_deburr_burr_profile() -> None:
    wp = build_workpiece("deburr_edge")
    burr = wp.seam.burr_height_m
    assert burr.max() == pytest.approx(2e-3, rel=1e-6)
    assert burr[0] == pytest.approx(0.0, abs=1e-12) and burr[-1] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(wp.seam.normals, np.tile([0.0, 1.0, 0.0], (len(burr), 1)))
    # The burr is display-only: not in the mesh, not collided with, protruding by its height.
    (strip,) = wp.visual_pieces
    assert strip.is_watertight
    assert strip.bounds[1, 1] == pytest.approx(0.06 + 2e-3, rel=1e-6)
    assert wp.mesh.bounds[1, 1] == pytest.approx(0.06)


def test_unknown_name_lists_valid_names() -> None:
    with pytest.raises(UnknownWorkpieceError) as info:
        build_workpiece("teapot")
    assert isinstance(info.value, WorkpieceError) and isinstance(info.value, ValueError)
    for name in WORKPIECES:
        assert name in str(info.value)


def test_bad_parameters_raise_workpiece_error() -> None:
    with pytest.raises(WorkpieceError, match="radius_m"):
        build_workpiece("disc", radius_m=-1.0)
    with pytest.raises(WorkpieceError, match="accepted parameters"):
        build_workpiece("disc", diameter_m=0.2)
    with pytest.raises(WorkpieceError, match="overlap"):
        build_workpiece(
            "rounded_polygon", vertices_m=[(0, 0), (0.1, 0), (0, 0.1)], corner_radii_m=0.1
        )


# --- mesh import --------------------------------------------------------------------------------


def _wavy_disc(
    radius_m: float = 0.04, wave_m: float = 0.006, waves: int = 8, top_centre_m: float = 0.01
) -> trimesh.Trimesh:
    """A 10 mm thick disc whose rim radius goes ±wave_m: concave between the crests. With
    top_centre_m above 0.01 the top is a shallow cone: no longer an extrusion (which would
    collide as exact prisms), so the import goes through V-HACD."""
    n = 720
    theta = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    r = radius_m + wave_m * np.cos(waves * theta)
    ring = np.column_stack([r * np.cos(theta), r * np.sin(theta)])
    vertices = np.vstack(
        [np.column_stack([ring, np.zeros(n)]), np.column_stack([ring, np.full(n, 0.01)])]
    )
    vertices = np.vstack([vertices, [[0.0, 0.0, 0.0], [0.0, 0.0, top_centre_m]]])
    i = np.arange(n)
    j = (i + 1) % n
    faces = np.vstack(
        [
            np.column_stack([np.full(n, 2 * n), j, i]),
            np.column_stack([np.full(n, 2 * n + 1), n + i, n + j]),
            np.column_stack([i, j, n + j]),
            np.column_stack([i, n + j, n + i]),
        ]
    )
    return trimesh.Trimesh(vertices, faces)


@pytest.mark.parametrize("suffix", [".stl", ".obj", ".glb"])
def test_import_convex_box_is_one_piece(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"box{suffix}"
    box = trimesh.creation.box(extents=(0.1, 0.08, 0.05))
    box.apply_translation((0.3, -0.2, 1.0))  # the file's origin is not the part's base
    box.export(path)
    wp = load_mesh_workpiece(path, cache_dir=tmp_path / "cache")
    assert len(wp.collision_pieces) == 1
    assert wp.seam is None
    assert wp.collision_error_max_m < 1e-6
    # STL and GLB store float32: ~1e-7 m of rounding at 1 m from the origin.
    np.testing.assert_allclose(wp.mesh.bounds, [[-0.05, -0.04, 0.0], [0.05, 0.04, 0.05]], atol=1e-6)


def test_import_scale_and_size_check(tmp_path: Path) -> None:
    path = tmp_path / "box_mm.stl"
    trimesh.creation.box(extents=(100.0, 80.0, 50.0)).export(path)
    with pytest.raises(MeshImportError, match=r"scale=0\.001"):
        load_mesh_workpiece(path, cache_dir=tmp_path)
    wp = load_mesh_workpiece(path, scale=1e-3, cache_dir=tmp_path)
    np.testing.assert_allclose(wp.mesh.extents, [0.1, 0.08, 0.05])


@pytest.mark.slow  # a V-HACD decomposition
def test_import_concave_decomposes_and_caches(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "wavy.stl"
    _wavy_disc(top_centre_m=0.012).export(path)
    cache = tmp_path / "cache"
    wp = load_mesh_workpiece(path, cache_dir=cache)
    assert len(wp.collision_pieces) > 4
    assert 0.0 < wp.collision_error_max_m < 2e-3
    assert wp.collision_error_median_m < wp.collision_error_max_m
    assert "V-HACD" in wp.description
    assert len(list(cache.glob("*.npz"))) == 1

    def no_decomposition(*_: object) -> None:
        raise AssertionError("the second load must come from the cache")

    monkeypatch.setattr(mesh_import, "_decompose", no_decomposition)
    again = load_mesh_workpiece(path, cache_dir=cache)  # no decomposition: from the cache
    assert "cached" in again.description
    assert again.collision_error_max_m == wp.collision_error_max_m
    for a, b in zip(again.collision_pieces, wp.collision_pieces, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)


def test_import_hang_guard_fails_with_an_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`time_budget_s` (`decomposition_budget_s` in a preset) is now only the decomposition's
    wall-clock hang guard: past it the import fails with an error naming the fixes. It used to be
    a budget past which the convex hull silently stood in, so a busy machine got another model;
    it no longer changes the model (the work parameters do: `DecompositionWork`). The stand-in
    V-HACD hangs for good, so the guard fires on any machine, fast or slow."""
    monkeypatch.setattr(mesh_import, "_VHACD_CHILD", "import time; time.sleep(600)")
    path = tmp_path / "wavy.stl"
    _wavy_disc(top_centre_m=0.012).export(path)
    cache = tmp_path / "cache"
    with pytest.raises(MeshImportError, match=r"hang guard.*decomposition_resolution"):
        load_mesh_workpiece(path, time_budget_s=1.0, cache_dir=cache)
    assert not list(cache.glob("*.npz"))  # nothing cached


def test_import_one_hull_is_the_convex_hull(tmp_path: Path) -> None:
    """max_hulls = 1 asks for the convex hull (what an overrun budget used to give, now only on
    request): one piece, its large error reported, not hidden."""
    path = tmp_path / "wavy.stl"
    _wavy_disc(top_centre_m=0.012).export(path)
    wp = load_mesh_workpiece(path, work=DecompositionWork(max_hulls=1), cache_dir=tmp_path / "c")
    assert len(wp.collision_pieces) == 1
    assert "convex hull" in wp.description
    # The hull bridges the 12 mm deep waves.
    assert wp.collision_error_max_m > 6e-3


def test_import_rejects_open_mesh(tmp_path: Path) -> None:
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1])
    path = tmp_path / "open.stl"
    open_box.export(path)
    with pytest.raises(MeshImportError, match="watertight"):
        load_mesh_workpiece(path, cache_dir=tmp_path)


def test_import_rejects_garbage(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    for suffix in (".stl", ".obj", ".glb"):
        path = tmp_path / f"garbage{suffix}"
        path.write_bytes(rng.bytes(4096))
        with pytest.raises(MeshImportError):
            load_mesh_workpiece(path, cache_dir=tmp_path)


def test_import_rejects_wrong_type_missing_and_empty(tmp_path: Path) -> None:
    with pytest.raises(MeshImportError, match=r"\.stl"):
        load_mesh_workpiece(tmp_path / "part.step", cache_dir=tmp_path)
    with pytest.raises(MeshImportError, match="cannot read"):
        load_mesh_workpiece(tmp_path / "missing.stl", cache_dir=tmp_path)
    empty = tmp_path / "empty.obj"
    empty.write_text("# no geometry\n")
    with pytest.raises(MeshImportError):
        load_mesh_workpiece(empty, cache_dir=tmp_path)


def test_import_rejects_too_many_faces(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(mesh_import, "MAX_FACES", 100)
    path = tmp_path / "dense.stl"
    trimesh.creation.icosphere(subdivisions=3, radius=0.05).export(path)
    with pytest.raises(MeshImportError, match="faces"):
        load_mesh_workpiece(path, cache_dir=tmp_path)


def test_the_session_and_the_panels_resolve_one_part(tmp_path: Path) -> None:
    """One rule (`scenes.resolve`): a millimetre mesh with a seam plane, relative to the preset's
    folder, is the same part for the run and for the 3-D view; a bad mesh parameter is refused
    by both with the same message naming the field."""
    from server.session.setup import resolve_workpiece
    from task_library.schema import Preset
    from task_library.storage import PresetError, load
    from web_panels.workpiece_source import WorkpieceError, resolve

    trimesh.creation.cylinder(radius=40.0, height=30.0, sections=64).export(tmp_path / "c.stl")
    data = load("disc_single").model_dump(mode="json")
    data["cell"].update(
        workpiece="c.stl",
        workpiece_params={},
        mesh_unit="mm",
        seam_plane={"point_mm": [0.0, 0.0, 15.0], "normal": [0.0, 0.0, 1.0]},
    )
    preset = Preset.model_validate(data)
    run_part, view_part = resolve_workpiece(preset, tmp_path), resolve(preset, tmp_path)
    np.testing.assert_array_equal(run_part.mesh.vertices, view_part.mesh.vertices)
    np.testing.assert_allclose(run_part.mesh.extents, [0.08, 0.08, 0.03], atol=1e-6)
    np.testing.assert_array_equal(run_part.seam.points_m, view_part.seam.points_m)
    assert np.allclose(run_part.seam.points_m[:, 2], 0.015)
    assert view_part.mesh is not run_part.mesh  # each caller has its own copy

    data["cell"]["workpiece_params"] = {"radius_m": 0.1}
    bad = Preset.model_validate(data)
    with pytest.raises(PresetError) as run_err:
        resolve_workpiece(bad, tmp_path)
    with pytest.raises(WorkpieceError) as view_err:
        resolve(bad, tmp_path)
    assert str(run_err.value) == str(view_err.value)
    assert "cell.workpiece_params: radius_m not accepted" in str(view_err.value)
