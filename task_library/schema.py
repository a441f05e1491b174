"""The task specification: one versioned pydantic schema for every preset.

A preset says *what* to do in the task frame formalism: the cell (workpiece, where it is held,
tool), how the redundancy of the two arms is used, and an ordered list of moves. Each move places a
task frame (on the tool or on the workpiece) and sets each of its six directions to velocity or
force control with a setpoint, plus tracking, gains, limits and stop conditions.

Units are in the key names (mm, mm/s, deg, deg/s, N, N·m, N/mm, 1/s) because people write these
files; the controller converts to SI once, when it loads a move. Force setpoints are the force the
*tool exerts on the workpiece*, in task-frame axes.

The UI, the API, the CLI and the JSON Schema export all use these models.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

SCHEMA_VERSION = 2  # 2: task-frame poses are absolute (task_library.migration reads 1)

NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$"
TRANSLATIONS = ("x", "y", "z")
ROTATIONS = ("rx", "ry", "rz")
AXES = TRANSLATIONS + ROTATIONS

Vec3 = tuple[float, float, float]
MESH_SUFFIXES = (".stl", ".obj", ".glb")
MESH_UNIT_M = {"m": 1.0, "mm": 1e-3, "inch": 0.0254}
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]


class _Spec(BaseModel):
    """Strict: unknown keys, NaN and ±inf are errors; specs are immutable once validated."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class BaseOffsetSpec(_Spec):
    """Simulation only: how far the part arm's base really stands from its nominal pose.

    The offset is expressed in the nominal part-arm base frame: T_world_true = T_world_nominal ·
    T(xyz_mm, rpy_deg) · T_random, where T_random is a translation of `random_mm` along a random
    direction and a turn of `random_deg` about a random axis, both drawn from `random_seed`. Only
    the MuJoCo plant stands there; the controller starts from the nominal pose (or a calibration).
    """

    xyz_mm: Vec3 = (0.0, 0.0, 0.0)
    rpy_deg: Vec3 = (0.0, 0.0, 0.0)
    random_mm: Annotated[float, Field(ge=0, le=100)] = 0.0
    random_deg: Annotated[float, Field(ge=0, le=10)] = 0.0
    random_seed: int = 0


class PoseSpec(_Spec):
    """A pose: position [mm] and fixed-axis roll-pitch-yaw [deg] (R = Rz·Ry·Rx)."""

    xyz_mm: Vec3 = (0.0, 0.0, 0.0)
    rpy_deg: Vec3 = (0.0, 0.0, 0.0)


class CuttingSpec(_Spec):
    """The burr cutter's process (DESIGN: deburring). The spindle runs whenever the tool is the
    burr cutter; the cutting force is u · (burr section) · feed / (ω · r), r the cutter radius."""

    specific_energy_j_mm3: Annotated[float, Field(gt=0, le=20)] = Field(
        default=2.0, description="u: steel ≈ 2–3, aluminium ≈ 0.7 J/mm³"
    )
    spindle_rpm: Annotated[float, Field(gt=0, le=100000)] = 12000.0
    normal_ratio: Annotated[float, Field(ge=0, le=5)] = Field(
        default=0.5, description="normal / tangential cutting force"
    )
    teeth: Annotated[int, Field(ge=1, le=64)] = 6
    ripple_fraction: Annotated[float, Field(ge=0, le=1)] = Field(
        default=0.1, description="force ripple at the tooth-passing frequency (fraction)"
    )


class SeamPlaneSpec(_Spec):
    """Metrics only: a mesh has no seam of its own; its section by this plane (the loop nearest
    `point_mm`) is taken as the seam. The taught contour task sets it: the plane through the
    click, square to the axis the contour turns about (workpiece frame)."""

    point_mm: Vec3
    normal: Vec3

    @field_validator("normal")
    @classmethod
    def _unit(cls, v: Vec3) -> Vec3:
        n = math.sqrt(sum(c * c for c in v))
        if n < 1e-9:
            raise ValueError("normal must be non-zero")
        return (v[0] / n, v[1] / n, v[2] / n)


class CellSpec(_Spec):
    """The physical set-up. `compliance_n_mm` here is the *real* spring of the tool mount."""

    scene: Literal["duet_cell"] = "duet_cell"
    workpiece: str = Field(
        description="built-in workpiece name (see `duet scenes`) or a mesh path (STL/OBJ/GLB) "
        "relative to the preset file"
    )
    workpiece_params: dict[str, int | float] = Field(default_factory=dict)
    mesh_unit: Literal["m", "mm", "inch"] = Field(
        default="m", description="length unit of a mesh file's coordinates (mesh workpieces only)"
    )
    seam_plane: SeamPlaneSpec | None = Field(
        default=None, description="metrics only: the seam of a mesh workpiece, as a section"
    )
    holder: Literal["table", "part_arm"] = "table"
    workpiece_pose: PoseSpec = Field(
        default_factory=PoseSpec, description="workpiece frame in the holder frame"
    )
    part_arm_base_offset: BaseOffsetSpec = Field(
        default_factory=BaseOffsetSpec,
        description="simulation only: the part arm's true base pose in its nominal base frame",
    )
    part_arm_base_model: Literal["calibrated", "nominal"] = Field(
        default="calibrated",
        description="the controller's part-arm base pose: the accepted calibration stored for "
        "this cell (the nominal pose when none is stored), or always the nominal pose",
    )
    tool: Literal["stylus", "burr"] = "stylus"
    compliance_n_mm: PositiveFloat = 5.0
    friction: NonNegFloat = 0.1
    control_period_ms: Annotated[int, Field(ge=1, le=20)] = 4
    servo_delay_samples: Annotated[int, Field(ge=0, le=5)] = 1
    servo_lag_ms: Annotated[float, Field(ge=0, le=50)] = 4.0
    sensor_noise_n: NonNegFloat = 0.0
    seed: int = 0
    cutting: CuttingSpec = Field(default_factory=CuttingSpec)

    @model_validator(mode="after")
    def _mesh_unit_for_meshes(self) -> CellSpec:
        if self.mesh_unit != "m" and not self.workpiece.lower().endswith(MESH_SUFFIXES):
            raise ValueError(
                f"mesh_unit {self.mesh_unit!r} applies to a mesh file ({', '.join(MESH_SUFFIXES)}); "
                f"{self.workpiece!r} is a built-in workpiece: leave mesh_unit at 'm'"
            )
        return self

    @property
    def mesh_scale(self) -> float:
        """Metres per unit of the mesh file."""
        return MESH_UNIT_M[self.mesh_unit]


class StartSpec(_Spec):
    """Where the run starts: the tool point's pose in the workpiece frame (solved by IK)."""

    tool_in_workpiece: PoseSpec
    part_arm_deg: tuple[float, float, float, float, float, float] | None = Field(
        default=None, description="part-arm joints A1..A6 at the start; the home pose if absent"
    )


class TranslationDirection(_Spec):
    """One translational direction: exactly one of a velocity [mm/s] or a force [N]."""

    velocity_mm_s: float | None = None
    force_n: float | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> TranslationDirection:
        if (self.velocity_mm_s is None) == (self.force_n is None):
            raise ValueError(
                "set exactly one of velocity_mm_s (velocity-controlled) or force_n "
                "(force-controlled)"
            )
        return self

    @property
    def is_force(self) -> bool:
        return self.force_n is not None


class RotationDirection(_Spec):
    """One rotational direction: exactly one of a velocity [deg/s] or a torque [N·m]."""

    velocity_deg_s: float | None = None
    torque_nm: float | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> RotationDirection:
        if (self.velocity_deg_s is None) == (self.torque_nm is None):
            raise ValueError(
                "set exactly one of velocity_deg_s (velocity-controlled) or torque_nm "
                "(force-controlled)"
            )
        return self

    @property
    def is_force(self) -> bool:
        return self.torque_nm is not None


def _v(mm_s: float = 0.0) -> TranslationDirection:
    return TranslationDirection(velocity_mm_s=mm_s)


def _w(deg_s: float = 0.0) -> RotationDirection:
    return RotationDirection(velocity_deg_s=deg_s)


class DirectionsSpec(_Spec):
    """The direction table of the task frame: x y z (translation), rx ry rz (rotation)."""

    x: TranslationDirection = Field(default_factory=_v)
    y: TranslationDirection = Field(default_factory=_v)
    z: TranslationDirection = Field(default_factory=_v)
    rx: RotationDirection = Field(default_factory=_w)
    ry: RotationDirection = Field(default_factory=_w)
    rz: RotationDirection = Field(default_factory=_w)


class TaskFrameSpec(_Spec):
    """The task frame of a move, and the one meaning of its pose.

    `pose` is the task frame's pose, absolute, in the frame it is attached to:
    - `workpiece`: in the workpiece frame. The frame stays where it was taught on the part (and
      moves with the part when the part arm moves it): at the move's start the controller runs
      exactly this frame. This is what clicking on the part in the workbench gives.
    - `tool`: in the tool-point frame (the ball's / cutter's centre, z along the tool's axis).
      The frame moves with the tool; tracking turns it with the tool, and a turn about the
      tool's own axis (which an axisymmetric tool does not need to make) turns only the frame —
      that turn (the frame spin) is kept from move to move, as a turn of A6 would be.

    It is never an offset applied on top of whatever frame was running before the move
    (schema version 1 did that; `task_library.migration` rewrites such files).
    """

    attached_to: Literal["tool", "workpiece"] = "tool"
    pose: PoseSpec = Field(default_factory=PoseSpec)


class TrackingSpec(_Spec):
    """Turn the task frame onto the measured contour.

    on `velocity`: the tangent from the measured tool velocity (robust to friction);
    on `force`: the normal from the measured contact force; `both`: both.
    The gain is K_tr [1/s]; keep it about 0.5–1× the force gain (DESIGN of the controller).
    """

    mode: Literal["off", "velocity", "force", "both"] = "off"
    axes: list[Literal["rx", "ry", "rz"]] = Field(
        default_factory=lambda: ["rz"],
        description="rotations tracking may turn the frame about: ['rz'] for a 2-D contour in the "
        "task xy plane, more for 3-D",
        min_length=1,
    )
    gain_per_s: PositiveFloat = 8.0  # = the default force gain (K_tr ≈ k_f)
    chord_mm: Annotated[float, Field(gt=0, le=20)] = Field(
        default=1.5, description="travel over which the tangent is measured (noise vs lag)"
    )
    feedforward: bool = Field(
        default=True, description="curvature feed-forward (integral of the tracking rate)"
    )


class GainsSpec(_Spec):
    """force_gain_per_s is k_f: one force direction closes with time constant 1/k_f.
    compliance_n_mm is the controller's *model* of the tool compliance (K_c)."""

    force_gain_per_s: Annotated[float, Field(gt=0, le=100)] = 8.0
    compliance_n_mm: PositiveFloat = 5.0
    torque_gain_per_s: Annotated[float, Field(gt=0, le=100)] = 4.0
    rotational_compliance_nm_deg: PositiveFloat = 0.5


class FeedAdaptationSpec(_Spec):
    """Adapt the feed (the speed of the velocity-controlled direction `axis`) to keep the
    measured force resisting it at `cutting_force_n` (ABB: FC SpeedChange). The law is
    normalised, v ← v·(1 + γ·dt·(F_d − F)/F_d): its loop gain does not depend on the burr."""

    enabled: bool = False
    axis: Literal["x", "y", "z"] = "x"
    cutting_force_n: PositiveFloat = 4.0
    gain_per_s: Annotated[float, Field(gt=0, le=50)] = Field(
        default=3.0, description="γ: the feed loop closes at about this rate [1/s]"
    )
    min_feed_mm_s: PositiveFloat = 1.0
    max_feed_mm_s: PositiveFloat = 30.0
    max_feed_accel_mm_s2: PositiveFloat = 50.0
    filter_ms: Annotated[float, Field(ge=0, le=1000)] = Field(
        default=30.0, description="low-pass of the measured force (sensor and tooth ripple)"
    )

    @model_validator(mode="after")
    def _range(self) -> FeedAdaptationSpec:
        if self.min_feed_mm_s > self.max_feed_mm_s:
            raise ValueError("min_feed_mm_s must not exceed max_feed_mm_s")
        return self


class LimitsSpec(_Spec):
    max_force_n: PositiveFloat = 60.0
    max_speed_mm_s: PositiveFloat = 100.0
    max_angular_speed_deg_s: PositiveFloat = 60.0
    joint_margin_stop: Annotated[float, Field(ge=0, lt=0.5)] = Field(
        default=0.01,
        description="stop when a joint comes this close to a limit (fraction of range)",
    )


class StopSpec(_Spec):
    """When a move is done. Only measurable things: the seam is never an input.

    Every condition that is set takes part; `combine` says whether any one or all of them end the
    move. `force_*` compare the magnitude of the measured contact force [N].
    """

    combine: Literal["any", "all"] = "any"
    force_above_n: PositiveFloat | None = None
    force_below_n: PositiveFloat | None = None
    distance_mm: PositiveFloat | None = None
    angle_deg: PositiveFloat | None = None
    closed_loop: bool = Field(
        default=False, description="back near the start point after turning at least 270°"
    )
    time_s: PositiveFloat | None = None
    contact_lost: bool = False

    @property
    def any_set(self) -> bool:
        return any(v not in (None, False) for k, v in self.model_dump().items() if k != "combine")


class MoveSpec(_Spec):
    name: str = Field(pattern=NAME_PATTERN)
    task_frame: TaskFrameSpec = Field(default_factory=TaskFrameSpec)
    directions: DirectionsSpec = Field(default_factory=DirectionsSpec)
    tracking: TrackingSpec = Field(default_factory=TrackingSpec)
    gains: GainsSpec = Field(default_factory=GainsSpec)
    limits: LimitsSpec = Field(default_factory=LimitsSpec)
    stop: StopSpec = Field(default_factory=StopSpec)
    feed: FeedAdaptationSpec = Field(default_factory=FeedAdaptationSpec)
    require_contact: bool = Field(
        default=False, description="losing contact during this move ends the run: contact_lost"
    )
    contact_threshold_n: PositiveFloat = 2.0
    max_duration_s: Annotated[float, Field(gt=0, le=3600)] = 60.0

    @model_validator(mode="after")
    def _check(self) -> MoveSpec:
        if not self.stop.any_set:
            raise ValueError("stop: set at least one stop condition (e.g. time_s)")
        if self.feed.enabled and getattr(self.directions, self.feed.axis).is_force:
            raise ValueError(
                f"feed.axis {self.feed.axis!r} is force-controlled; the feed must be a "
                "velocity-controlled direction"
            )
        if self.tracking.mode != "off":
            if self.task_frame.attached_to != "tool":
                raise ValueError(
                    "tracking turns the task frame with the tool along the contour: attach the "
                    "frame to the tool (task_frame.attached_to = 'tool'), or set tracking.mode = "
                    "'off' for a frame that stays where it was taught on the workpiece"
                )
            d = self.directions
            if not any(getattr(d, a).is_force for a in TRANSLATIONS):
                raise ValueError(
                    "tracking needs a force-controlled translational direction (the normal)"
                )
            forced = [a for a in self.tracking.axes if getattr(d, a).is_force]
            if forced:
                raise ValueError(
                    f"tracking.axes {forced} are force-controlled; tracking may only turn "
                    "velocity-controlled rotations"
                )
        return self


class ObjectivesSpec(_Spec):
    """Secondary objectives in the null space, each a gain (0 = off)."""

    joint_limits: NonNegFloat = 1.0
    posture: NonNegFloat = Field(
        default=0.0,
        description="pull A1, A2, A3, A5 of each arm back towards the start configuration: "
        "keeps the pair from drifting in the relative task's null space (A4/A6 may wind)",
    )
    shoulder: NonNegFloat = 0.0
    elbow: NonNegFloat = 0.0
    wrist: NonNegFloat = 0.0
    manipulability: NonNegFloat = 0.0


class PartMotionSpec(_Spec):
    """Feedforward mode: the part arm turns the part about an axis given in the workpiece frame,
    through `pivot_in_workpiece_mm` (e.g. the gripper's axis when the part sits off-centre)."""

    axis_in_workpiece: Vec3 = (0.0, 0.0, 1.0)
    pivot_in_workpiece_mm: Vec3 = (0.0, 0.0, 0.0)
    speed_deg_s: float = 0.0
    feedforward_to_tool: bool = Field(
        default=True,
        description="add the part's twist to the tool arm's command (off: the force loop absorbs it)",
    )

    @field_validator("axis_in_workpiece")
    @classmethod
    def _unit(cls, v: Vec3) -> Vec3:
        n = math.sqrt(sum(c * c for c in v))
        if n < 1e-9:
            raise ValueError("axis must be non-zero")
        return (v[0] / n, v[1] / n, v[2] / n)


class RedundancySpec(_Spec):
    """How the relative motion is shared between the arms.

    single: the tool arm alone (part arm still); relative: both arms resolve the relative task
    with weights (motion share) and null-space objectives; feedforward: the part arm runs
    `part_motion`, the tool arm adds the part's twist to its own command.
    """

    mode: Literal["single", "relative", "feedforward"] = "single"
    tool_arm_weight: Annotated[float, Field(gt=0, le=1000)] = 1.0
    part_arm_weight: Annotated[float, Field(gt=0, le=1000)] = 1.0
    damping_max: Annotated[float, Field(ge=0, le=1)] = 0.05
    singular_value_threshold: Annotated[float, Field(gt=0, le=1)] = 0.05
    min_manipulability: NonNegFloat = Field(
        default=0.0, description="stop with outcome `singularity` below this (per arm); 0 = off"
    )
    objectives: ObjectivesSpec = Field(default_factory=ObjectivesSpec)
    part_motion: PartMotionSpec = Field(default_factory=PartMotionSpec)


class Preset(_Spec):
    """One task: a file in the task library."""

    schema_version: Literal[2] = SCHEMA_VERSION
    name: str = Field(pattern=NAME_PATTERN)
    description: str = ""
    cell: CellSpec
    start: StartSpec
    redundancy: RedundancySpec = Field(default_factory=RedundancySpec)
    moves: list[MoveSpec] = Field(min_length=1, max_length=50)

    @model_validator(mode="after")
    def _unique_moves(self) -> Preset:
        names = [m.name for m in self.moves]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"moves: names must be unique, repeated: {dup}")
        return self


def json_schema() -> dict:
    """The JSON Schema of a preset file (for editors and API clients)."""
    return Preset.model_json_schema()
