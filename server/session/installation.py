"""Where the part arm's base stands: really (the plant) and as the controller believes.

The simulated plant may stand the part arm off its drawing pose (`cell.part_arm_base_offset`);
the controller never sees that offset. Its model starts from the nominal pose, or from the
calibration accepted for this cell (`calibration_store`), as `cell.part_arm_base_model` says.
"""

from __future__ import annotations

import numpy as np

from scenes.arms import DEFAULT_LAYOUT, CellLayout, Pose
from scenes.rotations import axis_angle_to_matrix
from server.session.calibration_store import CalibrationStoreError, cell_key, load_calibration
from task_library.schema import BaseOffsetSpec, CellSpec


def offset_pose(offset: BaseOffsetSpec) -> Pose:
    """T_nominal_true: the true base frame in the nominal one (see BaseOffsetSpec)."""
    fixed = Pose.from_xyz_rpy(np.array(offset.xyz_mm) / 1000.0, np.deg2rad(offset.rpy_deg))
    if offset.random_mm == 0.0 and offset.random_deg == 0.0:
        return fixed
    rng = np.random.default_rng(offset.random_seed)
    direction, axis = rng.normal(size=3), rng.normal(size=3)  # isotropic directions
    T = np.eye(4)
    T[:3, 3] = offset.random_mm / 1000.0 * direction / np.linalg.norm(direction)
    T[:3, :3] = axis_angle_to_matrix(axis, np.deg2rad(offset.random_deg))
    return fixed @ Pose.from_matrix(T)


def true_layout(cell: CellSpec, nominal: CellLayout = DEFAULT_LAYOUT) -> CellLayout:
    """The plant's layout: the part arm's base where it really stands (simulation only)."""
    return nominal.with_part_arm_base(
        nominal.part_arm_base @ offset_pose(cell.part_arm_base_offset)
    )


def layout_from_calibration(
    T_toolbase_partbase: np.ndarray, nominal: CellLayout = DEFAULT_LAYOUT
) -> CellLayout:
    """The nominal layout with the part arm's base at a calibrated pose (tool-arm base frame)."""
    T_world = nominal.tool_arm_base.matrix() @ np.asarray(T_toolbase_partbase, dtype=float)
    return nominal.with_part_arm_base(Pose.from_matrix(T_world))


def controller_layout(
    cell: CellSpec, nominal: CellLayout = DEFAULT_LAYOUT
) -> tuple[CellLayout, str]:
    """The layout the controller's model is built from, and a note saying where it came from."""
    if cell.part_arm_base_model == "nominal":
        return nominal, "part-arm base: nominal pose (cell.part_arm_base_model = nominal)"
    key = cell_key(cell)
    try:
        stored = load_calibration(key)
    except CalibrationStoreError as e:
        return nominal, f"part-arm base: nominal pose; stored calibration ignored: {e}"
    if stored is None:
        return nominal, f"part-arm base: nominal pose (no calibration stored for {key})"
    note = f"part-arm base: calibration accepted {stored.accepted_at} for {key}"
    return layout_from_calibration(stored.T_toolbase_partbase, nominal), note
