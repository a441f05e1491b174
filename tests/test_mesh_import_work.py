"""One collision model on every machine: a concave mesh's decomposition is bounded by work.

The V-HACD parameters that shape the result (`DecompositionWork`) are fixed per call, V-HACD runs
single-threaded, and wall-clock time is only a hang guard that fails with an error. So the same
file gives the same pieces (identical vertex arrays), the same error map and the same verdict on
an idle machine and beside CPU hogs. Nothing here bounds a time: outcomes cannot depend on the
machine's speed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from scenes import mesh_import
from scenes.collision import convex_piece
from scenes.collision_map import collision_error_map
from scenes.mesh_import import DecompositionWork, cache_key, load_mesh_workpiece
from scenes.resolve import resolve_workpiece
from scenes.workpieces import WorkpieceError

SMALL_WORK = DecompositionWork(resolution=50_000, max_hulls=16)  # ~1-5 s: a test-sized job


def _wavy_cone_stl(tmp_path: Path) -> Path:
    """A 10 mm disc with a ±6 mm wavy rim and a shallow cone on top: concave and no extrusion,
    so it goes through V-HACD."""
    n = 360
    theta = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    r = 0.04 + 0.006 * np.cos(8 * theta)
    ring = np.column_stack([r * np.cos(theta), r * np.sin(theta)])
    vertices = np.vstack(
        [
            np.column_stack([ring, np.zeros(n)]),
            np.column_stack([ring, np.full(n, 0.01)]),
            [[0.0, 0.0, 0.0], [0.0, 0.0, 0.012]],
        ]
    )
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
    path = tmp_path / "wavy_cone.stl"
    trimesh.Trimesh(vertices, faces).export(path)
    return path


@pytest.mark.slow
def test_same_pieces_beside_cpu_hogs(tmp_path: Path) -> None:
    """The import on an idle machine and beside two processes spinning on the CPU (started here,
    killed after) gives bit-identical pieces, the same error and the same error map."""
    path = _wavy_cone_stl(tmp_path)
    idle = load_mesh_workpiece(path, work=SMALL_WORK, cache_dir=tmp_path / "idle")
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        busy = load_mesh_workpiece(path, work=SMALL_WORK, cache_dir=tmp_path / "busy")
        assert all(h.poll() is None for h in hogs)  # they were spinning all along
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert "cached" not in busy.description and "V-HACD" in busy.description
    assert len(busy.collision_pieces) == len(idle.collision_pieces) > 4
    for a, b in zip(idle.collision_pieces, busy.collision_pieces, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)
    assert busy.collision_error_max_m == idle.collision_error_max_m
    assert busy.collision_error_median_m == idle.collision_error_median_m
    np.testing.assert_array_equal(
        collision_error_map(busy).error_m, collision_error_map(idle).error_m
    )


def _hull_only(mesh: trimesh.Trimesh, work: DecompositionWork, *_: object, **__: object):
    return (convex_piece(mesh.vertices),)


@pytest.fixture
def unmeasured(monkeypatch: pytest.MonkeyPatch) -> None:
    """Skip the collision-error measure (a second per load) where only the plumbing is tested."""
    monkeypatch.setattr(mesh_import, "measure_collision_error", lambda *_a, **_k: (0.0, 0.0))


def test_the_cache_key_holds_the_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, unmeasured: None
) -> None:
    """Other work parameters are another decomposition (another cache entry); the same ones hit
    the cache; the hang guard is no part of the key (it does not change the result)."""
    path = _wavy_cone_stl(tmp_path)
    data = path.read_bytes()
    other = SMALL_WORK._replace(max_hulls=8)
    assert cache_key(data, 1.0, SMALL_WORK) == cache_key(data, 1.0, SMALL_WORK)
    assert cache_key(data, 1.0, SMALL_WORK) != cache_key(data, 1.0, other)
    assert cache_key(data, 1.0, SMALL_WORK) != cache_key(data, 1e-3, SMALL_WORK)
    calls: list[DecompositionWork] = []

    def counting(mesh, work, *args, **kwargs):
        calls.append(work)
        return _hull_only(mesh, work)

    monkeypatch.setattr(mesh_import, "_decompose", counting)
    cache = tmp_path / "cache"
    load_mesh_workpiece(path, work=SMALL_WORK, cache_dir=cache)
    load_mesh_workpiece(path, work=other, cache_dir=cache)
    again = load_mesh_workpiece(path, work=SMALL_WORK, time_budget_s=5.0, cache_dir=cache)
    assert calls == [SMALL_WORK, other]
    assert "cached" in again.description
    assert len(list(cache.glob("*.npz"))) == 2


def test_a_crash_is_an_error_not_the_hull(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(mesh_import, "_VHACD_CHILD", "raise SystemExit('V-HACD blew up')")
    with pytest.raises(mesh_import.MeshImportError, match=r"failed \(exit 1: V-HACD blew up\)"):
        load_mesh_workpiece(_wavy_cone_stl(tmp_path), cache_dir=tmp_path / "c")


def test_progress_bar_on_request(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    unmeasured: None,
) -> None:
    """progress=True draws a bar on stderr while the decomposition runs (a stand-in V-HACD that
    takes a second and returns one tetrahedron)."""
    monkeypatch.setattr(
        mesh_import,
        "_VHACD_CHILD",
        "import sys, time, numpy as np; time.sleep(1.0); "
        "np.savez(sys.argv[2], hull0=np.array([[0,0,0],[.05,0,0],[0,.05,0],[0,0,.01]], float))",
    )
    wp = load_mesh_workpiece(
        _wavy_cone_stl(tmp_path), work=SMALL_WORK, cache_dir=tmp_path / "c", progress=True
    )
    assert len(wp.collision_pieces) == 1
    assert "wavy_cone.stl: convex decomposition (V-HACD, 50k voxels, ≤ 16 hulls)" in (
        capsys.readouterr().err
    )


def test_work_parameters_of_a_preset(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, unmeasured: None
) -> None:
    """`decomposition_resolution` and `decomposition_max_hulls` reach the decomposition; bad
    values are refused naming the field; `decomposition_max_hulls = 1` is the convex hull."""
    monkeypatch.setattr(mesh_import, "_decompose", _hull_only)
    path = _wavy_cone_stl(tmp_path)
    monkeypatch.setattr(mesh_import, "default_cache_dir", lambda: tmp_path / "cache")
    wp = resolve_workpiece(
        str(path), {"decomposition_resolution": 50_000, "decomposition_max_hulls": 16}
    )
    assert "50k voxels, ≤ 16 hulls" in wp.description
    hull = resolve_workpiece(str(path), {"decomposition_max_hulls": 1})
    assert len(hull.collision_pieces) == 1 and "convex hull" in hull.description
    for bad in (
        {"decomposition_max_hulls": 0},
        {"decomposition_max_hulls": 2.5},
        {"decomposition_resolution": 100},
        {"decomposition_resolution": True},
        {"decomposition_budget_s": 0.0},
    ):
        (key,) = bad
        with pytest.raises(WorkpieceError, match=rf"cell.workpiece_params.{key}"):
            resolve_workpiece(str(path), bad)
