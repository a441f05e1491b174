"""`duet` — the command line: scenes, presets, headless runs, comparisons, the workbench.

Exit codes: 0 success (a run whose outcome is `completed`), 1 a run that ended otherwise,
2 invalid input (the message names the field, the value and what is allowed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from server.api.options import add_api_arguments, add_token_arguments
from task_library.schema import Preset, json_schema
from task_library.storage import PresetError, base_dir_of, list_presets, load, locate, to_toml

EXIT_OK, EXIT_NOT_COMPLETED, EXIT_INVALID = 0, 1, 2


def _fail(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return EXIT_INVALID


def _load_with_overrides(name: str, sets: list[str]) -> tuple[Preset, Path | None]:
    from task_library.overrides import apply_overrides

    path, source = locate(name)
    preset = load(name)
    if sets:
        preset = apply_overrides(preset, sets)
    return preset, base_dir_of(path, source)  # a user preset's `uploads/<file>` from its folder


# --- scenes --------------------------------------------------------------------------------
def cmd_scenes(args: argparse.Namespace) -> int:
    from scenes.arms import DEFAULT_LAYOUT, TOOLS
    from scenes.workpieces import WORKPIECES, WorkpieceError, build_workpiece

    if args.name is None:
        print("scenes:\n  duet_cell  two 6R arms (tool_arm, part_arm), table with fixture")
        print("workpieces:")
        for name, fn in WORKPIECES.items():
            doc = (fn.__doc__ or "").strip().splitlines()[0] if fn.__doc__ else ""
            print(f"  {name:16s} {doc}")
        print("tools:\n  " + "\n  ".join(TOOLS))
        return EXIT_OK
    if args.name == "duet_cell":
        lay = DEFAULT_LAYOUT
        for arm in (lay.tool_arm, lay.part_arm):
            base = lay.base(arm.name)
            print(f"{arm.name}: base at {np.round(base.translation, 3).tolist()} m")
            for j in arm.joints:
                print(
                    f"  {j.name}: axis {j.axis}, limits {np.rad2deg(j.lower_rad):.0f}…"
                    f"{np.rad2deg(j.upper_rad):.0f}°, max {np.rad2deg(j.max_velocity_rad_s):.0f}°/s"
                )
        print(f"table fixture at {np.round(lay.fixture.translation, 3).tolist()} m")
        for t in TOOLS.values():
            print(
                f"tool {t.name}: tool point {t.tool_point_in_flange.xyz_m[2] * 1000:.0f} mm from the flange"
            )
        return EXIT_OK
    try:
        if Path(args.name).suffix.lower() in (".stl", ".obj", ".glb"):
            from scenes.mesh_import import load_mesh_workpiece

            wp = load_mesh_workpiece(args.name, scale=args.scale)
        else:
            wp = build_workpiece(args.name, **_scene_params(args.param))
    except (WorkpieceError, ValueError) as e:
        return _fail(str(e))
    lo, hi = wp.mesh.bounds
    print(f"workpiece {wp.name}: {wp.description}")
    print(
        f"  size {np.round((hi - lo) * 1000, 1).tolist()} mm, {len(wp.collision_pieces)} collision pieces"
    )
    print(f"  collision surface within {wp.collision_error_max_m * 1000:.3f} mm of the mesh")
    if wp.seam is not None:
        kind = "closed" if wp.seam.closed else "open"
        print(
            f"  seam: {kind}, {len(wp.seam.points_m)} points, length {wp.seam.length_m * 1000:.1f} mm"
        )
    _print_collision_map(wp, args.map)
    return EXIT_OK


def _scene_params(pairs: list[str]) -> dict[str, float | int]:
    out: dict[str, float | int] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise ValueError(f"--param {pair!r}: expected key=value")
        out[key] = int(value) if value.lstrip("-").isdigit() else float(value)
    return out


def _print_collision_map(wp, map_path: str | None) -> None:
    """The collision error map in numbers (and as a coloured PLY with --map)."""
    from scenes.collision import TRACKING_COLLISION_ERROR_M
    from scenes.collision_map import COLOUR_FULL_SCALE_M, collision_error_map, error_colours

    emap = collision_error_map(wp)
    e_mm = emap.error_m * 1e3
    bands = (0.01, 0.1, 1.0, COLOUR_FULL_SCALE_M * 1e3)
    shares = ", ".join(f"≤ {b:g} mm {np.mean(e_mm <= b):.1%}" for b in bands)
    k = int(np.argmax(e_mm))
    print(f"  collision error map ({len(e_mm)} surface points): {shares}")
    print(
        f"    worst {e_mm[k]:.3f} mm at {np.round(emap.vertices_m[k] * 1e3, 1).tolist()} mm; "
        f"a run whose path lies where it exceeds {TRACKING_COLLISION_ERROR_M * 1e3:.2f} mm "
        "(what tracking tolerates; at most half the tip radius) is refused"
    )
    if map_path:
        import trimesh

        mesh = trimesh.Trimesh(emap.vertices_m, emap.faces, process=False)
        mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=error_colours(emap.error_m))
        mesh.export(map_path)
        print(f"    map written to {map_path} (vertex colours: green exact → red ≥ 2.5 mm)")


# --- presets -------------------------------------------------------------------------------
def cmd_presets(args: argparse.Namespace) -> int:
    if args.action == "list":
        for e in list_presets():
            print(f"{e.name:24s} {e.source:8s} {e.description}")
        return EXIT_OK
    if args.action == "schema":
        print(json.dumps(json_schema(), indent=2))
        return EXIT_OK
    if not args.name:
        return _fail(f"duet presets {args.action} needs a preset name or path")
    try:
        preset = load(args.name)
    except PresetError as e:
        return _fail(str(e))
    if args.action == "show":
        print(to_toml(preset), end="")
    else:
        print(
            f"{args.name}: valid (schema version {preset.schema_version}, {len(preset.moves)} moves)"
        )
    return EXIT_OK


# --- run -----------------------------------------------------------------------------------
def _progress_bar(label: str):
    from tqdm import tqdm

    bar = tqdm(total=1000, desc=label, unit="‰", leave=True, file=sys.stderr,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}")  # fmt: skip

    def update(frac: float) -> None:
        bar.n = int(frac * 1000)
        bar.refresh()
        if frac >= 1.0:
            bar.close()

    return update


def _summary(m: dict) -> str:
    tr = m.get("tracking", {})
    parts = [
        f"outcome {m['outcome']}",
        f"sim {m['sim_time_s']:.1f} s",
        f"RTF {m['realtime_factor'] or 0:.1f}",
    ]
    if "coverage" in tr:
        parts.append(f"coverage {tr['coverage']:.3f}")
    if tr.get("stretch"):  # an open pass: of the stretch it was taught
        st = tr["stretch"]
        parts.append(f"taught stretch {st['length_mm']:.0f} mm: coverage {st['coverage']:.3f}")
    if "force_error_rms_n" in tr:
        parts.append(f"force RMS {tr['force_error_rms_n']:.2f} N")
    if "orientation_error_rms_deg" in tr:
        parts.append(
            f"orientation RMS / max {tr['orientation_error_rms_deg']:.2f}° / "
            f"{tr['orientation_error_max_deg']:.2f}°"
        )
    return ", ".join(parts)


# --- a real cell (--cell ros2) -------------------------------------------------------------
def _uses_ros2(args: argparse.Namespace) -> bool:
    return args.command == "plant" or getattr(args, "cell", "sim") == "ros2"


def _ros2_cell(args: argparse.Namespace, control_period_ms: float | None = None):
    """The robot's cell of `--cell ros2` (connected: joint names, wrench frame checked), or
    None for the simulated cell. Raises CellFileError / Ros2CellError (exit 2)."""
    if getattr(args, "cell", "sim") != "ros2":
        return None
    from server.ros2.cell_file import CellFileError, load_cell_file
    from server.ros2.ros2_cell import Ros2Cell

    cfg = load_cell_file(args.cell_file)
    if control_period_ms is not None and abs(cfg.control_period_ms - control_period_ms) > 1e-9:
        raise CellFileError(
            f"control_period_ms: the cell file says {cfg.control_period_ms:g} ms, the preset's "
            f"cell.control_period_ms is {control_period_ms:g} ms"
        )
    print(f"connecting to the cell over ROS 2 ({args.cell_file or 'Duet plant cell file'}) …")
    return Ros2Cell(cfg)


def _ros2_errors() -> tuple[type[Exception], ...]:
    from server.ros2.cell_file import CellFileError
    from server.ros2.ros2_cell import Ros2CellError

    return (CellFileError, Ros2CellError)


def _link_lost(e: Exception) -> bool:
    """A routine (calibration, identification) whose link to the robot broke: said, True."""
    from server.cell.robot_cell import CellLinkLost

    if isinstance(e, CellLinkLost):
        print(f"error: link_lost: {e} (zero velocity published)", file=sys.stderr)
        return True
    return False


def _write_ros2_record(cell, session, out: Path) -> None:
    """Beside a run over ROS 2: the telemetry at full precision (telemetry.npy, `COLUMNS` order)
    and the link's record (ros2.json), which `server.ros2.scoring` joins with the plant's truth."""
    from server.ros2.scoring import session_record
    from server.session.telemetry import COLUMNS

    tel = session.telemetry
    np.save(out / "telemetry.npy", np.hstack([tel.cols[k][: tel.n] for k in COLUMNS]))
    doc = session_record(session, cell)
    (out / "ros2.json").write_text(json.dumps(doc, indent=2), encoding="utf-8")


def _check_lines(preset: Preset, base: Path | None):
    """The check before Run (`precheck.check_preset`: the start, the forces and gains, and the
    dry run along the part): (its `TaskCheck`, the dry run's one-line figures or "", the dry
    run's first failure or None)."""
    from server.session.precheck import check_preset

    found = check_preset(preset, base)
    d = found.dry_run
    figures = ""
    if d is not None:
        figures = (
            f"dry run: {len(d.travel_m)} samples along {d.pass_length_m * 1e3:.0f} mm "
            f"in {d.elapsed_s:.3f} s" + (f" ({'; '.join(d.notes)})" if d.notes else "")
        )
        arms = {k: v for k, v in d.clearance_m.items() if k != "tool_to_workpiece" and len(v)}
        if arms:  # the closest the arms come (to each other, the part, the table)
            kind = min(arms, key=lambda k: float(arms[k].min()))
            i = int(np.argmin(arms[kind]))
            figures += (
                f"; closest: {kind.replace('_', ' ')} {arms[kind][i] * 1e3:.1f} mm at "
                f"{d.travel_m[i] * 1e3:.0f} mm"
                + (" (or more: the contact margin)" if arms[kind][i] >= 0.05 - 1e-9 else "")
            )
        if d.first is not None:
            f = d.first
            figures += (
                f"; fails at sample {f.index}, {f.travel_m * 1e3:.0f} mm in, at "
                f"{np.round(f.point_wp_m * 1e3, 1).tolist()} mm (workpiece frame): "
                f"{f.check} {f.value:.4g} against {f.limit:.4g}"
            )
    return found, figures, (None if d is None else d.first)


def cmd_check(args: argparse.Namespace) -> int:
    """The check before Run, headless: each problem in one line; 1 when Run would refuse. The
    figures of the dry run and the fixes it offers go to stderr."""
    try:
        preset, base = _load_with_overrides(args.preset, args.set or [])
    except PresetError as e:
        return _fail(str(e))
    check, figures, failure = _check_lines(preset, base)
    if check.invalid:  # the preset itself (its part, a start inside it): as `duet run` says it
        return _fail(check.problems[0])
    found = check.problems
    for line in found:
        print(line)
    if figures:
        print(figures, file=sys.stderr)
    if failure is not None:
        from server.session.fixes import offer_fixes

        for fix in offer_fixes(preset, failure, base):
            sets = " ".join(f"--set '{o}'" for o in fix.overrides)
            print(f"fix offered: {fix.label} — duet run {args.preset} {sets}", file=sys.stderr)
    if found:
        return EXIT_NOT_COMPLETED
    print(f"{preset.name}: ✓ checked (Run would start)")
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    # the preset is read and validated before anything heavy is imported (MuJoCo, numba,
    # pinocchio, trimesh: ~1.5 s): a bad name, file or override fails in a fraction of that
    try:
        preset, base = _load_with_overrides(args.preset, args.set or [])
    except PresetError as e:
        return _fail(str(e))
    if not args.anyway:  # Run refuses what the check before Run flags, with the same lines
        check, _figures, _failure = _check_lines(preset, base)
        if check.invalid:
            return _fail(check.problems[0])
        found = check.problems
        if found:
            print("refused: the check before Run found (duet run --anyway runs it all the same):",
                  file=sys.stderr)  # fmt: skip
            for line in found:
                print(line, file=sys.stderr)
            return EXIT_NOT_COMPLETED
    from server.session.runner import run_preset, write_metrics, write_rest

    cell = None
    out = Path(args.out) if args.out else Path("runs") / preset.name
    try:
        cell = _ros2_cell(args, preset.cell.control_period_ms)
        metrics, session = run_preset(
            preset,
            None,
            base_dir=base,
            progress=None if args.quiet else _progress_bar(preset.name),
            cell=cell,
            identify=args.identify,
        )
        if cell is not None:
            cell.close()  # zeros published and acknowledged: every command counted
            out.mkdir(parents=True, exist_ok=True)
            _write_ros2_record(cell, session, out)
    except PresetError as e:
        return _fail(str(e))
    except Exception as e:
        if args.cell != "ros2" or not isinstance(e, _ros2_errors()):
            raise
        return _fail(str(e))
    finally:
        if cell is not None:
            cell.close()  # zeros published, the node gone
    # metrics first and the result said; the telemetry file and the report after it
    write_metrics(metrics, out)
    for note in session.run.notes:  # e.g. which part-arm base pose the controller used
        print(note)
    print(_summary(metrics))
    if metrics["moves"]:
        last = metrics["moves"][-1]
        print(f"last move {last['name']!r}: {last['outcome']} ({metrics.get('reason', '')})")
    sys.stdout.flush()
    write_rest(session, metrics, out)
    print(f"wrote {out}/metrics.json, telemetry.csv, report.html")
    return EXIT_OK if metrics["completed"] else EXIT_NOT_COMPLETED


def cmd_compare(args: argparse.Namespace) -> int:
    try:  # both presets validated before the simulation is imported (as `duet run`)
        a, base_a = _load_with_overrides(args.a, (args.set or []) + (args.set_a or []))
        b, base_b = _load_with_overrides(args.b, (args.set or []) + (args.set_b or []))
    except PresetError as e:
        return _fail(str(e))
    from server.session.compare import compare_presets

    out = Path(args.out) if args.out else Path("runs") / f"compare_{a.name}_vs_{b.name}"
    result = compare_presets(a, b, out, base_dirs=(base_a, base_b))
    for name, m in result.items():
        print(f"{name}: {_summary(m)}")
    for p, base in ((a, base_a), (b, base_b)):  # compared all the same: what Run would say
        for line in _check_lines(p, base)[0].problems:
            print(f"{p.name}: the check before Run refuses it — {line}")
    print(f"wrote {out}/compare.html")
    return EXIT_OK


def cmd_calibrate(args: argparse.Namespace) -> int:
    from server.session.calibration_report import calibrate
    from task_library.calibration import CalibrationSpec, validate_calibration
    from task_library.overrides import apply_to_data

    try:
        data = apply_to_data(CalibrationSpec().model_dump(mode="json"), args.set or [])
        spec = validate_calibration(data, source="calibration settings with --set overrides")
    except PresetError as e:
        return _fail(str(e))
    out = Path(args.out) if args.out else Path("runs") / "calibration"
    if args.points:  # the manual path: marks jogged to by both arms' tips, no cell needed
        from server.session.calibration_report import calibrate_points

        ok = calibrate_points(spec, Path(args.points), out, accept=args.accept, out=sys.stdout)
        return EXIT_OK if ok else EXIT_NOT_COMPLETED
    cell = None
    try:
        cell = _ros2_cell(args)
        ok = calibrate(spec, out, accept=args.accept, out=sys.stdout, cell=cell)
    except Exception as e:
        if args.cell != "ros2":
            raise
        if _link_lost(e):
            return EXIT_NOT_COMPLETED
        if not isinstance(e, _ros2_errors()):
            raise
        return _fail(str(e))
    finally:
        if cell is not None:
            cell.close()
    return EXIT_OK if ok else EXIT_NOT_COMPLETED


def cmd_identify(args: argparse.Namespace) -> int:
    import json

    try:  # the preset validated before the simulation is imported (as `duet run`)
        preset, base = _load_with_overrides(args.preset, args.set or [])
    except PresetError as e:
        return _fail(str(e))
    from server.control.payload import PayloadIdentificationError
    from server.session import identification as ident

    cell = None
    try:
        cell = _ros2_cell(args, preset.cell.control_period_ms)
        res = ident.identify(preset, base_dir=base, cell=cell)
    except (PresetError, PayloadIdentificationError, ident.IdentificationError) as e:
        return _fail(str(e))
    except Exception as e:
        if args.cell != "ros2":
            raise
        if _link_lost(e):
            return EXIT_NOT_COMPLETED
        if not isinstance(e, _ros2_errors()):
            raise
        return _fail(str(e))
    finally:
        if cell is not None:
            cell.close()
    e = res.estimate
    doc = res.to_json()
    c, cs = e.com_in_sensor_m * 1e3, e.com_sigma_m * 1e3
    print(
        f"payload of {preset.cell.tool!r} on cell {ident.store_key(preset)!r}, {len(res.poses_deg)} static poses"
    )
    print(f"  mass            {e.mass_kg:.4f} ± {e.mass_sigma_kg:.4f} kg (1σ)")
    print(
        "  centre of mass  "
        + ", ".join(f"{v:.2f} ± {s:.2f}" for v, s in zip(c, cs, strict=True))
        + " mm (sensor frame)"
    )
    print("  sensor offset   " + ", ".join(f"{v:.3f}" for v in e.bias_wrench) + " [N, N·m]")
    print(
        f"  residual RMS    {e.residual_rms_n:.4f} N, {e.residual_rms_nm:.5f} N·m; condition {e.condition:.1f}"
    )
    t = doc["truth"]
    if t is not None:  # a simulated cell's (a robot has none)
        print(
            f"  vs simulated truth: mass {t['mass_error_fraction']:+.2%}, centre of mass "
            f"{t['com_error_mm']:.2f} mm"
        )
    out = Path(args.out) if args.out else Path("runs") / "identification"
    out.mkdir(parents=True, exist_ok=True)
    (out / "identification.json").write_text(json.dumps(doc, indent=2), encoding="utf-8")
    print(f"wrote {out / 'identification.json'}")
    if args.accept:
        ident.save_identification(ident.store_key(preset), res)
        print(f"accepted: runs of this cell now use it ({ident.store_path()})")
    return EXIT_OK


def cmd_plant(args: argparse.Namespace) -> int:
    from server.ros2.cell_file import CellFileError, load_cell_file
    from server.ros2.plant import serve_plant

    try:
        cfg = load_cell_file(args.cell_file)
        if args.command_timeout_periods is None:
            # lock-step: the client may think for a while (the simulated time stands still)
            args.command_timeout_periods = 250 if args.realtime else 2500
        if args.command_timeout_periods < 1:
            raise CellFileError("--command-timeout-periods: at least 1")
        preset = base = spec = None
        if args.calibration:
            from task_library.calibration import CalibrationSpec, validate_calibration
            from task_library.overrides import apply_to_data

            if args.preset:
                raise CellFileError("--calibration serves the calibration cell: no PRESET")
            data = apply_to_data(CalibrationSpec().model_dump(mode="json"), args.set or [])
            spec = validate_calibration(data, source="calibration settings with --set overrides")
        elif not args.preset:
            raise CellFileError("duet plant needs a PRESET (or --calibration)")
        else:
            preset, base = _load_with_overrides(args.preset, args.set or [])
        return serve_plant(
            preset,
            cfg,
            realtime=args.realtime,
            command_timeout_periods=args.command_timeout_periods,
            out_dir=Path(args.out) if args.out else None,
            base_dir=base,
            calibration=spec,
        )
    except (PresetError, CellFileError, ValueError) as e:
        return _fail(str(e))


def cmd_serve(args: argparse.Namespace) -> int:
    from server.serve import serve

    return serve(args)


def cmd_api(args: argparse.Namespace) -> int:
    from server.api.server import run_from_args

    return run_from_args(args)


def _add_cell_arguments(s: argparse.ArgumentParser) -> None:
    s.add_argument(
        "--cell",
        choices=["sim", "ros2"],
        default="sim",
        help="sim: the preset's simulated cell (default); ros2: a robot over ROS 2 (duet plant)",
    )
    s.add_argument(
        "--cell-file",
        metavar="FILE",
        help="with --cell ros2: the cell file (default: Duet's own plant, `duet plant`)",
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="duet", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("scenes", help="list scenes and workpieces; `show NAME` for details")
    s.add_argument("words", nargs="*", metavar="show NAME")
    s.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a built-in workpiece's parameter (e.g. seed=3)",
    )
    s.add_argument("--scale", type=float, default=1.0, help="a mesh file's scale into metres")
    s.add_argument("--map", metavar="FILE.ply", help="write the collision error map as a PLY")
    s.set_defaults(func=cmd_scenes)

    s = sub.add_parser("presets", help="list | show NAME | validate NAME | schema")
    s.add_argument("action", choices=["list", "show", "validate", "schema"])
    s.add_argument("name", nargs="?")
    s.set_defaults(func=cmd_presets)

    s = sub.add_parser("run", help="run a preset headless and write metrics, telemetry, report")
    s.add_argument("preset", help="shipped or user preset name, or a path to a .toml file")
    s.add_argument("--out", help="output folder (default runs/PRESET)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a preset field")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument(
        "--identify",
        action="store_true",
        help="identify the payload before this run even when one is stored for this cell and "
        "tool (and store the new one for later runs)",
    )
    s.add_argument(
        "--anyway",
        action="store_true",
        help="run even when the check before Run refuses it (to see how the task fails)",
    )
    _add_cell_arguments(s)
    s.set_defaults(func=cmd_run)

    s = sub.add_parser(
        "check",
        help="the check before Run, headless: a dry run along the part; one line per problem, "
        "exit 1 when Run would be refused",
    )
    s.add_argument("preset", help="shipped or user preset name, or a path to a .toml file")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a preset field")
    s.set_defaults(func=cmd_check)

    s = sub.add_parser("compare", help="run two presets and write a side-by-side report")
    s.add_argument("a")
    s.add_argument("b")
    s.add_argument("--out")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override both presets")
    s.add_argument("--set-a", action="append", metavar="KEY=VALUE", help="override A only")
    s.add_argument(
        "--set-b",
        action="append",
        metavar="KEY=VALUE",
        help="override B only (e.g. the same preset on the ideal cell: cell.ideal=true)",
    )
    s.set_defaults(func=cmd_compare)

    s = sub.add_parser(
        "calibrate", help="find the part arm's base pose by touching a sphere it presents"
    )
    s.add_argument("--out", help="output folder for calibration.json (default runs/calibration)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a setting")
    s.add_argument("--accept", action="store_true", help="save it: later runs of this cell use it")
    s.add_argument(
        "--points",
        metavar="FILE",
        help="the manual path: a CSV (12 joint angles [deg] per mark: tool arm A1..A6, part arm "
        "A1..A6) or TOML ([[point]] tool_arm_deg, part_arm_deg) of marks both tips were jogged to",
    )
    _add_cell_arguments(s)
    s.set_defaults(func=cmd_calibrate)

    s = sub.add_parser(
        "identify", help="fit the tool's mass, centre of mass and the F/T offsets from static poses"
    )
    s.add_argument("preset", nargs="?", default="ring_3d_dual", help="preset whose cell to use")
    s.add_argument("--out", help="output folder for identification.json")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a preset field")
    s.add_argument("--accept", action="store_true", help="save it: later runs of this cell use it")
    _add_cell_arguments(s)
    s.set_defaults(func=cmd_identify)

    s = sub.add_parser(
        "plant",
        help="serve a preset's simulated cell over ROS 2 (ros2_control's topics), for --cell ros2",
    )
    s.add_argument(
        "preset", nargs="?", help="shipped or user preset name, or a path to a .toml file"
    )
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a preset field")
    s.add_argument(
        "--calibration",
        action="store_true",
        help="serve the base calibration's cell (--set: its settings) for duet calibrate --cell ros2",
    )
    s.add_argument(
        "--realtime",
        action="store_true",
        help="a period every control period of wall time (default: lock-step, one per command)",
    )
    s.add_argument("--cell-file", metavar="FILE", help="topics and names (default: Duet's plant)")
    s.add_argument("--out", metavar="DIR", help="write plant.json and truth.npz here on exit")
    s.add_argument(
        "--command-timeout-periods",
        type=int,
        default=None,
        metavar="N",
        help="no command for N periods stops the arms (realtime: counted, default 250; "
        "lock-step: N periods of wall time, default 2500, 10 s at 4 ms)",
    )
    s.set_defaults(func=cmd_plant)

    from server.sweep.commands import add_parsers as add_sweep_parsers

    add_sweep_parsers(sub)  # sweep, tune

    s = sub.add_parser("serve", help="live workbench (viser) and HTTP API")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8080)
    s.add_argument("--api-port", type=int, default=8000)
    s.add_argument("--preset", default=None)
    add_token_arguments(s)
    _add_cell_arguments(s)  # --cell ros2: the workbench on a robot's cell
    s.set_defaults(func=cmd_serve)

    s = sub.add_parser("api", help="headless HTTP API only (runs in worker processes)")
    add_api_arguments(s)
    s.set_defaults(func=cmd_api)
    return p


def _sigterm_exits() -> None:
    """SIGTERM ends a ROS command as Ctrl-C does (its clean-up publishes zeros)."""
    import signal

    def _exit(signum, frame):
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _exit)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if _uses_ros2(args):
        from server.ros2 import env

        try:
            env.ensure(reexec=argv is None)  # once: the ROS 2 wheels' library path, SHM DDS
        except env.Ros2Unavailable as e:
            return _fail(str(e))
        _sigterm_exits()
    if args.command == "scenes":
        words = [w for w in args.words if w != "show"]
        if len(words) > 1:
            return _fail("usage: duet scenes [show NAME]")
        args.name = words[0] if words else None
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
