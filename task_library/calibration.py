"""What a base calibration does: the cell, the artifact, the part-arm poses and the touches.

`duet calibrate --set key=value` addresses these fields the way `duet run` addresses a preset's
(`cell.sensor_noise_n=0.5`, `cell.part_arm_base_offset.xyz_mm=[3, 4, 0]`), so the same `cell.*`
settings name the same cell in both commands. The part arm holds the calibration sphere instead
of a workpiece: `cell.workpiece` must be `calibration_sphere` and `cell.holder` `part_arm`;
`cell.workpiece_pose` is the sphere centre's pose in the holder frame.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, ValidationError, model_validator

from task_library.schema import CellSpec, PoseSpec, _Spec
from task_library.storage import PresetError, validation_problems

ARTIFACT_NAME = "calibration_sphere"  # the same name as scenes.calibration_artifact (no import:
# the task library stays free of the scene generators)

Joints6 = tuple[float, float, float, float, float, float]

# Part-arm joint angles [deg] presenting the sphere at six places 0.3 m × 0.28 m × 0.31 m apart
# (tool-arm base frame, about x 0.92–1.04, y ±0.14, z 1.05–1.36 m), each facing the tool arm:
# the wider the points spread, the better they fix the rotation.
DEFAULT_POSES_DEG: tuple[Joints6, ...] = (
    (8.1, -14.3, 48.5, 0.0, -34.2, 0.0),
    (-8.1, -17.9, 44.4, 0.0, -26.4, 0.0),
    (0.0, -30.8, 42.2, 0.0, -21.5, 0.0),
    (0.0, -15.8, 52.3, 0.0, -26.5, 0.0),
    (-6.6, -26.1, 55.6, 0.0, -24.5, 0.0),
    (6.3, -27.9, 43.9, 0.0, -21.0, 0.0),
)


def _default_cell() -> CellSpec:
    return CellSpec(
        workpiece=ARTIFACT_NAME, holder="part_arm", workpiece_pose=PoseSpec(xyz_mm=(0, 0, 20))
    )


class TouchSpec(_Spec):
    """One guarded touch: approach along the stylus until `contact_force_n`, hold `hold_force_n`
    under force control for `hold_s` (the last `measure_s` of it are averaged), back off."""

    per_pose: Annotated[int, Field(ge=3, le=12)] = 4
    cone_deg: Annotated[float, Field(gt=0, le=60)] = Field(
        default=40.0, description="angle of the oblique touches from the central one"
    )
    approach_pitch_deg: Annotated[float, Field(ge=-60, le=60)] = Field(
        default=35.0,
        description="the central touch comes from the sphere's face, this much from above",
    )
    standoff_mm: Annotated[float, Field(gt=0, le=100)] = Field(
        default=10.0, description="start this far from the predicted surface (later poses)"
    )
    first_standoff_mm: Annotated[float, Field(gt=0, le=100)] = Field(
        default=25.0,
        description="start this far at the first pose, where only the nominal pose is known",
    )
    max_travel_mm: Annotated[float, Field(gt=0, le=200)] = Field(
        default=20.0,
        description="a touch that has gone this far past the predicted surface "
        "without contact has missed",
    )
    approach_speed_mm_s: Annotated[float, Field(gt=0, le=100)] = 30.0
    contact_force_n: Annotated[float, Field(gt=0, le=50)] = 3.0
    hold_force_n: Annotated[float, Field(gt=0, le=50)] = 5.0
    second_hold_force_n: Annotated[float, Field(gt=0, le=50)] | None = Field(
        default=10.0,
        description="a second hold at this force (planned touches): the change of deflection "
        "between the two holds gives the tool's compliance; none: the model's compliance",
    )
    hold_s: Annotated[float, Field(gt=0, le=5)] = 0.3
    measure_s: Annotated[float, Field(gt=0, le=5)] = 0.1
    back_off_mm: Annotated[float, Field(gt=0, le=50)] = 5.0

    @model_validator(mode="after")
    def _check(self) -> TouchSpec:
        if self.measure_s > self.hold_s:
            raise ValueError("measure_s must not exceed hold_s")
        return self


class SearchSpec(_Spec):
    """The coarse search that finds the sphere before the planned touches: how far the part
    arm's base may stand from its nominal (or last calibrated) pose. Poses whose sphere may be
    further than `direct_below_mm` from its prediction are searched (probes that widen until
    they hit, a centre from three hits); the others are touched at once."""

    prior_mm: Annotated[float, Field(ge=0, le=50)] = Field(
        default=10.0, description="the base's position may be off by up to this"
    )
    prior_deg: Annotated[float, Field(ge=0, le=5)] = Field(
        default=2.0, description="the base's orientation may be off by up to this (any axis)"
    )
    margin_mm: Annotated[float, Field(ge=0, le=20)] = Field(
        default=3.0, description="added to every bound (encoder zeros, the sphere's mounting)"
    )
    direct_below_mm: Annotated[float, Field(ge=0, le=20)] = Field(
        default=5.0, description="a sphere predicted this well is touched without a search"
    )
    probe_speed_mm_s: Annotated[float, Field(gt=0, le=100)] = Field(
        default=30.0,
        description="the probes' approach speed (they locate, they do not measure); at 60 mm/s "
        "a probe grazing the sphere's edge was seen to slide off it (no steady contact: the "
        "calibration stops, safely)",
    )


class UncertaintySpec(_Spec):
    """What the fit does not estimate, by size (the robot's and the artifact's data sheet): it is
    propagated through the fit into the reported bound, beside the touches' own scatter."""

    encoder_zero_deg: Annotated[float, Field(ge=0, le=1)] = Field(
        default=0.01, description="RMS error of each joint's zero (mastering)"
    )
    sphere_radius_mm: Annotated[float, Field(ge=0, le=1)] = Field(
        default=0.02, description="the sphere's radius may be off by up to this"
    )
    tolerance_mm: Annotated[float, Field(gt=0, le=50)] = Field(
        default=1.0,
        description="a two-arm task's tolerance: a calibration whose 95 % bound at a shipped "
        "two-arm task's frame exceeds it (or tolerance_deg) is flagged before Accept",
    )
    tolerance_deg: Annotated[float, Field(gt=0, le=5)] = 0.1
    tip_tolerance_mm: Annotated[float, Field(gt=0, le=20)] = Field(
        default=0.5,
        description="manual points (duet calibrate --points): how well a jogged tip is placed "
        "on its mark; a mark further than this off the fit is refused",
    )


class CalibrationSpec(_Spec):
    """A base calibration run: where the sphere is presented and how it is touched."""

    cell: CellSpec = Field(default_factory=_default_cell)
    sphere_radius_mm: Annotated[float, Field(gt=1, le=100)] = Field(
        default=25.0, description="the sphere's nominal radius (what the fit assumes)"
    )
    sphere_radius_tolerance_mm: Annotated[float, Field(ge=0, le=1)] = Field(
        default=0.02,
        description="simulation only: the real sphere's radius is the nominal ± up to this "
        "(drawn from cell.seed; a turned and ground ball of grade ≈ G100); 0 on the ideal cell",
    )
    poses_deg: list[Joints6] = Field(
        default_factory=lambda: list(DEFAULT_POSES_DEG),
        min_length=1,
        max_length=30,
        description="part-arm joints A1..A6 [deg] presenting the sphere (≥ 3 non-collinear "
        "sphere positions are needed; fewer end with an error)",
    )
    touches: TouchSpec = Field(default_factory=TouchSpec)
    search: SearchSpec = Field(default_factory=SearchSpec)
    uncertainty: UncertaintySpec = Field(default_factory=UncertaintySpec)
    park_tool_point_mm: tuple[float, float, float] = Field(
        default=(800.0, 0.0, 1250.0),
        description="where the stylus waits (tool-arm base frame, pointing +x) while the part "
        "arm moves (stylus forward, 20° down): clear of every pose's sphere",
    )
    max_residual_rms_mm: Annotated[float, Field(gt=0, le=50)] = Field(
        default=0.5, description="a result with larger residuals cannot be accepted"
    )

    @model_validator(mode="after")
    def _artifact(self) -> CalibrationSpec:
        if self.cell.workpiece != ARTIFACT_NAME or self.cell.holder != "part_arm":
            raise ValueError(
                f"the part arm holds the calibration artifact: cell.workpiece must be "
                f"{ARTIFACT_NAME!r} and cell.holder 'part_arm'"
            )
        return self


def validate_calibration(data: dict, *, source: str = "calibration settings") -> CalibrationSpec:
    try:
        return CalibrationSpec.model_validate(data)
    except ValidationError as e:
        raise PresetError(f"{source} are invalid:", validation_problems(e)) from None
