"""The one description of the cell's kinematics: arms, tools, bases, table.

Both the MuJoCo cell (`scenes/cell_mjcf.py`) and the controller's pinocchio model
(`server/control/kinematics.py`) are built from these dataclasses, so a robot's geometry, joint
limits and frames are written down exactly once. Pure Python + numpy: no mujoco, no pinocchio.

Arm convention (each arm in its own base frame: x forward, z up). A 6R arm with a spherical wrist,
KUKA-like. Zero pose: upper arm up, forearm horizontal pointing +x, flange pointing +x.
A1 about z, A2 and A3 about y (positive tilts forward/down), A4 about the forearm (x),
A5 about y, A6 about x. At zero every joint frame is axis-aligned with the base frame; the
flange frame is turned so that its z axis points out of the flange (tool direction).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from scenes.rotations import rot_y, rpy_to_matrix

Axis = Literal["x", "y", "z"]
ARM_NAMES = ("tool_arm", "part_arm")
JOINT_NAMES = ("A1", "A2", "A3", "A4", "A5", "A6")


@dataclass(frozen=True)
class Pose:
    """A rigid transform: position [m] and rotation matrix. `T_a_b` reads 'frame b in frame a'."""

    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    R: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    @staticmethod
    def from_xyz_rpy(xyz_m, rpy_rad=(0.0, 0.0, 0.0)) -> Pose:
        R = rpy_to_matrix(rpy_rad)
        return Pose(tuple(float(v) for v in xyz_m), tuple(tuple(float(v) for v in r) for r in R))

    @staticmethod
    def from_matrix(T: np.ndarray) -> Pose:
        T = np.asarray(T, dtype=float)
        return Pose(
            tuple(float(v) for v in T[:3, 3]), tuple(tuple(float(v) for v in r) for r in T[:3, :3])
        )

    @property
    def rotation(self) -> np.ndarray:
        return np.array(self.R, dtype=float)

    @property
    def translation(self) -> np.ndarray:
        return np.array(self.xyz_m, dtype=float)

    def matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.translation
        return T

    def __matmul__(self, other: Pose) -> Pose:
        return Pose.from_matrix(self.matrix() @ other.matrix())


@dataclass(frozen=True)
class JointSpec:
    """One revolute joint and the link it moves.

    origin_m: the joint's position in the previous joint's frame (at zero configuration; all joint
    frames are axis-aligned with the arm base at zero). The link geometry is a capsule from
    `link_from_m` to `link_to_m` in this joint's frame.
    """

    name: str
    axis: Axis
    origin_m: tuple[float, float, float]
    lower_rad: float
    upper_rad: float
    max_velocity_rad_s: float
    link_mass_kg: float
    link_from_m: tuple[float, float, float]
    link_to_m: tuple[float, float, float]
    link_radius_m: float

    @property
    def range_rad(self) -> float:
        return self.upper_rad - self.lower_rad


@dataclass(frozen=True)
class ArmSpec:
    """A 6R industrial arm. Lengths after KUKA's naming: d1 shoulder height, a1 shoulder offset,
    a2 upper arm, a3 forearm offset, d4 forearm length to the wrist centre, d6 wrist→flange."""

    name: str
    d1: float
    a1: float
    a2: float
    a3: float
    d4: float
    d6: float
    lower_deg: tuple[float, ...]
    upper_deg: tuple[float, ...]
    max_velocity_deg_s: tuple[float, ...]
    link_masses_kg: tuple[float, ...]
    link_radii_m: tuple[float, ...]
    home_deg: tuple[float, ...]

    @property
    def joints(self) -> tuple[JointSpec, ...]:
        d1, a1, a2, a3, d4 = self.d1, self.a1, self.a2, self.a3, self.d4
        j4_x = 0.35 * d4  # A4 sits part-way along the forearm; its axis is the forearm
        origins = [
            (0.0, 0.0, 0.0),
            (a1, 0.0, d1),
            (0.0, 0.0, a2),
            (j4_x, 0.0, a3),
            (d4 - j4_x, 0.0, 0.0),
            (0.0, 0.0, 0.0),
        ]
        links = [
            ((0.0, 0.0, 0.15), (a1, 0.0, d1)),
            ((0.0, 0.0, 0.0), (0.0, 0.0, a2)),
            ((0.0, 0.0, 0.0), (j4_x, 0.0, a3)),
            ((0.0, 0.0, 0.0), (d4 - j4_x - 0.08, 0.0, 0.0)),
            ((-0.02, 0.0, 0.0), (0.02, 0.0, 0.0)),
            ((0.0, 0.0, 0.0), (self.d6, 0.0, 0.0)),
        ]
        axes: tuple[Axis, ...] = ("z", "y", "y", "x", "y", "x")
        out = []
        for i in range(6):
            out.append(
                JointSpec(
                    name=JOINT_NAMES[i],
                    axis=axes[i],
                    origin_m=origins[i],
                    lower_rad=float(np.deg2rad(self.lower_deg[i])),
                    upper_rad=float(np.deg2rad(self.upper_deg[i])),
                    max_velocity_rad_s=float(np.deg2rad(self.max_velocity_deg_s[i])),
                    link_mass_kg=self.link_masses_kg[i],
                    link_from_m=links[i][0],
                    link_to_m=links[i][1],
                    link_radius_m=self.link_radii_m[i],
                )
            )
        return tuple(out)

    @property
    def flange_in_a6(self) -> Pose:
        """Flange frame in the A6 joint frame: d6 along the wrist axis, z turned onto that axis."""
        return Pose((self.d6, 0.0, 0.0), tuple(map(tuple, rot_y(np.pi / 2))))

    @property
    def lower_rad(self) -> np.ndarray:
        return np.deg2rad(np.array(self.lower_deg))

    @property
    def upper_rad(self) -> np.ndarray:
        return np.deg2rad(np.array(self.upper_deg))

    @property
    def home_rad(self) -> np.ndarray:
        return np.deg2rad(np.array(self.home_deg))


_KUKA_LOWER = (-185.0, -65.0, -210.0, -350.0, -130.0, -350.0)
_KUKA_UPPER = (185.0, 125.0, 66.0, 350.0, 130.0, 350.0)

TOOL_ARM = ArmSpec(
    name="tool_arm",
    d1=0.675,
    a1=0.26,
    a2=0.68,
    a3=0.035,
    d4=0.67,
    d6=0.115,
    lower_deg=_KUKA_LOWER,
    upper_deg=_KUKA_UPPER,
    max_velocity_deg_s=(120.0, 115.0, 120.0, 190.0, 180.0, 260.0),
    link_masses_kg=(60.0, 40.0, 25.0, 12.0, 5.0, 2.0),
    link_radii_m=(0.14, 0.10, 0.09, 0.075, 0.065, 0.045),
    home_deg=(0.0, -20.0, 20.0, 0.0, 90.0, 0.0),
)

# The part arm: a larger sibling (the thesis paired a KUKA 361 with a KUKA 160).
PART_ARM = ArmSpec(
    name="part_arm",
    d1=0.75,
    a1=0.30,
    a2=0.80,
    a3=0.04,
    d4=0.78,
    d6=0.14,
    lower_deg=_KUKA_LOWER,
    upper_deg=_KUKA_UPPER,
    max_velocity_deg_s=(100.0, 100.0, 100.0, 160.0, 150.0, 220.0),
    link_masses_kg=(90.0, 60.0, 35.0, 15.0, 7.0, 3.0),
    link_radii_m=(0.16, 0.12, 0.10, 0.085, 0.075, 0.055),
    home_deg=(0.0, -20.0, 20.0, 0.0, 90.0, 0.0),
)


@dataclass(frozen=True)
class ToolSpec:
    """What sits on the tool arm's flange, along the flange z axis.

    flange → F/T sensor (measuring plane at `sensor_offset_m`) → passive compliance (three damped
    translational springs) → tool body. The tool point is the centre of the ball / the burr's
    cutting point, `tool_length_m` beyond the compliance. The controller model has no compliance:
    it treats the tool as rigid at zero deflection.
    """

    name: str
    sensor_offset_m: float
    compliance_offset_m: float
    tool_length_m: float
    tip_radius_m: float
    tool_mass_kg: float
    kind: Literal["stylus", "burr"]

    carrier_mass_kg: float = 0.15
    shank_mass_fraction: float = 0.8  # the rest of tool_mass_kg sits in the tip
    # the stem between compliance and tip, as it collides: thinner than the ball / cutter head
    stem_radius_m: float = 0.002

    @property
    def payload_mass_kg(self) -> float:
        """Everything beyond the sensor's measuring plane (what the sensor weighs in free air)."""
        return self.carrier_mass_kg + self.tool_mass_kg

    @property
    def payload_com_in_sensor_m(self) -> np.ndarray:
        """Centre of mass of the payload in the sensor frame at zero compliance deflection."""
        co, tl, r = self.compliance_offset_m, self.tool_length_m, self.tip_radius_m
        parts = [
            (self.carrier_mass_kg, co / 2),
            (self.tool_mass_kg * self.shank_mass_fraction, co + (tl - r) / 2),
            (self.tool_mass_kg * (1 - self.shank_mass_fraction), co + tl),
        ]
        z = sum(m * zc for m, zc in parts) / self.payload_mass_kg
        return np.array([0.0, 0.0, z])

    @property
    def tool_point_in_flange(self) -> Pose:
        return Pose(
            (0.0, 0.0, self.sensor_offset_m + self.compliance_offset_m + self.tool_length_m)
        )

    @property
    def sensor_in_flange(self) -> Pose:
        return Pose((0.0, 0.0, self.sensor_offset_m))

    @property
    def tool_point_in_sensor(self) -> Pose:
        return Pose((0.0, 0.0, self.compliance_offset_m + self.tool_length_m))


TOOLS = {
    "stylus": ToolSpec("stylus", 0.035, 0.04, 0.16, 0.005, 0.45, "stylus"),
    # a Ø10 mm ball on a Ø4 mm stem; a Ø12 mm burr on the usual Ø6 mm shank
    "burr": ToolSpec("burr", 0.035, 0.04, 0.20, 0.006, 1.2, "burr", stem_radius_m=0.003),
}


@dataclass(frozen=True)
class CellLayout:
    """Where everything stands, in the world frame (z up, floor at z = 0).

    The tool arm stands at the origin facing +x; the part arm 1.9 m away facing it. The table
    with its fixture stands to the side of the line between them.
    """

    tool_arm: ArmSpec = TOOL_ARM
    part_arm: ArmSpec = PART_ARM
    tool_arm_base: Pose = field(default_factory=Pose)
    part_arm_base: Pose = field(
        default_factory=lambda: Pose.from_xyz_rpy((1.9, 0.0, 0.0), (0.0, 0.0, np.pi))
    )
    table_top_center: Pose = field(default_factory=lambda: Pose.from_xyz_rpy((1.0, -0.8, 0.55)))
    table_size_m: tuple[float, float, float] = (0.6, 0.5, 0.55)
    fixture_height_m: float = 0.05
    holder_length_m: float = 0.06

    @property
    def fixture(self) -> Pose:
        """Fixture frame: the workpiece mount on the table (z up)."""
        return self.table_top_center @ Pose((0.0, 0.0, self.fixture_height_m))

    @property
    def holder_in_flange(self) -> Pose:
        """Part-arm holder frame in its flange frame: the workpiece mount, z out of the flange."""
        return Pose((0.0, 0.0, self.holder_length_m))

    def arm(self, name: str) -> ArmSpec:
        if name == "tool_arm":
            return self.tool_arm
        if name == "part_arm":
            return self.part_arm
        raise ValueError(f"unknown arm {name!r}; valid: {ARM_NAMES}")

    def base(self, name: str) -> Pose:
        return self.tool_arm_base if name == "tool_arm" else self.part_arm_base

    def with_part_arm_base(self, base: Pose) -> CellLayout:
        return replace(self, part_arm_base=base)


DEFAULT_LAYOUT = CellLayout()
