"""The check before Run: what would make a prepared task fail for a reason the operator can fix.

Each problem is one line naming the field to change and how. Checked:
- the start pose is reachable within the joint limits (IK, `setup.start_configuration`);
- every force setpoint is below its move's force limit (the safety stop would end the move);
- the force gain of a move that controls a force suits the physics: k_f·T ≤ KF_T_MAX at the
  control period T, and the loop settled (3/k_f) within the time the move may take;
- no force setpoint pulls the tool away from the part. Where the tool first meets the part the
  push direction of each force-controlled axis (the setpoint's sign along its task axis — the
  force the tool exerts on the part) must not point out of the surface: a tool pulling away can
  never build that force, and the move ends with `contact_lost` or runs off.

The pull-away check looks at the moves up to and including the first tracking move, with the task
frame as it stands at the start pose (tracking turns it after that). The surface normal is that of
the part's true mesh at the point nearest to the frame's origin (workpiece frame). Clearance of
the start pose is checked when the task is prepared (`setup.check_start_clear`); the collision
model's error on the taught path as Run checks it (`setup.check_taught_path`).

The whole task: the tracking move's kinematic dry run along the part (`dry_run`: reach, joint
limits, singularity, arm-to-arm and arm-to-part clearance, the collision model's error on the
path, as far as the move gets in its time), from the start configuration; its first failure is one problem line, and
its place on the part is the `TaskCheck`'s `place_wp_m` (the workbench draws it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenes.arms import TOOLS, rpy_to_matrix
from scenes.workpiece import Workpiece
from server.control.kinematics import DualArmModel
from server.session.dry_run import DryRun, dry_run
from server.session.installation import controller_layout
from server.session.setup import (
    PreparedRun,
    check_start_clear,
    check_taught_path,
    pose_from_spec,
    resolve_workpiece,
    start_configuration,
)
from task_library.schema import TRANSLATIONS, MoveSpec, Preset
from task_library.storage import PresetError

_PULL_COS = 0.5  # a push within 60° of the outward normal pulls the tool off the surface
# the force loop's gain against the physics: k_f·T well under 1 with a sample or two of delay
# (0.618 at d = 2), so at most KF_T_MAX; and the loop settled (95 %, three time constants
# 3/k_f) within the time the move may take, or the force never builds (1e-3 1/s: 3000 s)
KF_T_MAX = 0.1
SETTLE_TIME_CONSTANTS = 3.0


def _frame_in_workpiece(move: MoveSpec, T_wp_tool: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pose = move.task_frame.pose
    R = rpy_to_matrix(np.deg2rad(pose.rpy_deg))
    p = np.array(pose.xyz_mm) / 1000.0
    if move.task_frame.attached_to == "workpiece":
        return R, p
    return T_wp_tool[:3, :3] @ R, T_wp_tool[:3, :3] @ p + T_wp_tool[:3, 3]


# a calibration whose bound gives a spurious force error above this share of the task's force
# setpoint stops Run (below it, `calibration_note` only says what it costs)
_CALIBRATION_FORCE_SHARE = 0.1


def calibration_note(preset: Preset) -> tuple[str | None, bool]:
    """(what the accepted base calibration's 95 % bound does to this two-arm task, too much?):
    the frame's bound and the spurious normal force at the task's speed (`calibration_effect`,
    the worst alignment of the errors); (None, False) for a single-arm task or no calibration."""
    from server.session.calibration_effect import task_effect
    from server.session.calibration_store import (
        CalibrationStoreError,
        cell_key,
        load_calibration,
    )

    if preset.cell.part_arm_base_model != "calibrated" or preset.redundancy.mode == "single":
        return None, False
    try:
        stored = load_calibration(cell_key(preset.cell))
    except CalibrationStoreError:
        return None, False
    bound = (stored.details or {}).get("bound_95") if stored is not None else None
    if not bound:
        return None, False
    eff = task_effect(preset, float(bound["translation_mm"]), float(bound["rotation_deg"]))
    if eff is None:
        return None, False
    too_much = eff.force_error_n > _CALIBRATION_FORCE_SHARE * eff.force_setpoint_n
    note = (
        f"cell.part_arm_base_model: the base calibration's 95 % bound puts the task frame "
        f"within {eff.frame_translation_mm:.2f} mm / {eff.frame_rotation_deg:.3f}°: at "
        f"{eff.speed_mm_s:g} mm/s a spurious normal velocity of {eff.normal_velocity_mm_s:.3f} "
        f"mm/s, a force error of about {eff.force_error_n:.3f} N beside the "
        f"{eff.force_setpoint_n:g} N setpoint"
    )
    if too_much:
        note += (
            f" — more than {_CALIBRATION_FORCE_SHARE:.0%} of it: calibrate again (duet "
            "calibrate) or slow the task down"
        )
    return note, too_much


@dataclass(frozen=True)
class TaskCheck:
    """The check before Run of one task: its problems (Run refuses while there are any) and
    the dry run along the part (None: the start could not be reached, nothing was walked)."""

    problems: tuple[str, ...]
    dry_run: DryRun | None = None
    invalid: bool = False  # the preset itself is at fault (its part, a start inside it): exit 2

    @property
    def place_wp_m(self) -> np.ndarray | None:
        """(3,) where the dry run first fails, workpiece frame [m] (None: nowhere)."""
        d = self.dry_run
        return None if d is None or d.first is None else np.array(d.first.point_wp_m)


def precheck(run: PreparedRun) -> tuple[str, ...]:
    """The problems of a prepared run (the live session checks what it loads)."""
    return check_prepared(run).problems


def check_prepared(run: PreparedRun) -> TaskCheck:
    """`precheck` with the dry run's result (the kinematics are updated in place: call it
    before the controller ticks, as the loop's load does)."""
    dry = dry_run(run.preset, run.workpiece, run.kin, run.q_start) if run.reachable else None
    return TaskCheck(
        problems(run.preset, run.workpiece, run.reachable, run.unreachable_reason, dry), dry
    )


def precheck_preset(preset: Preset, base_dir: Path | None = None) -> tuple[str, ...]:
    """The same for a preset not loaded yet (the editor's, while the operator edits): the
    workpiece, the controller's kinematic model and the start IK, but no simulated cell."""
    return check_preset(preset, base_dir).problems


def check_preset(preset: Preset, base_dir: Path | None = None) -> TaskCheck:
    """`precheck_preset` with the dry run's result (its own kinematic model and MuJoCo data:
    safe on a thread beside the loop)."""
    try:
        workpiece = resolve_workpiece(preset, base_dir)
        check_start_clear(preset, workpiece)
    except PresetError as e:
        return TaskCheck((str(e),), invalid=True)
    layout, _note = controller_layout(preset.cell)
    kin = DualArmModel(
        layout=layout,
        tool=TOOLS[preset.cell.tool],
        holder=preset.cell.holder,
        workpiece_in_holder=pose_from_spec(preset.cell.workpiece_pose),
    )
    q, ok, why = start_configuration(preset, kin)
    dry = dry_run(preset, workpiece, kin, q) if ok else None
    return TaskCheck(problems(preset, workpiece, ok, why, dry), dry)


def _force_gain_problems(preset: Preset, i: int, move: MoveSpec, label: str) -> list[str]:
    """The force gain of a move with a force-controlled translation against the physics."""
    k = float(move.gains.force_gain_per_s)
    T = preset.cell.control_period_ms * 1e-3
    hi = KF_T_MAX / T
    lo = SETTLE_TIME_CONSTANTS / move.max_duration_s
    where = f"moves.{i}.gains.force_gain_per_s"
    if k > hi:
        return [
            f"{where}: {label}'s force gain {k:g} 1/s gives k_f·T = {k * T:.2f} at the "
            f"{T * 1e3:g} ms control period; the force loop needs k_f·T ≤ {KF_T_MAX:g} (with "
            f"the servo's delay it rings, then goes unstable) — use at most {hi:g} 1/s"
        ]
    if k < lo:
        return [
            f"{where}: {label}'s force gain {k:g} 1/s settles the force loop in 3/k_f = "
            f"{SETTLE_TIME_CONSTANTS / k:.3g} s, longer than the {move.max_duration_s:g} s the "
            f"move may take (moves.{i}.max_duration_s): the force would not build — use at "
            f"least {lo:.3g} 1/s (the shipped tasks use 8 1/s)"
        ]
    return []


def problems(
    preset: Preset, workpiece: Workpiece, reachable: bool, why: str, dry: DryRun | None = None
) -> tuple[str, ...]:
    import trimesh

    problems: list[str] = []
    note, too_much = calibration_note(preset)
    if too_much and note is not None:
        problems.append(note)
    if not reachable:
        problems.append(
            f"start.tool_in_workpiece: {why} — move the start pose towards "
            "the tool arm (New task: click a point on the side facing it)"
            + (
                ", or turn the part with start.part_arm_deg"
                if preset.cell.holder == "part_arm"
                else ""
            )
        )
    T_wp_tool = np.eye(4)
    start = preset.start.tool_in_workpiece
    T_wp_tool[:3, :3] = rpy_to_matrix(np.deg2rad(start.rpy_deg))
    T_wp_tool[:3, 3] = np.array(start.xyz_mm) / 1000.0
    pull_check = True
    for i, move in enumerate(preset.moves):
        label = f"move {i + 1} ({move.name})"
        limit = move.limits.max_force_n
        forces = {a: getattr(move.directions, a).force_n for a in TRANSLATIONS}
        forces = {a: f for a, f in forces.items() if f is not None}
        for axis, f in forces.items():
            if abs(f) >= limit:
                problems.append(
                    f"moves.{i}.directions.{axis}.force_n: {label} sets {f:g} N, not below its "
                    f"force limit {limit:g} N — lower the setpoint or raise "
                    f"moves.{i}.limits.max_force_n"
                )
        if forces:
            problems += _force_gain_problems(preset, i, move, label)
        total = float(np.linalg.norm(list(forces.values()))) if forces else 0.0
        if len(forces) > 1 and total >= limit:
            problems.append(
                f"moves.{i}.directions: {label} asks for {total:.1f} N in all (the sum of its "
                f"force setpoints), not below its force limit {limit:g} N"
            )
        if pull_check and forces:
            R, p = _frame_in_workpiece(move, T_wp_tool)
            _, _, tri = trimesh.proximity.closest_point(workpiece.mesh, p[None, :])
            n_out = workpiece.mesh.face_normals[tri[0]]
            for axis, f in forces.items():
                push = np.sign(f) * R[:, TRANSLATIONS.index(axis)]
                if f and float(push @ n_out) > _PULL_COS:
                    problems.append(
                        f"moves.{i}.directions.{axis}.force_n: {label}'s {f:+g} N pulls the tool "
                        f"away from the part (task {axis} points out of its surface here) — "
                        f"use {-f:+g} N to push on it"
                    )
        if move.tracking.mode != "off":
            pull_check = False
    if dry is not None and dry.first is not None:
        problems.append(dry.first.line)
    try:  # Run refuses it: the check says so first (the panel never says ✓ while Run refuses)
        check_taught_path(preset, workpiece)
    except PresetError as e:
        if dry is None or dry.first is None or dry.first.check != "collision_model":
            problems.append(str(e))  # (the dry run's line names the same place)
    return tuple(problems)
