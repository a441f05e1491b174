"""Issue 14: any contour a user brings.

Exact collision for extrusions (partition, prisms, detection in an imported STL), the collision
error map and the refusal of a run whose path lies where it is too large, the blocked tool and
the open contour, the curvature estimate, and a small seeded sample of the generality suite
(`benchmarks/bench_generality.py` runs the full sweep). Runs are real MuJoCo runs, shortened.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from scenes.collision import measure_collision_error
from scenes.collision_map import collision_error_map, error_colours
from scenes.extrusion import (
    clean_outline,
    convex_partition,
    extruded_mesh,
    find_extrusion,
    prism_pieces,
    signed_area,
)
from scenes.families import min_radius_m
from scenes.mesh_import import DecompositionWork, load_mesh_workpiece, seam_file
from scenes.workpieces import WorkpieceError, build_workpiece
from server.control.curvature import CurvatureEstimator
from server.control.stall import HOLD_S, StallDetector
from server.session.generality import Case, generality_preset, meets_figures, run_case
from server.session.runner import run_preset
from server.session.setup import prepare
from server.session.telemetry import tool_points_in_workpiece
from task_library.schema import Preset
from task_library.storage import PresetError

ROOT = Path(__file__).resolve().parents[1]


def _star_outline(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    k = int(rng.integers(3, 8))
    a = float(rng.uniform(0.05, 0.3))
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    r = 0.1 * (1 + a * np.cos(k * th + rng.uniform(0, 6)))
    return np.column_stack([r * np.cos(th), r * np.sin(th)])


# --- item 1: exact prisms for extrusions -------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_convex_partition_covers_the_outline_with_convex_pieces(seed):
    xy = clean_outline(_star_outline(np.random.default_rng(seed)))
    parts = convex_partition(xy)
    for p in parts:  # every piece convex (left turns only, within the straightness tolerance)
        q = xy[p]
        a, b, c = q, np.roll(q, -1, axis=0), np.roll(q, -2, axis=0)
        cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (
            c[:, 0] - a[:, 0]
        )
        assert cross.min() > -1e-12
    assert sum(signed_area(xy[p]) for p in parts) == pytest.approx(signed_area(xy), rel=1e-12)
    assert len(parts) < len(xy) / 2  # merged, not left as triangles


def test_extruded_star_collides_exactly():
    xy = _star_outline(np.random.default_rng(7))
    mesh, pieces = extruded_mesh(xy, 0.0, 0.03), prism_pieces(xy, 0.0, 0.03)
    assert mesh.is_watertight and len(pieces) > 1
    err_max, _ = measure_collision_error(mesh, pieces)
    assert err_max <= 1e-5  # ≤ 0.01 mm


@pytest.mark.parametrize("sagitta_mm", [0.1, 1.0])
def test_a_coarsened_ellipse_collides_off_by_its_sagitta_with_mesh_and_seam_exact(sagitta_mm):
    """The collision model of `bench_collision_bound.py`: chords inside the outline by the
    sagitta asked for at most (measured: within 5 % of it), nothing else changed."""
    exact = build_workpiece("ellipse", seed=1)
    coarse = build_workpiece("ellipse", seed=1, collision_sagitta_m=sagitta_mm / 1000.0)
    np.testing.assert_array_equal(coarse.mesh.vertices, exact.mesh.vertices)
    np.testing.assert_array_equal(coarse.seam.points_m, exact.seam.points_m)
    err_max, _ = measure_collision_error(coarse.mesh, coarse.collision_pieces)
    assert 0.95 * sagitta_mm <= err_max * 1000.0 <= sagitta_mm * 1.0001
    assert coarse.collision_error_max_m == pytest.approx(sagitta_mm / 1000.0)
    with pytest.raises(WorkpieceError, match="collision_sagitta_m"):
        build_workpiece("ellipse", collision_sagitta_m=-0.001)


def test_the_ring_with_a_hole_is_exact_prisms_with_its_hole():
    wp = build_workpiece("holed_ring", seed=0)
    assert wp.mesh.is_watertight and len(wp.collision_pieces) > 1
    err_max, _ = measure_collision_error(wp.mesh, wp.collision_pieces)
    assert err_max <= 1e-5  # ≤ 0.01 mm: exact

    # the hole is a hole: the centre of the ring is in no piece, a point of the wall is in one
    def inside(piece: trimesh.Trimesh, point: np.ndarray) -> bool:  # a convex piece
        return bool(np.all(np.einsum("ij,ij->i", point - piece.triangles_center,
                                     piece.face_normals) < 0.0))  # fmt: skip

    centre = np.array([0.0, 0.0, 0.03])
    assert not any(inside(p, centre) for p in wp.collision_pieces)
    wall = np.array([wp.mesh.bounds[1, 0] - 0.005, 0.0, 0.03])
    assert sum(inside(p, wall) for p in wp.collision_pieces) == 1
    side = build_workpiece("holed_ring_on_side", seed=0)
    assert side.mesh.bounds[1, 1] - side.mesh.bounds[0, 1] == pytest.approx(0.06)  # axis +y


def test_imported_extrusion_along_any_axis_becomes_exact_prisms(tmp_path):
    wp = build_workpiece("wall", seed=2)
    turned = wp.mesh.copy()  # extruded along x in the file
    turned.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    path = tmp_path / "wall_x.stl"
    turned.export(path)
    imported = load_mesh_workpiece(path, cache_dir=tmp_path / "cache")
    assert "extrusion along x" in imported.description
    assert imported.collision_error_max_m <= 1e-5
    assert len(imported.collision_pieces) == len(wp.collision_pieces)


def test_a_mesh_that_is_not_an_extrusion_is_not_taken_for_one():
    wp = build_workpiece("wall", seed=0)
    v = wp.mesh.vertices.copy()
    top = v[:, 2] > wp.mesh.bounds[1, 2] - 1e-9
    v[top, 2] += 0.05 * (v[top, 1] + 0.15)  # a sloped top: the cross-section changes
    assert find_extrusion(wp.mesh) is not None
    assert find_extrusion(trimesh.Trimesh(v, wp.mesh.faces, process=False)) is None


def _sloped_star_stl(tmp_path: Path) -> Path:
    wp = build_workpiece("star", seed=0)
    v = wp.mesh.vertices.copy()
    top = v[:, 2] > wp.mesh.bounds[1, 2] - 1e-9
    v[top, 2] += 0.1 * (v[top, 0] + 0.1)
    path = tmp_path / "star_sloped.stl"
    trimesh.Trimesh(v, wp.mesh.faces, process=False).export(path)
    return path


@pytest.mark.slow  # a closed-loop run or a decomposition
def test_run_refused_where_the_collision_error_on_its_path_exceeds_the_bound(tmp_path):
    """A non-extrusion taken as its convex hull (`decomposition_max_hulls = 1`), which bridges
    the star's valleys: the run is refused before it starts, with the number."""
    d = generality_preset(Case("star", 0, 20.0))
    d["cell"]["workpiece"] = str(_sloped_star_stl(tmp_path))
    d["cell"]["workpiece_params"] = {"decomposition_max_hulls": 1}
    preset = Preset.model_validate(d)
    prepare(preset)  # the part loads (and can be looked at) ...
    with pytest.raises(PresetError) as err:  # ... but the run does not start
        run_preset(preset)
    msg = str(err.value)
    assert msg.startswith("cell.workpiece: the collision surface of 'star_sloped' is ")
    worst_mm = float(msg.split(" is ")[1].split(" mm")[0])
    assert worst_mm > 2.5 and "the bound is what tracking tolerates, 0.10 mm" in msg


def test_unknown_mesh_parameter_names_the_field(tmp_path):
    d = generality_preset(Case("star", 0, 20.0))
    d["cell"]["workpiece"] = str(_sloped_star_stl(tmp_path))
    d["cell"]["workpiece_params"] = {"seed": 3}
    with pytest.raises(
        PresetError, match=r"cell.workpiece_params: seed not accepted.*decomposition_budget_s"
    ):
        prepare(Preset.model_validate(d))


@pytest.mark.slow  # a closed-loop run or a decomposition
def test_collision_error_map_shows_where_the_hull_bridges(tmp_path):
    hull_only = load_mesh_workpiece(  # the convex hull, asked for by the work (one hull)
        _sloped_star_stl(tmp_path), work=DecompositionWork(max_hulls=1), cache_dir=tmp_path / "c"
    )
    emap = collision_error_map(hull_only)
    assert emap.max_m > 2.5e-3 and np.median(emap.error_m) < 1e-4  # valleys only
    rgb = error_colours(emap.error_m)
    assert (rgb[emap.error_m > 2.5e-3] == (220, 30, 30)).all()
    assert (rgb[emap.error_m < 1e-7] == (120, 190, 120)).all()  # exact: green


@pytest.mark.slow  # a closed-loop run or a decomposition
def test_scenes_show_prints_the_collision_error_map(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "server.cli", "scenes", "show", "star", "--param", "seed=1",
         "--map", str(tmp_path / "map.ply")],
        capture_output=True, text=True, cwd=ROOT, timeout=120, check=True,
    ).stdout  # fmt: skip
    assert "collision error map" in out and "≤ 0.01 mm 100.0%" in out
    assert trimesh.load(tmp_path / "map.ply").visual.vertex_colors.shape[1] == 4


# --- item 3: blocked and open contours ---------------------------------------------------


def test_stall_detector_holds_then_blocks_only_with_the_force_risen():
    dt = 0.004
    det = StallDetector(dt, force_setpoint_n=20.0, max_force_n=60.0)
    for k in range(30):  # moving at the commanded 20 mm/s
        st = det.update([0.02 * k * dt, 0.0, 0.0], 0.02, 20.0)
    assert not st.stalled and st.speed_m_s == pytest.approx(0.02)
    p = [0.02 * 30 * dt, 0.0, 0.0]
    states = [det.update(p, 0.02, 25.0) for _ in range(60)]  # stopped, force only a little up
    assert states[-1].stalled and not any(s.blocked for s in states)
    n_hold = math.ceil(HOLD_S / dt)
    states = [det.update(p, 0.02, 40.0) for _ in range(n_hold + 1)]
    assert states[-1].blocked


def _short_wall(v: float, **wall: float) -> dict:
    return generality_preset(Case("wall", 1, v), **wall)


@pytest.mark.slow  # a closed-loop run or a decomposition
def test_blocked_tool_ends_blocked_with_the_frame_held():
    """The wall's far end carries a block: the ball runs into it. The move ends `blocked`
    before the force limit, and the frame does not turn while the ball stands."""
    d = _short_wall(50.0, length_m=0.14, end_block_m=0.015)
    d["moves"][1]["stop"] = {"distance_mm": 300.0}  # further than the block: it must be met
    metrics, session = run_preset(Preset.model_validate(d))
    track = metrics["moves"][1]
    assert metrics["outcome"] == "blocked" and track["outcome"] == "blocked", metrics["moves"]
    tel = session.telemetry
    k = tel["move_index"].astype(int) == 1
    force = np.linalg.norm(tel["wrench_task"][k][:, :3], axis=1)
    assert force.max() < d["moves"][1].get("limits", {}).get("max_force_n", 60.0)
    # the last 0.1 s: the ball stands at the block and the frame stays as it was
    R = tel["task_R_world"][k].reshape(-1, 3, 3)[-25:]
    turn = np.degrees(np.arccos(np.clip((np.einsum("nij,ij->n", R, R[-1]) - 1) / 2, -1, 1)))
    assert turn.max() < 0.1


@pytest.mark.slow  # a closed-loop run or a decomposition
def test_open_wall_ends_completed_when_contact_is_lost():
    """`stop = {contact_lost = true}` ends the move `completed` where contact is lost. The wall
    is a block: the tracker follows its face, round the 90° corner at its far end (y = +65 mm,
    a ball radius beyond the face's end) and along the back, and loses contact off the block's
    last corner — an open contour that continues round a corner is followed round it (a taught
    `distance_mm` ends it at the face's end, as the generality suite does)."""
    d = _short_wall(50.0, length_m=0.12)
    d["moves"][1]["stop"] = {"contact_lost": True}
    metrics, session = run_preset(Preset.model_validate(d))
    assert metrics["outcome"] == "completed", metrics["moves"]
    assert metrics["moves"][1]["reason"] == "contact lost"
    assert metrics["tracking"]["coverage"] >= 0.99
    tel = session.telemetry
    pts = tool_points_in_workpiece(tel, tel["move_index"].astype(int) == 1)
    assert pts[:, 1].max() > 0.06 + 0.004  # on the end face
    assert pts[-1, 0] > 0.02  # lost off the back, at x = 30 mm (the face: x ≤ 11 mm)


# --- item 2: the curvature estimate ------------------------------------------------------


@pytest.mark.parametrize("radius_m", [0.03, 0.1])
def test_curvature_estimate_converges_on_a_circle(radius_m):
    """Headings measured as a chord over c would (tangent c/2 back), with 0.02 mm noise."""
    chord, ds = 0.0015, 0.02 * 0.004
    est = CurvatureEstimator(chord)
    rng = np.random.default_rng(0)
    s = 0.0
    for _ in range(int(0.05 / ds)):  # 50 mm of travel
        s += ds
        theta = (s - chord / 2) / radius_m + rng.normal(0, math.sqrt(2) * 2e-5 / chord)
        est.update(theta, ds)
    # the filter's own noise at its 6 mm smoothing length: σ_κ ≈ √(R / L³) ≈ 0.4 /m; 3σ
    assert est.curvature_per_m == pytest.approx(1 / radius_m, abs=1.2)


def test_curvature_estimate_follows_a_clothoid():
    chord, ds = 0.0015, 0.05 * 0.004
    est = CurvatureEstimator(chord)
    kp = 200.0  # κ = kp·s [1/m²]: from straight to r = 25 mm over 0.2 m
    s = 0.0
    for _ in range(int(0.2 / ds)):
        s += ds
        sm = s - chord / 2
        est.update(0.5 * kp * sm * sm, ds)
    assert est.curvature_per_m == pytest.approx(kp * s, rel=0.02)
    assert est.x[2] == pytest.approx(kp, rel=0.05)


# --- item 4: a seeded sample of the generality suite -------------------------------------

# Two families over 120 mm each (the rings and the full loops are the benchmark's: a ring over
# its first 120 mm carries the start transient, 2.4° RMS on seed 1, 1.7° over its whole loop).
SAMPLE = [("star", 1, 50.0), ("ellipse", 0, 50.0)]


@pytest.mark.slow  # a closed-loop run or a decomposition
@pytest.mark.parametrize(("family", "seed", "speed"), SAMPLE)
def test_generality_sample_meets_the_figures_over_a_stretch(family, seed, speed, monkeypatch):
    """The suite's presets over 120 mm of their contour (coverage is the benchmark's: a
    stretch covers only part of the seam)."""
    import server.session.generality as gen

    original = gen.generality_preset

    def stretch(case, **kw):
        d = original(case, **kw)
        d["moves"][1]["stop"] = {"distance_mm": 120.0}
        return d

    monkeypatch.setattr(gen, "generality_preset", stretch)
    row = run_case(Case(family, seed, speed))
    assert row["min_radius_mm"] >= 25.0
    assert meets_figures({**row, "coverage": 1.0}), row


@pytest.mark.slow  # a closed-loop run or a decomposition
def test_imported_wall_tracks_end_to_end(tmp_path):
    """A steep wavy wall exported as STL (with its seam beside it) and imported as a user
    would: exact prisms, and the whole face tracked."""
    case = Case("wall", 1, 50.0)
    wp = build_workpiece("wall", seed=1)
    stl = tmp_path / "wall.stl"
    wp.mesh.export(stl)
    seam_file(stl).write_text(json.dumps({
        "points": wp.seam.points_m.tolist(), "normals": wp.seam.normals.tolist(), "closed": False
    }))  # fmt: skip
    d = generality_preset(case)
    lo, hi = wp.mesh.bounds  # the import puts the origin at the bottom face's centre
    shift_mm = -np.array([*(0.5 * (lo[:2] + hi[:2])), lo[2]]) * 1000.0
    d["start"]["tool_in_workpiece"]["xyz_mm"] = (
        np.array(d["start"]["tool_in_workpiece"]["xyz_mm"]) + shift_mm
    ).tolist()
    d["cell"]["workpiece"] = str(stl)
    d["cell"]["workpiece_params"] = {}
    metrics, session = run_preset(Preset.model_validate(d))
    assert "exact convex prisms" in session.run.workpiece.description
    assert min_radius_m(session.run.workpiece.seam) >= 0.025
    tr = metrics["tracking"]
    assert metrics["outcome"] == "completed" and tr["coverage"] >= 0.99, metrics["moves"]
    assert tr["force_error_rms_n"] <= 0.05 * 20.0
    assert tr["orientation_error_rms_deg"] <= 2.0 and tr["orientation_error_max_deg"] <= 6.0
