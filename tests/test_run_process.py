"""The process around a run (issue 30 item 2): what `duet run` does besides the loop.

- a bad preset name, file or override fails before anything heavy is imported (no MuJoCo,
  numba, pinocchio or trimesh in the process: checked in a fresh interpreter);
- a payload identified before a run is stored per cell and tool and what it depends on, and a
  later run reuses it bit for bit (the routine is deterministic per seed); `--identify` redoes it;
- the metrics' nearest-seam-point search gives exactly the brute force's indices and distances;
- telemetry.csv is the same text as one `f"{x:.6g}"` per value through `csv.writer`.

Timing is not tested here: `benchmarks/bench_control.py` prints the run end to end beside its loop.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("mujoco", "numba", "pinocchio", "trimesh", "matplotlib", "scipy")

_PROBE = r"""
import json, sys
from server.cli import main
code = main(sys.argv[2:])
heavy = sorted({m.partition(".")[0] for m in sys.modules} & set(json.loads(sys.argv[1])))
print(json.dumps({"code": code, "heavy": heavy}))
"""


def _probe(argv: list[str], tmp_path: Path) -> tuple[dict, str]:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(HEAVY), *argv],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


@pytest.mark.parametrize(
    "kind", ["unknown name", "missing file", "invalid file", "bad override", "unknown field"]
)
def test_a_bad_preset_fails_before_anything_heavy_is_imported(tmp_path, kind):
    bad = tmp_path / "bad.toml"
    bad.write_text("this is = not [ toml", encoding="utf-8")
    argv = {
        "unknown name": ["run", "no_such_preset"],
        "missing file": ["run", str(tmp_path / "missing.toml")],
        "invalid file": ["run", str(bad)],
        "bad override": ["run", "disc_single", "--set", "cell.seed=not-a-number"],
        "unknown field": ["run", "disc_single", "--set", "cell.no_such_field=1"],
    }[kind]
    out, err = _probe([*argv, "--out", str(tmp_path / "out"), "--quiet"], tmp_path)
    assert out["code"] == 2
    assert err.startswith("error: ")
    assert out["heavy"] == [], f"imported before failing: {out['heavy']}"
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["compare", "disc_single", "no_such_preset"],
        ["compare", "disc_single", "ring_3d_dual", "--set-b", "cell.seed=x"],
        ["identify", "no_such_preset"],
    ],
)
def test_compare_and_identify_fail_on_a_bad_preset_before_anything_heavy(tmp_path, argv):
    out, err = _probe([*argv, "--out", str(tmp_path / "out")], tmp_path)
    assert out["code"] == 2 and err.startswith("error: ")
    assert out["heavy"] == [], f"imported before failing: {out['heavy']}"


def test_nearest_points_are_exactly_the_brute_forces(rng):
    from server.session.metrics import nearest_points

    th = np.linspace(0.0, 2.0 * np.pi, 700, endpoint=False)
    P = np.c_[0.04 * np.cos(th), 0.04 * np.sin(th), 0.001 * np.sin(3 * th)]
    P = np.vstack([P, P[:20]])  # duplicated points: ties broken by the lower index
    X = P[rng.integers(0, len(P), 3000)] * 1.02 + rng.normal(scale=2e-4, size=(3000, 3))
    X[:7] = 0.0  # the centre: hundreds of seam points at almost the same distance
    X[7:9] = P[:2]  # on a seam point (distance 0)
    X[9, 0], X[10, 1], X[11, 2] = np.nan, np.inf, -np.inf  # not finite: as the brute force
    with np.errstate(invalid="ignore"):
        d = np.linalg.norm(X[:, None, :] - P[None, :, :], axis=2)
        idx, dist = nearest_points(P, X)
    want = np.argmin(d, axis=1)
    np.testing.assert_array_equal(idx, want)
    np.testing.assert_array_equal(dist, d[np.arange(len(X)), want])  # NaN where NaN
    assert nearest_points(P, np.zeros((0, 3)))[0].shape == (0,)


def test_telemetry_csv_is_the_same_text_as_csv_writer_of_each_value(tmp_path, rng):
    from server.session.telemetry import COLUMNS, Telemetry

    tel = Telemetry()
    for _ in range(300):
        row = tel.next_row()
        row[:] = rng.normal(size=row.shape) * 10.0 ** rng.integers(-9, 9, size=row.shape)
    tel._data[0, :5] = [np.nan, np.inf, -np.inf, -0.0, 0.0]
    tel.write_csv(tmp_path / "t.csv")
    header = []
    for k, w in COLUMNS.items():
        header += [k] if w == 1 else [f"{k}_{i}" for i in range(w)]
    with open(tmp_path / "ref.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in tel._data[: tel.n]:
            w.writerow([f"{x:.6g}" for x in r])
    assert (tmp_path / "t.csv").read_bytes() == (tmp_path / "ref.csv").read_bytes()


@pytest.mark.slow
def test_a_payload_identified_before_a_run_is_stored_and_reused_bit_for_bit(monkeypatch):
    from server.session import identification as ident
    from server.session import setup
    from server.session.plant_config import cell_config, resolve_workpiece
    from task_library.overrides import apply_overrides
    from task_library.storage import load

    preset = load("disc_single")
    assert preset.cell.payload_model == "identified" and not preset.cell.ideal
    wp = resolve_workpiece(preset)
    cell = setup.MujocoCell(cell_config(preset, wp))
    monkeypatch.setattr(setup, "_IDENTIFIED", {})
    fresh, how = setup.controller_payload(preset, cell)
    assert how.startswith("identified before the run")
    key = ident.run_payload_key(preset, wp)
    stored, _ = ident.load_run_payload(key)
    assert stored[0] == fresh[0] and np.array_equal(stored[1], fresh[1])  # exact, not close

    calls = []
    monkeypatch.setattr(setup, "_IDENTIFIED", {})  # a new process: only the file is left
    real = ident.identify
    monkeypatch.setattr(ident, "identify", lambda *a, **k: calls.append(1) or real(*a, **k))
    reused, how = setup.controller_payload(preset, cell)
    assert calls == [] and "earlier run" in how
    assert reused[0] == fresh[0] and np.array_equal(reused[1], fresh[1])

    again, how = setup.controller_payload(preset, cell, identify=True)  # duet run --identify
    assert calls == [1] and how == "identified before the run"
    assert again[0] == fresh[0] and np.array_equal(again[1], fresh[1])  # deterministic per seed

    # what the identification depends on is in the key: another seed is another identification
    other = apply_overrides(preset, ["cell.seed=7"])
    assert ident.run_payload_key(other, wp) != key
    assert ident.run_payload_key(apply_overrides(preset, ["cell.tool=burr"]), wp) != key
    assert ident.run_payload_key(preset, wp).startswith(ident.store_key(preset) + "#")


def test_a_built_in_parts_collision_error_is_kept_on_disk_exactly(tmp_path, monkeypatch):
    import scenes.collision as C
    from scenes.workpieces import build_workpiece

    monkeypatch.setattr(C, "collision_error_cache_dir", lambda: tmp_path)
    wp = build_workpiece("rounded_polygon", thickness_m=0.031)  # its own: not memoised
    files = list(tmp_path.glob("*.json"))
    assert len(files) == 1
    fresh = C.measure_collision_error(wp.mesh, wp.collision_pieces)
    assert C.cached_collision_error(wp.mesh, wp.collision_pieces) == fresh  # exact
    files[0].write_text("{not json", encoding="utf-8")  # a torn or foreign file: measured again
    assert C.cached_collision_error(wp.mesh, wp.collision_pieces) == fresh


@pytest.mark.slow
def test_a_sweep_worker_identifies_a_cell_once_for_the_variants_that_share_it(monkeypatch):
    """`run_variant` (what a Dask worker runs per variant): variants that differ in a move's
    gain share the cell and its identification; a variant of another cell is identified."""
    from server.session import identification as ident
    from server.session import setup
    from server.sweep.task import run_variant
    from task_library.storage import load

    calls = []
    real = ident.identify
    monkeypatch.setattr(ident, "identify", lambda *a, **k: calls.append(1) or real(*a, **k))
    monkeypatch.setattr(setup, "_IDENTIFIED", {})
    data = load("disc_single").model_dump(mode="json")
    short = ["moves.track.stop.closed_loop=false", "moves.track.stop.distance_mm=10",
             "moves.retract.stop.distance_mm=2"]  # fmt: skip
    gains = [[*short, f"moves.track.tracking.gain_per_s={g}"] for g in (6.0, 8.0, 10.0)]
    rows = [run_variant(data, sets, base_dir=None, out_dir=None) for sets in gains]
    assert all(r["outcome"] == "completed" for r in rows), rows
    assert calls == [1]
    run_variant(data, [*short, "cell.friction=0.2"], base_dir=None, out_dir=None)
    assert calls == [1, 1]


def test_the_store_of_identifications_before_runs_keeps_the_latest_cells(tmp_path, monkeypatch):
    from server.control.payload import PayloadEstimate
    from server.session import identification as ident

    monkeypatch.setattr(ident, "RUN_STORE_KEEP", 3)
    z = np.zeros(3)
    est = PayloadEstimate(0.7, np.array([0.001, -0.002, 0.0512345678901234]), np.zeros(6),
                          0.001, z, np.zeros(6), 0.0, 0.0, np.zeros((1, 6)), 1.0)  # fmt: skip
    res = ident.IdentificationResult(est, ((0.0, 0.0, 0.0),), None, None)
    path = tmp_path / "store.json"
    for k in "abcd":
        ident.save_run_payload(f"cell/stylus#{k}", res, path)
    ident.save_run_payload("cell/stylus#b", res, path)  # written again: the latest
    assert ident.load_run_payload("cell/stylus#a", path) is None  # the oldest, dropped
    assert list(json.loads(path.read_text())["cells"]) == [f"cell/stylus#{k}" for k in "cdb"]
    (mass, com), _ = ident.load_run_payload("cell/stylus#b", path)
    assert mass == 0.7 and np.array_equal(com, est.com_in_sensor_m)  # exact


def test_a_user_preset_by_name_finds_its_uploaded_mesh(tmp_path, monkeypatch):
    """`duet run NAME` of a user preset resolves `uploads/<file>` (what the workbench writes)
    against the preset's own folder, as the workbench does."""
    import trimesh

    from server.cli import _load_with_overrides
    from server.session.plant_config import resolve_workpiece
    from task_library.storage import load, save_user_preset

    folder = tmp_path / "presets"
    monkeypatch.setenv("DUET_USER_PRESETS", str(folder))
    (folder / "uploads").mkdir(parents=True)
    trimesh.creation.box((0.2, 0.12, 0.015)).export(folder / "uploads" / "block.stl")
    data = load("disc_single").model_dump(mode="json", exclude_none=True)
    data["name"] = "on_my_block"
    data["cell"]["workpiece"] = "uploads/block.stl"
    save_user_preset(data)
    monkeypatch.chdir(tmp_path)  # not the preset's folder
    preset, base = _load_with_overrides("on_my_block", [])
    assert base == folder
    wp = resolve_workpiece(preset, base)
    assert wp.mesh.bounds[1][0] - wp.mesh.bounds[0][0] == pytest.approx(0.2)
