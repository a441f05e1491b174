"""From a validated preset to the things a run needs: workpiece, cell, controller, start pose.

Errors here are the preset's fault (unknown workpiece, unreadable mesh) and name the field;
an unreachable start pose is not an error but a run outcome (`unreachable`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes.arms import TOOLS
from scenes.workpiece import Workpiece
from server.cell.mujoco_cell import MujocoCell
from server.cell.robot_cell import RobotCell
from server.control.ik import solve_frame_ik
from server.control.kinematics import DualArmModel
from server.control.task_controller import CompiledMove, TaskController
from server.control.wrench import GRAVITY_WORLD
from server.session.installation import controller_layout
from server.session.plant_config import (
    cell_config,
    controller_model,
    pose_from_spec,
    resolve_workpiece,
)
from task_library.schema import Preset
from task_library.storage import PresetError


@dataclass
class PreparedRun:
    preset: Preset
    workpiece: Workpiece
    cell: RobotCell  # the simulated cell (MujocoCell) unless the caller gave a robot's
    kin: DualArmModel
    controller: TaskController
    moves: list[CompiledMove]
    q_start: np.ndarray
    reachable: bool
    unreachable_reason: str = ""
    notes: list[str] = field(default_factory=list)
    payload: tuple[float, np.ndarray] | None = None  # the controller's (mass, COM in sensor)
    payload_source: str = ""


def start_configuration(
    preset: Preset, kin: DualArmModel, payload_mass_kg: float | None = None
) -> tuple[np.ndarray, bool, str]:
    """IK for the tool point at `start.tool_in_workpiece`, the part arm at its start joints."""
    q = kin.home()
    if preset.start.part_arm_deg is not None:
        q[kin.arms["part_arm"].cols] = np.deg2rad(preset.start.part_arm_deg)
    T_wp_tool = pose_from_spec(preset.start.tool_in_workpiece).matrix()
    T_w_target = kin.forward(q, "workpiece") @ T_wp_tool
    # The start pose is where the *loaded* tool point should be: the compliance sags under the
    # tool's weight by m·g/K_c (the controller's model of it), so aim the rigid model that high.
    mass = TOOLS[preset.cell.tool].payload_mass_kg if payload_mass_kg is None else payload_mass_kg
    k_c = preset.moves[0].gains.compliance_n_mm * 1000.0
    T_w_target[:3, 3] -= mass * GRAVITY_WORLD / k_c
    best = None
    # seeds: home, and home turned towards the target about A1 (either elbow posture)
    yaw = float(np.arctan2(T_w_target[1, 3], T_w_target[0, 3]))
    for a1 in (yaw, 0.0):
        for a2, a3 in ((-20.0, 20.0), (10.0, -10.0), (30.0, 10.0)):
            seed = q.copy()
            seed[:6] = np.deg2rad([0, a2, a3, 0, 90, 0])
            seed[0] = a1
            res = solve_frame_ik(kin, "tool_arm/tool_point", T_w_target, seed, margin_fraction=0.02)
            if res.converged:
                cond = TaskController.min_margin(kin, res.q)
                if best is None or cond > best[1]:
                    best = (res.q, cond)
    if best is None:
        return q, False, "no joint configuration reaches the start pose within the joint limits"
    return best[0], True, ""


_START_CLEARANCE_M = 1e-3  # the tool tip must start at least this far off the part


def check_start_clear(preset: Preset, workpiece: Workpiece) -> None:
    """The run begins by taring the F/T sensor, which must happen in free air: a tool tip
    starting in (or touching) the part would be tared against the contact force and every
    force after would be off by it. The part's CAD mesh says so before anything moves."""
    import trimesh

    p = np.array(preset.start.tool_in_workpiece.xyz_mm) / 1000.0
    inside = float(trimesh.proximity.signed_distance(workpiece.mesh, p[None, :])[0])
    gap = -inside - TOOLS[preset.cell.tool].tip_radius_m  # > 0: clear of the surface
    if gap < _START_CLEARANCE_M:
        raise PresetError(
            f"start.tool_in_workpiece: the tool tip would start {gap * 1e3:.1f} mm from the "
            f"surface of {workpiece.name!r} (negative: inside it); it must start at least "
            f"{_START_CLEARANCE_M * 1e3:.0f} mm clear, so that the sensor is tared in free air"
        )


def taught_path(preset: Preset, workpiece: Workpiece) -> np.ndarray:
    """(N, 3) the points of the part a run will track, workpiece frame [m]: the seam when the
    part has one; else the section of the part by the plane a 2-D tracking move turns in (its
    task z axis, a single tracked axis `rz`) through the start point; else the part's surface
    within 20 mm of the start point."""
    from scenes.collision_map import section_path

    if workpiece.seam is not None:
        return np.asarray(workpiece.seam.points_m)
    T_wp_tool = pose_from_spec(preset.start.tool_in_workpiece).matrix()
    p0 = T_wp_tool[:3, 3]
    for m in preset.moves:
        if m.tracking.mode != "off" and m.tracking.axes == ["rz"]:
            R_tool_task = pose_from_spec(m.task_frame.pose).rotation
            R_wp_task = (
                T_wp_tool[:3, :3] @ R_tool_task
                if m.task_frame.attached_to == "tool"
                else R_tool_task
            )
            pts = section_path(workpiece, p0, R_wp_task[:, 2])
            if len(pts):
                return pts
    v = np.asarray(workpiece.mesh.vertices)
    return v[np.linalg.norm(v - p0, axis=1) < 0.02]


def check_taught_path(preset: Preset, workpiece: Workpiece) -> None:
    """Refuse a run whose path lies where the collision surface is off the real one by more than
    `scenes.collision.collision_error_bound` (what tracking tolerates; at most half the tool's
    tip radius): the simulated ball would ride on a surface that is not the part's
    (`scenes.collision_map`). Called when a run starts (`runner.run_preset`, the live
    session's Run), not by `prepare`: the workbench still loads and draws the part, so that the
    operator can see where its collision error lies."""
    from scenes.collision import collision_error_bound, distance_to_collision_surface
    from scenes.collision_map import path_error

    tool = TOOLS[preset.cell.tool]
    bound, what = collision_error_bound(tool.tip_radius_m, tool.name)
    if workpiece.collision_error_max_m <= bound:
        return  # nowhere on the part is it that far off
    pts = taught_path(preset, workpiece)
    if not len(pts):
        return
    if workpiece.seam is not None:  # on the surface by construction
        err = distance_to_collision_surface(pts, workpiece.collision_pieces)
        k = int(np.argmax(err))
        worst, where, frac = float(err[k]), pts[k], float(np.mean(err > bound))
    else:
        worst, where, frac = path_error(workpiece, pts, bound)
    if worst > bound:
        raise PresetError(
            f"cell.workpiece: the collision surface of {workpiece.name!r} is {worst * 1e3:.2f} mm "
            f"off the real surface on the taught path (at {np.round(where * 1e3, 1).tolist()} mm "
            f"in the workpiece frame; {frac:.0%} of the path over the bound); the bound is "
            f"{what}. The simulated tool would track a surface that is not the part's: export "
            "it as an extrusion, or split it finer"
        )


_IDENTIFIED: dict[str, tuple[float, np.ndarray]] = {}  # per process: one identification per key


def controller_payload(
    preset: Preset, cell: RobotCell, *, identify: bool = False
) -> tuple[tuple[float, np.ndarray], str]:
    """The payload the controller compensates, and where it comes from.

    ideal cell: the plant's own (the controller knows it exactly; a cell that is no simulator
    has no plant to read: the catalogue's); `payload_model = nominal`: the tool's catalogue
    data; `identified`: the accepted identification stored for this cell, or, when none is
    stored, one identification before the run — on the cell itself when it is a robot (its
    wrist turns through the poses), or on this cell's settings in a simulator of its own,
    stored (`identification.run_payload_key`) and reused by later runs of the same cell in
    this process and others. `identify`: identify anew all the same (and store the result)."""
    from server.session import identification as ident

    c = preset.cell
    simulated = isinstance(cell, MujocoCell)  # the plant's own model can be read
    if c.ideal and simulated:
        return ident.plant_payload(cell), "plant (ideal cell)"
    if c.payload_model == "nominal" or c.ideal:
        return ident.catalogue_payload(preset), "tool catalogue (no identification)"
    stored = None if identify else ident.stored_payload(c)
    if stored is not None:
        return stored
    if not simulated:
        res = ident.identify(preset, cell=cell)
        return (res.estimate.mass_kg, res.estimate.com_in_sensor_m), (
            "identified on the cell before the run" + ("" if identify else " (none stored for it)")
        )
    key = ident.run_payload_key(preset, cell.config.workpiece)
    if not identify:
        if key in _IDENTIFIED:
            return _IDENTIFIED[key], "identified before an earlier run of this cell in this process"
        try:
            found = ident.load_run_payload(key)
        except ident.IdentificationError:
            found = None  # unreadable: identified again (and the file left as it is)
        if found is not None:
            _IDENTIFIED[key] = found[0]
            return found[0], (
                f"identified before an earlier run of this cell ({found[1]}, "
                f"{ident.run_store_path()}; duet run --identify redoes it)"
            )
    res = ident.identify(preset, workpiece=cell.config.workpiece)
    _IDENTIFIED[key] = (res.estimate.mass_kg, res.estimate.com_in_sensor_m)
    note = "identified before the run" + ("" if identify else " (none stored for this cell)")
    try:
        ident.save_run_payload(key, res)
    except (ident.IdentificationError, OSError) as e:
        note += f"; not stored: {e}"
    return _IDENTIFIED[key], note


def prepare(
    preset: Preset,
    *,
    base_dir: Path | None = None,
    cell: RobotCell | None = None,
    identify: bool = False,
) -> PreparedRun:
    """Everything a run needs. `cell`: a cell of the caller's (a robot's driver) instead of the
    preset's simulated one; the controller's model is built from the preset either way.
    `identify`: the payload identified anew (`controller_payload`)."""
    workpiece = resolve_workpiece(preset, base_dir)
    check_start_clear(preset, workpiece)
    config = cell_config(preset, workpiece)
    if cell is None:
        cell = MujocoCell(config)
    _, layout_note = controller_layout(preset.cell)
    kin = controller_model(preset, config)
    payload, source = controller_payload(preset, cell, identify=identify)
    c = preset.cell
    controller = TaskController(
        kin,
        TOOLS[c.tool],
        preset.redundancy,
        config.servo.control_period_s,
        # the controller's belief: the nominal servo delay, not the plant's
        delay_samples=c.servo_delay_samples,
        payload=payload,
    )
    moves = [CompiledMove.from_spec(m) for m in preset.moves]
    q_start, ok, why = start_configuration(preset, kin, payload[0])
    run = PreparedRun(preset, workpiece, cell, kin, controller, moves, q_start, ok, why)
    run.notes.append(layout_note)
    run.payload, run.payload_source = payload, source
    run.notes.append(f"payload {payload[0]:.3f} kg: {source}")
    return run
