"""What a preset's cell is made of: the plant's MuJoCo configuration (with its model errors) and
the controller's kinematic model of it, and the workpiece they share.

Below `setup` (which prepares whole runs) and the routines (identification, calibration), which
build their own cells from the same settings.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scenes.arms import TOOLS, Pose
from scenes.cell_mjcf import CellOptions
from scenes.workpiece import Workpiece
from server.cell.cutting import CuttingParams
from server.cell.ft_sensor import FTSensorOptions
from server.cell.mujoco_cell import CellConfig, ServoOptions
from server.control.kinematics import DualArmModel
from server.session.installation import controller_layout, true_layout
from task_library.schema import CellSpec, PoseSpec, Preset
from task_library.storage import PresetError


def pose_from_spec(p: PoseSpec) -> Pose:
    return Pose.from_xyz_rpy(np.array(p.xyz_mm) / 1000.0, np.deg2rad(p.rpy_deg))


def resolve_workpiece(preset: Preset, base_dir: Path | None = None) -> Workpiece:
    """The preset's part by the rule the panels use too (`scenes.resolve`); PresetError naming
    the field when it cannot be had."""
    from scenes.resolve import resolve_cell_workpiece
    from scenes.workpieces import WorkpieceError

    try:
        return resolve_cell_workpiece(preset.cell, base_dir)
    except WorkpieceError as e:
        raise PresetError(str(e)) from None


def servo_options(c: CellSpec) -> ServoOptions:
    """The industrial servo and sensor of the *plant*, from its spec: the nominal figures plus
    the model error (`cell.model_error`) unless the cell is ideal."""
    err = c.model_error
    ideal = c.ideal
    rng = np.random.default_rng([c.seed, 15])  # encoder zeros: one draw per cell seed
    offsets = () if ideal else tuple(np.deg2rad(err.joint_offset_deg) * rng.normal(size=12))
    sensor = (
        FTSensorOptions.ideal()
        if ideal
        else FTSensorOptions(scale=c.sensor.scale, bandwidth_hz=c.sensor.bandwidth_hz, seed=c.seed)
    )
    return ServoOptions(
        control_period_s=c.control_period_ms / 1000.0,
        delay_samples=c.servo_delay_samples + (0 if ideal else err.extra_delay_samples),
        lag_s=(c.servo_lag_ms + (0.0 if ideal else err.extra_lag_ms)) / 1000.0,
        sensor_noise_n=c.sensor_noise_n,
        seed=c.seed,
        ft_sensor=sensor,
        joint_offset_rad=offsets,
    )


def plant_compliance_n_m(c: CellSpec) -> float:
    """The real spring: the spec's value, off by `model_error.compliance_fraction` (the
    controller's model is each move's `gains.compliance_n_mm`)."""
    frac = 0.0 if c.ideal else c.model_error.compliance_fraction
    return c.compliance_n_mm * 1000.0 * (1.0 + frac)


def plant_tool_extra_mass(c: CellSpec) -> dict[str, object]:
    """The plant's tool is heavier than its catalogue data (`model_error`), on every cell of
    that tool: `CellOptions` fields."""
    err = c.model_error
    return {
        "tool_extra_mass_kg": 0.0 if c.ideal else err.tool_extra_mass_g / 1000.0,
        "tool_extra_mass_in_tool_m": tuple(np.array(err.tool_extra_mass_in_tool_mm) / 1000.0),
    }


def cell_config(preset: Preset, workpiece: Workpiece) -> CellConfig:
    c = preset.cell
    opts = CellOptions(
        tool=c.tool,
        # the plant stands where it really is; the controller's model is built in `prepare`
        layout=true_layout(c),
        holder=c.holder,
        workpiece_in_holder=pose_from_spec(c.workpiece_pose),
        compliance_n_m=plant_compliance_n_m(c),
        friction=c.friction,
        **plant_tool_extra_mass(c),
    )
    servo = servo_options(c)
    cut = c.cutting
    cutting = CuttingParams(
        specific_energy_j_m3=cut.specific_energy_j_mm3 * 1e9,
        spindle_rpm=cut.spindle_rpm,
        normal_ratio=cut.normal_ratio,
        teeth=cut.teeth,
        ripple_fraction=cut.ripple_fraction,
        burr_width_m=float(workpiece.params.get("burr_thickness_m", 0.002)),
    )
    return CellConfig(workpiece, opts, servo, cutting)


def controller_model(preset: Preset, config: CellConfig) -> DualArmModel:
    """The controller's kinematics: the nominal (or calibrated) layout, never the plant's."""
    layout, _ = controller_layout(preset.cell)
    return DualArmModel(
        layout=layout,
        tool=TOOLS[preset.cell.tool],
        holder=preset.cell.holder,
        workpiece_in_holder=config.cell.workpiece_in_holder,
    )
