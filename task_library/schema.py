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

# 2: task-frame poses are absolute; 3: tracking.curvature_model defaults to true
# (task_library.migration reads 1 and 2)
SCHEMA_VERSION = 3

NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$"
TRANSLATIONS = ("x", "y", "z")
ROTATIONS = ("rx", "ry", "rz")
AXES = TRANSLATIONS + ROTATIONS

# Bounds on everything that sizes work or reaches the physics: a preset (or an API request) must
# not be able to ask for hours of simulation, gigabytes of telemetry or a 1e300 m part. They are
# wide enough for any real cell; the error of a value outside them names the bound.
MAX_MOVES = 50
MAX_MOVE_DURATION_S = 900.0
MAX_RUN_DURATION_S = 900.0  # the sum of the moves' max_duration_s: a run's simulated time
MAX_TELEMETRY_ROWS = 300_000  # sum of max_duration_s / control period (one row per period)
MAX_WORKPIECE_PARAMS = 16
MAX_WORKPIECE_PARAM_ABS = 1e4  # generic; each generator narrows its own (scenes.workpieces)
MAX_SEED = 2**32 - 1
MAX_POSITION_MM = 5000.0  # the cell is ~3 m across
MAX_SPEED_MM_S = 2000.0
MAX_ANGULAR_SPEED_DEG_S = 720.0
MAX_FORCE_N = 2000.0
MAX_TORQUE_NM = 200.0
MAX_GAIN = 1000.0

Vec3 = tuple[float, float, float]
MESH_SUFFIXES = (".stl", ".obj", ".glb")
MESH_UNIT_M = {"m": 1.0, "mm": 1e-3, "inch": 0.0254}
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]
Gain = Annotated[float, Field(ge=0, le=MAX_GAIN)]
PositionMM = Annotated[float, Field(ge=-MAX_POSITION_MM, le=MAX_POSITION_MM)]
AngleDeg = Annotated[float, Field(ge=-720, le=720)]
Vec3mm = tuple[PositionMM, PositionMM, PositionMM]
Vec3deg = tuple[AngleDeg, AngleDeg, AngleDeg]
_DirectionComponent = Annotated[float, Field(ge=-1e3, le=1e3)]
Direction3 = tuple[_DirectionComponent, _DirectionComponent, _DirectionComponent]  # normalised
Seed = Annotated[int, Field(ge=0, le=MAX_SEED)]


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

    xyz_mm: Vec3mm = (0.0, 0.0, 0.0)
    rpy_deg: Vec3deg = (0.0, 0.0, 0.0)
    random_mm: Annotated[float, Field(ge=0, le=100)] = 0.0
    random_deg: Annotated[float, Field(ge=0, le=10)] = 0.0
    random_seed: Seed = 0


class PoseSpec(_Spec):
    """A pose: position [mm] and fixed-axis roll-pitch-yaw [deg] (R = Rz·Ry·Rx)."""

    xyz_mm: Vec3mm = (0.0, 0.0, 0.0)
    rpy_deg: Vec3deg = (0.0, 0.0, 0.0)


class CuttingSpec(_Spec):
    """The burr cutter's process (docs/deburring.md). The spindle runs whenever the tool is the
    burr cutter; the cutting force is u · (burr section) · feed / (ω · r), r the cutter radius, its
    thrust k_n times that, and the burr carries the cutter until it is cut: the cutter removes at
    most ω·r/(k_n·u) m³ per second per newton it presses with (server/cell/cutting.py)."""

    specific_energy_j_mm3: Annotated[float, Field(gt=0, le=20)] = Field(
        default=2.0, description="u: steel ≈ 2–3, aluminium ≈ 0.7 J/mm³"
    )
    spindle_rpm: Annotated[float, Field(gt=0, le=100000)] = 12000.0
    normal_ratio: Annotated[float, Field(ge=0, le=5)] = Field(
        default=0.5,
        description="k_n: thrust (normal) / tangential cutting force; sets the removal rate per "
        "newton of normal force, ω·r/(k_n·u)",
    )
    teeth: Annotated[int, Field(ge=1, le=64)] = 6
    ripple_fraction: Annotated[float, Field(ge=0, le=1)] = Field(
        default=0.1, description="force ripple at the tooth-passing frequency (fraction)"
    )


class SensorSpec(_Spec):
    """The F/T sensor's imperfections (simulation only; defaults: an ATI Gamma SI-130-10 class
    sensor, see server/cell/ft_sensor.py). `scale` multiplies bias, drift and noise together."""

    scale: Annotated[float, Field(ge=0, le=10)] = 1.0
    bandwidth_hz: Annotated[float, Field(ge=0, le=10000)] = Field(
        default=200.0, description="first-order low-pass of the sensor electronics; 0 = none"
    )


class ModelErrorSpec(_Spec):
    """Simulation only: how far the real cell differs from what the controller is told.

    The plant's spring is `compliance_n_mm` × (1 + compliance_fraction); its servo lags
    `servo_lag_ms` + extra_lag_ms and delays `servo_delay_samples` + extra_delay_samples, while
    the controller assumes the nominal figures. Each joint's encoder zero is off by a random
    angle of RMS `joint_offset_deg` (a mastering error). The tool carries an extra mass the
    tool's catalogue data does not list (cable, clamp screws) at `tool_extra_mass_in_tool_mm`."""

    compliance_fraction: Annotated[float, Field(ge=-0.5, le=0.5)] = 0.1
    extra_lag_ms: Annotated[float, Field(ge=0, le=20)] = 2.0
    extra_delay_samples: Annotated[int, Field(ge=0, le=3)] = 1
    joint_offset_deg: Annotated[float, Field(ge=0, le=0.5)] = 0.01
    tool_extra_mass_g: Annotated[float, Field(ge=0, le=2000)] = 120.0
    tool_extra_mass_in_tool_mm: Vec3 = (20.0, 0.0, 30.0)


class _PlaneSpec(_Spec):
    """A plane through `point_mm` with a unit `normal` (normalised on load)."""

    point_mm: Vec3mm
    normal: Direction3

    @field_validator("normal")
    @classmethod
    def _unit(cls, v: Vec3) -> Vec3:
        n = math.sqrt(sum(c * c for c in v))
        if n < 1e-9:
            raise ValueError("normal must be non-zero")
        return (v[0] / n, v[1] / n, v[2] / n)


class SeamPlaneSpec(_PlaneSpec):
    """Metrics only: a mesh has no seam of its own; its section by this plane (the loop nearest
    `point_mm`) is taken as the seam. The taught contour task sets it: the plane through the
    click, square to the axis the contour turns about (workpiece frame)."""


class CellSpec(_Spec):
    """The physical set-up. `compliance_n_mm` here is the *real* spring of the tool mount."""

    scene: Literal["duet_cell"] = "duet_cell"
    workpiece: str = Field(
        description="built-in workpiece name (see `duet scenes`) or a mesh path (STL/OBJ/GLB) "
        "relative to the preset file"
    )
    workpiece_params: dict[
        Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]{0,63}$")],
        Annotated[int | float, Field(ge=-MAX_WORKPIECE_PARAM_ABS, le=MAX_WORKPIECE_PARAM_ABS)],
    ] = Field(
        default_factory=dict,
        max_length=MAX_WORKPIECE_PARAMS,
        description="a built-in workpiece's parameters (see `duet scenes`); each generator "
        "checks its own ranges",
    )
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
    compliance_n_mm: Annotated[float, Field(gt=0, le=1000)] = 5.0
    friction: Annotated[float, Field(ge=0, le=2)] = 0.1
    control_period_ms: Annotated[int, Field(ge=1, le=20)] = 4
    servo_delay_samples: Annotated[int, Field(ge=0, le=5)] = 1
    servo_lag_ms: Annotated[float, Field(ge=0, le=50)] = 4.0
    sensor_noise_n: Annotated[float, Field(ge=0, le=100)] = Field(
        default=0.0, description="extra white noise [N] on top of the sensor model's own"
    )
    seed: Seed = 0
    cutting: CuttingSpec = Field(default_factory=CuttingSpec)
    ideal: bool = Field(
        default=False,
        description="the ideal cell: a perfect sensor, no model error, and a controller that "
        "knows the plant's payload exactly (for comparison with the realistic default)",
    )
    sensor: SensorSpec = Field(default_factory=SensorSpec)
    model_error: ModelErrorSpec = Field(default_factory=ModelErrorSpec)
    payload_model: Literal["identified", "nominal"] = Field(
        default="identified",
        description="the controller's tool mass and centre of mass: the accepted identification "
        "stored for this cell (identified before the run when none is stored), or the tool's "
        "catalogue data",
    )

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
    part_arm_deg: tuple[AngleDeg, AngleDeg, AngleDeg, AngleDeg, AngleDeg, AngleDeg] | None = Field(
        default=None, description="part-arm joints A1..A6 at the start; the home pose if absent"
    )


class TranslationDirection(_Spec):
    """One translational direction: exactly one of a velocity [mm/s] or a force [N]."""

    velocity_mm_s: Annotated[float, Field(ge=-MAX_SPEED_MM_S, le=MAX_SPEED_MM_S)] | None = None
    force_n: Annotated[float, Field(ge=-MAX_FORCE_N, le=MAX_FORCE_N)] | None = None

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

    velocity_deg_s: (
        Annotated[float, Field(ge=-MAX_ANGULAR_SPEED_DEG_S, le=MAX_ANGULAR_SPEED_DEG_S)] | None
    ) = None
    torque_nm: Annotated[float, Field(ge=-MAX_TORQUE_NM, le=MAX_TORQUE_NM)] | None = None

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
    The gain is K_tr [1/s]; keep it about 0.5–1× the force gain (docs/tuning.md).
    """

    mode: Literal["off", "velocity", "force", "both"] = "off"
    axes: list[Literal["rx", "ry", "rz"]] = Field(
        default_factory=lambda: ["rz"],
        description="rotations tracking may turn the frame about: ['rz'] for a 2-D contour in the "
        "task xy plane, more for 3-D",
        min_length=1,
    )
    gain_per_s: Annotated[float, Field(gt=0, le=100)] = 8.0  # = the default force gain (K_tr ≈ k_f)
    chord_mm: Annotated[float, Field(gt=0, le=20)] = Field(
        default=1.5, description="travel over which the tangent is measured (noise vs lag)"
    )
    feedforward: bool = Field(
        default=True, description="curvature feed-forward (integral of the tracking rate)"
    )
    curvature_model: bool = Field(
        default=True,
        description="feed-forward and speed look-ahead from a Kalman estimate of the contour's "
        "curvature (docs/tracking.md: curvature-aware tracking) instead of the integral of the "
        "error; the default since schema version 3. It applies to a move tracking on velocity "
        "about one axis (a contour turning about one axis, 2-D or round a part's axis: every "
        "shipped "
        "tracking preset). With more than one tracked axis (3-D tracking), or tracking on force "
        "alone, the feed-forward is the integral whatever this says, so the default for a 3-D "
        "move is the integral: the filter estimates one heading along the path, [θ, κ, κ'] "
        "about a fixed axis, while a frame tracking a space curve turns about two or three axes "
        "at once (curvature and torsion), which one heading cannot represent; the integral "
        "works per axis. false: the integral on every move",
    )


class GainsSpec(_Spec):
    """force_gain_per_s is k_f: one force direction closes with time constant 1/k_f.
    compliance_n_mm is the controller's *model* of the tool compliance (K_c)."""

    force_gain_per_s: Annotated[float, Field(gt=0, le=100)] = 8.0
    compliance_n_mm: Annotated[float, Field(gt=0, le=1000)] = 5.0
    torque_gain_per_s: Annotated[float, Field(gt=0, le=100)] = 4.0
    rotational_compliance_nm_deg: Annotated[float, Field(gt=0, le=1000)] = 0.5


class FeedAdaptationSpec(_Spec):
    """Adapt the feed (the speed of the velocity-controlled direction `axis`) to keep the
    measured force resisting it at `cutting_force_n` (ABB: FC SpeedChange). The law is
    normalised, v ← v·(1 + γ·dt·(F_d − F)/F_d): its loop gain does not depend on the burr."""

    enabled: bool = False
    axis: Literal["x", "y", "z"] = "x"
    cutting_force_n: Annotated[float, Field(gt=0, le=MAX_FORCE_N)] = 4.0
    gain_per_s: Annotated[float, Field(gt=0, le=50)] = Field(
        default=3.0, description="γ: the feed loop closes at about this rate [1/s]"
    )
    min_feed_mm_s: Annotated[float, Field(gt=0, le=MAX_SPEED_MM_S)] = 1.0
    max_feed_mm_s: Annotated[float, Field(gt=0, le=MAX_SPEED_MM_S)] = 30.0
    max_feed_accel_mm_s2: Annotated[float, Field(gt=0, le=1e5)] = 50.0
    filter_ms: Annotated[float, Field(ge=0, le=1000)] = Field(
        default=30.0, description="low-pass of the measured force (sensor and tooth ripple)"
    )

    @model_validator(mode="after")
    def _range(self) -> FeedAdaptationSpec:
        if self.min_feed_mm_s > self.max_feed_mm_s:
            raise ValueError("min_feed_mm_s must not exceed max_feed_mm_s")
        return self


class LimitsSpec(_Spec):
    max_force_n: Annotated[float, Field(gt=0, le=MAX_FORCE_N)] = 60.0
    max_speed_mm_s: Annotated[float, Field(gt=0, le=MAX_SPEED_MM_S)] = 100.0
    max_angular_speed_deg_s: Annotated[float, Field(gt=0, le=MAX_ANGULAR_SPEED_DEG_S)] = 60.0
    joint_margin_stop: Annotated[float, Field(ge=0, lt=0.5)] = Field(
        default=0.01,
        description="stop when a joint comes this close to a limit (fraction of range)",
    )


END_PLANE_RADIUS_MM = 30.0  # `past_plane` counts a crossing this close to its point only


class EndPlaneSpec(_PlaneSpec):
    """A plane in the workpiece frame: through `point_mm`, `normal` pointing the way the task
    origin crosses it (normalised on load)."""


class StopSpec(_Spec):
    """When a move is done. Only measurable things: the seam is never an input.

    Every condition that is set takes part; `combine` says whether any one or all of them end the
    move. `force_*` compare the magnitude of the measured contact force [N].
    """

    combine: Literal["any", "all"] = "any"
    force_above_n: Annotated[float, Field(gt=0, le=MAX_FORCE_N)] | None = None
    force_below_n: Annotated[float, Field(gt=0, le=MAX_FORCE_N)] | None = None
    distance_mm: Annotated[float, Field(gt=0, le=1e5)] | None = Field(
        default=None,
        description="travel of the task origin along the velocity-controlled directions [mm]",
    )
    angle_deg: Annotated[float, Field(gt=0, le=36000)] | None = None
    closed_loop: bool = Field(
        default=False, description="back near the start point after turning at least 270°"
    )
    time_s: Annotated[float, Field(gt=0, le=MAX_MOVE_DURATION_S)] | None = None
    contact_lost: bool = False
    contour_end_after_mm: Annotated[float, Field(gt=0, le=1e5)] | None = Field(
        default=None,
        description="the end of an open contour: contact lost (for the contact watch's 50 ms, "
        "so the move must `require_contact`) after at least this much travel [mm] ends the move "
        "`completed` ('the contour ended'); lost before it, the run ends `contact_lost`",
    )
    past_plane: EndPlaneSpec | None = Field(
        default=None,
        description="the task origin has crossed this plane (workpiece frame) along its normal, "
        f"within {END_PLANE_RADIUS_MM:g} mm of `point_mm` (an end point clicked on the contour: "
        "the plane through it square to the direction of travel there)",
    )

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
    contact_threshold_n: Annotated[float, Field(gt=0, le=MAX_FORCE_N)] = 2.0
    max_duration_s: Annotated[float, Field(gt=0, le=MAX_MOVE_DURATION_S)] = 60.0

    @model_validator(mode="after")
    def _check(self) -> MoveSpec:
        if not self.stop.any_set:
            raise ValueError("stop: set at least one stop condition (e.g. time_s)")
        if self.stop.contour_end_after_mm is not None and not self.require_contact:
            raise ValueError(
                "stop.contour_end_after_mm ends the move where the contact watch finds contact "
                "lost: set require_contact = true (losing contact before that travel is then "
                "`contact_lost`)"
            )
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

    joint_limits: Gain = 1.0
    posture: Gain = Field(
        default=0.0,
        description="pull A1, A2, A3, A5 of each arm back towards the start configuration: "
        "keeps the pair from drifting in the relative task's null space (A4/A6 may wind)",
    )
    shoulder: Gain = 0.0
    elbow: Gain = 0.0
    wrist: Gain = 0.0
    manipulability: Gain = 0.0


class PartMotionSpec(_Spec):
    """Feedforward mode: the part arm turns the part about an axis given in the workpiece frame,
    through `pivot_in_workpiece_mm` (e.g. the gripper's axis when the part sits off-centre)."""

    axis_in_workpiece: Direction3 = (0.0, 0.0, 1.0)
    pivot_in_workpiece_mm: Vec3mm = (0.0, 0.0, 0.0)
    speed_deg_s: Annotated[
        float, Field(ge=-MAX_ANGULAR_SPEED_DEG_S, le=MAX_ANGULAR_SPEED_DEG_S)
    ] = 0.0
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
    min_manipulability: Annotated[float, Field(ge=0, le=10)] = Field(
        default=0.0, description="stop with outcome `singularity` below this (per arm); 0 = off"
    )
    objectives: ObjectivesSpec = Field(default_factory=ObjectivesSpec)
    part_motion: PartMotionSpec = Field(default_factory=PartMotionSpec)


class Preset(_Spec):
    """One task: a file in the task library."""

    schema_version: Literal[3] = SCHEMA_VERSION
    name: str = Field(pattern=NAME_PATTERN)
    description: str = Field(default="", max_length=4000)
    cell: CellSpec
    start: StartSpec
    redundancy: RedundancySpec = Field(default_factory=RedundancySpec)
    moves: list[MoveSpec] = Field(min_length=1, max_length=MAX_MOVES)

    @model_validator(mode="after")
    def _unique_moves(self) -> Preset:
        names = [m.name for m in self.moves]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"moves: names must be unique, repeated: {dup}")
        return self

    @model_validator(mode="after")
    def _bounded_run(self) -> Preset:
        total_s = sum(m.max_duration_s for m in self.moves)
        if total_s > MAX_RUN_DURATION_S:
            raise ValueError(
                f"moves: the moves' max_duration_s add up to {total_s:g} s; a run may last at "
                f"most {MAX_RUN_DURATION_S:g} s of simulated time"
            )
        rows = total_s / (self.cell.control_period_ms * 1e-3)
        if rows > MAX_TELEMETRY_ROWS:
            raise ValueError(
                f"moves: {total_s:g} s at cell.control_period_ms={self.cell.control_period_ms} "
                f"would record {rows:.0f} telemetry rows; at most {MAX_TELEMETRY_ROWS} (shorten "
                "the moves' max_duration_s or lengthen the control period)"
            )
        return self


def json_schema() -> dict:
    """The JSON Schema of a preset file (for editors and API clients)."""
    return Preset.model_json_schema()
