"""Generate the MuJoCo model (MJCF text) of the two-arm cell from `scenes/arms.py`.

The arms are driven like industrial robots: a stiff joint position servo (MuJoCo `position`
actuators, gravity compensated links, large reflected motor inertia as `armature`) whose reference
the cell integrates from joint-velocity commands. Only the tool's passive compliance (three damped
slide joints) and the contacts are "soft".

Collision classes (contype bits; a pair collides when one's contype meets the other's
conaffinity): 1 = the tool tip, 2 = the tool arm (links, sensor housing, compliance carrier, tool
shank), 4 = the part arm (links, holder), 8 = the table top, 16 = the workpiece. The tip touches
the workpiece (the planned contact), the table and the part arm; the tool arm touches the part
arm, the table and the workpiece; the part arm the table and a workpiece on the table. No arm
collides with itself (neighbouring capsules overlap by design), and the part arm's wrist never
with the part it holds (`<exclude>`). Arm geoms carry gap = `clearance_margin_m` and margin 0.
Measured on MuJoCo 4.0.1: a pair's margin and gap are the *sums* of the two geoms' values, a
contact is listed when dist < margin + gap and active only when dist < margin. So every pair with
an arm geom closer than the gap is listed as an *inactive* contact (no force until they touch),
which is how the cell measures clearances without a distance query per pair (the cell turns
the gap on for the last physics step of each control period only, the one whose contact list it
scans: the near pairs' extra collision tests in the other steps change no force); the tip ↔
workpiece contact keeps margin = gap = 0 (a margin here would push before the surfaces touch).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from scenes.arms import (
    DEFAULT_LAYOUT,
    TOOLS,
    ArmSpec,
    CellLayout,
    Pose,
    ToolSpec,
)
from scenes.rotations import matrix_to_quat_wxyz
from scenes.workpiece import Workpiece

Holder = Literal["table", "part_arm"]

TIP_BIT, TOOL_ARM_BIT, PART_ARM_BIT, TABLE_BIT, WORKPIECE_BIT = 1, 2, 4, 8, 16
_TIP_AFFINITY = PART_ARM_BIT | TABLE_BIT | WORKPIECE_BIT
_TOOL_ARM_AFFINITY = PART_ARM_BIT | TABLE_BIT | WORKPIECE_BIT

# Servo tuning. Reflected motor inertia dominates an industrial joint (gear ratios ~100+), which
# makes the joint inertia nearly configuration independent and lets one kp/kv pair hold everywhere:
# ω_servo ≈ 150 rad/s, ζ ≈ 0.8–1 with the link inertia on top (a stiff inner servo).
_ARMATURE_KG_M2 = (30.0, 30.0, 20.0, 2.0, 2.0, 1.0)
_KP_NM_RAD = (1.5e6, 1.5e6, 1.0e6, 6.75e4, 6.75e4, 3.4e4)
_KV_NMS_RAD = (1.5e4, 1.5e4, 1.0e4, 7.2e2, 7.2e2, 3.6e2)


@dataclass(frozen=True)
class CellOptions:
    """Everything that changes the generated model. Stiffness in N/m, damping in N·s/m."""

    tool: str = "stylus"
    holder: Holder = "table"
    workpiece_in_holder: Pose = Pose()
    compliance_n_m: float = 5000.0
    compliance_damping_ratio: float = 0.7
    friction: float = 0.1
    timestep_s: float = 0.001
    layout: CellLayout = DEFAULT_LAYOUT
    # mass the tool's catalogue data does not list (cable, clamp screws), in the tool body frame
    tool_extra_mass_kg: float = 0.0
    tool_extra_mass_in_tool_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    clearance_margin_m: float = 0.05
    # False: the arms, the tool's stem and the holder collide with nothing (the tip still touches
    # the part and the table) — the cell before arm collisions. Only the base calibration uses
    # it: its joint moves between touches are not planned around the artifact and its holder.
    arm_collisions: bool = True

    @property
    def tool_spec(self) -> ToolSpec:
        return TOOLS[self.tool]


def servo_gains(joint_index: int) -> tuple[float, float]:
    """(kp [N·m/rad], kv [N·m·s/rad]) of the position servo of joint A{joint_index+1}."""
    return _KP_NM_RAD[joint_index], _KV_NMS_RAD[joint_index]


def _v(x) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(x))


def _pose_attrs(p: Pose) -> str:
    return f'pos="{_v(p.translation)}" quat="{_v(matrix_to_quat_wxyz(p.rotation))}"'


_AXIS = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}


def _margin(m: float) -> str:
    return f'margin="0" gap="{m:.9g}"'


def _arm_xml(
    arm: ArmSpec, base: Pose, tool_xml: str, bit: int, affinity: int, margin_m: float
) -> str:
    """Nested bodies of one arm; `tool_xml` goes inside the last link, in the flange frame."""
    p = arm.name
    rgba = "0.95 0.55 0.1 1" if p == "tool_arm" else "0.2 0.45 0.8 1"
    open_tags = [
        f'<body name="{p}/base" {_pose_attrs(base)}>',
        f'<geom name="{p}/pedestal" type="cylinder" size="0.2 0.075" pos="0 0 0.075" '
        f'rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0" mass="200"/>',
    ]
    for i, j in enumerate(arm.joints):
        open_tags.append(f'<body name="{p}/link{i + 1}" pos="{_v(j.origin_m)}" gravcomp="1">')
        open_tags.append(
            f'<joint name="{p}/{j.name}" axis="{_AXIS[j.axis]}" range="{j.lower_rad:.9g} '
            f'{j.upper_rad:.9g}" armature="{_ARMATURE_KG_M2[i]}" damping="1"/>'
        )
        a, b = np.array(j.link_from_m), np.array(j.link_to_m)
        if np.linalg.norm(b - a) < 1e-6:
            geom = f'type="sphere" size="{j.link_radius_m}" pos="{_v(a)}"'
        else:
            geom = f'type="capsule" size="{j.link_radius_m}" fromto="{_v(a)} {_v(b)}"'
        open_tags.append(
            f'<geom name="{p}/link{i + 1}" {geom} mass="{j.link_mass_kg}" rgba="{rgba}" '
            f'contype="{bit}" conaffinity="{affinity}" {_margin(margin_m)}/>'
        )
    flange = arm.flange_in_a6
    open_tags.append(f'<site name="{p}/flange" {_pose_attrs(flange)} size="0.01"/>')
    open_tags.append(f'<body name="{p}/flange_body" {_pose_attrs(flange)}>{tool_xml}</body>')
    return "\n".join(open_tags) + "\n" + "</body>" * (len(arm.joints) + 1)


def _tool_xml(tool: ToolSpec, opts: CellOptions) -> str:
    """flange → F/T sensor → compliance (3 slides) → tool. All in the flange frame, along z."""
    m_after = tool.payload_mass_kg  # the compliance carrier moves with the tool
    damping = 2.0 * opts.compliance_damping_ratio * np.sqrt(opts.compliance_n_m * m_after)
    slides = "".join(
        f'<joint name="tool_arm/compliance_{ax}" type="slide" axis="{_AXIS[ax]}" '
        f'stiffness="{opts.compliance_n_m:.9g}" damping="{damping:.9g}" springref="0" '
        f'range="-0.02 0.02" limited="true"/>'
        for ax in "xyz"
    )
    so, co, tl, r = (
        tool.sensor_offset_m,
        tool.compliance_offset_m,
        tool.tool_length_m,
        tool.tip_radius_m,
    )
    tip_rgba = "0.8 0.8 0.85 1" if tool.kind == "stylus" else "0.9 0.75 0.2 1"
    arm_bit, arm_affinity = (TOOL_ARM_BIT, _TOOL_ARM_AFFINITY) if opts.arm_collisions else (0, 0)
    tip_affinity = _TIP_AFFINITY if opts.arm_collisions else TABLE_BIT | WORKPIECE_BIT
    arm_col = f'contype="{arm_bit}" conaffinity="{arm_affinity}" ' + _margin(
        opts.clearance_margin_m
    )
    # the stem's collision capsule ends where the ball / cutter begins (its cap inside the tip)
    rs = tool.stem_radius_m
    stem_end = tl - r - rs + 1e-4
    extra = ""
    if opts.tool_extra_mass_kg > 0:
        extra = (
            f'<geom name="tool_arm/tool_extra_mass" type="sphere" size="0.01" '
            f'pos="{_v(opts.tool_extra_mass_in_tool_m)}" rgba="0.2 0.2 0.2 1" contype="0" '
            f'conaffinity="0" mass="{opts.tool_extra_mass_kg:.9g}"/>'
        )
    return f"""
<geom name="tool_arm/ft_housing" type="cylinder" size="0.045 {so / 2:.9g}" pos="0 0 {so / 2:.9g}"
      rgba="0.15 0.15 0.15 1" {arm_col} mass="0.6"/>
<body name="tool_arm/ft_sensor" pos="0 0 {so:.9g}">
  <site name="tool_arm/ft_site" size="0.012" rgba="1 0 0 1"/>
  <body name="tool_arm/compliance" pos="0 0 0">
    {slides}
    <geom name="tool_arm/compliance_carrier" type="cylinder" size="0.04 {co / 2:.9g}"
          pos="0 0 {co / 2:.9g}" rgba="0.5 0.5 0.5 1" {arm_col}
          mass="{tool.carrier_mass_kg:.9g}"/>
    <body name="tool_arm/tool" pos="0 0 {co:.9g}">
      <geom name="tool_arm/tool_shank" type="capsule" size="0.008" fromto="0 0 0 0 0 {tl - r:.9g}"
            rgba="0.6 0.6 0.65 1" contype="0" conaffinity="0" mass="{tool.tool_mass_kg * tool.shank_mass_fraction:.9g}"/>
      <geom name="tool_arm/tool_stem" type="capsule" size="{rs:.9g}"
            fromto="0 0 0 0 0 {stem_end:.9g}" rgba="0 0 0 0" {arm_col} mass="0"/>
      <geom name="tool_arm/tool_tip" type="sphere" size="{r:.9g}" pos="0 0 {tl:.9g}"
            rgba="{tip_rgba}" contype="{TIP_BIT}" conaffinity="{tip_affinity}" friction="{opts.friction:.9g} 0.005 0.0001"
            condim="3" solref="0.004 1" mass="{tool.tool_mass_kg * (1 - tool.shank_mass_fraction):.9g}"/>
      <site name="tool_arm/tool_point" pos="0 0 {tl:.9g}" size="0.004"/>
      {extra}
    </body>
  </body>
</body>"""


BURR_BODY = "workpiece/burr"
BURR_PARKED_M = (0.0, 0.0, -1.0)  # where the burr contact waits when no burr is under the cutter


def burr_contact_xml(width_m: float, length_m: float, friction: float) -> str:
    """The uncut burr under the burr cutter as MuJoCo material: a box that only the tool tip
    touches (contype 0, conaffinity = the tip's bit: no clearance or collision pair sees it), in
    a body welded to the workpiece. The cutting process (`server/cell/cutting.py`) moves the body
    each control period so that the box's top face (local +y) is the burr's support under the
    cutter; local x runs along the edge (half-length `length_m`), z across it (the burr's width)."""
    return (
        f'<body name="{BURR_BODY}" pos="{_v(BURR_PARKED_M)}">'
        f'<geom name="{BURR_BODY}" type="box" size="{length_m:.9g} 0.001 {width_m / 2:.9g}" '
        f'pos="0 -0.001 0" rgba="0.8 0.3 0.2 0" contype="0" conaffinity="{TIP_BIT}" '
        f'solref="0.004 1" mass="0" friction="{friction:.9g} 0.005 0.0001"/></body>'
    )


def _workpiece_xml(
    wp: Workpiece, pose: Pose, friction: float, affinity: int, extra: str = ""
) -> tuple[str, str]:
    """(assets, body) for the workpiece: one mesh asset + geom per convex collision piece, and
    `extra` bodies welded to it."""
    assets, geoms = [], []
    for k, piece in enumerate(wp.collision_pieces):
        assets.append(
            f'<mesh name="workpiece/piece{k}" vertex="{_v(piece.vertices)}" '
            f'face="{" ".join(str(int(i)) for i in np.ravel(piece.faces))}"/>'
        )
        geoms.append(
            f'<geom name="workpiece/piece{k}" type="mesh" mesh="workpiece/piece{k}" '
            f'rgba="0.75 0.75 0.7 1" contype="{WORKPIECE_BIT}" conaffinity="{affinity}" '
            f'solref="0.004 1" '
            # MuJoCo takes the larger friction of the two geoms: set it on both sides
            f'friction="{friction:.9g} 0.005 0.0001"/>'
        )
    lo, hi = wp.mesh.bounds
    c = (lo + hi) / 2
    body = (
        f'<body name="workpiece" {_pose_attrs(pose)}>'
        f'<inertial pos="{_v(c)}" mass="1.5" diaginertia="0.01 0.01 0.01"/>'
        f'<site name="workpiece/frame" size="0.01"/>' + "".join(geoms) + extra + "</body>"
    )
    return "\n".join(assets), body


def build_cell_xml(
    workpiece: Workpiece, opts: CellOptions = CellOptions(), *, steps_per_period: int
) -> str:
    """The whole cell as MJCF text. Names are prefixed `tool_arm/`, `part_arm/`, `workpiece/`.

    `steps_per_period`: physics steps per control period (N). The servo's control of each step
    and each step's sensor values pass through MuJoCo's history buffers
    (`server/cell/history.py`): the actuators keep N + 1 samples and read them (N − ½) steps
    late, the sensors record N."""
    lay = opts.layout
    n = steps_per_period
    actuator_history = f'nsample="{n + 1}" delay="{(n - 0.5) * opts.timestep_s:.9g}"'
    sensor_history = f'nsample="{n}"'
    tool = opts.tool_spec
    # a part the part arm holds can crash into the table; one clamped on the table rests on it
    wp_affinity = TABLE_BIT if opts.holder == "part_arm" else 0
    # the burr as material in contact (deburring): only for the burr cutter on an edge with a seam
    burr = tool.kind == "burr" and workpiece.seam is not None
    wp_assets, wp_body = _workpiece_xml(
        workpiece,
        opts.workpiece_in_holder,
        opts.friction,
        wp_affinity,
        burr_contact_xml(
            float(workpiece.params.get("burr_thickness_m", 0.002)), tool.tip_radius_m, opts.friction
        )
        if burr
        else "",
    )
    margin = opts.clearance_margin_m
    part_bit, part_affinity = (
        (PART_ARM_BIT, TABLE_BIT | WORKPIECE_BIT) if opts.arm_collisions else (0, 0)
    )
    tool_bit, tool_affinity = (TOOL_ARM_BIT, _TOOL_ARM_AFFINITY) if opts.arm_collisions else (0, 0)
    part_col = f'contype="{part_bit}" conaffinity="{part_affinity}" ' + _margin(margin)
    holder_xml = (
        f'<geom name="part_arm/holder" type="cylinder" size="0.06 {lay.holder_length_m / 2:.9g}" '
        f'pos="0 0 {lay.holder_length_m / 2:.9g}" rgba="0.25 0.25 0.3 1" {part_col} '
        f'mass="2"/>'
        f'<body name="part_arm/holder" pos="0 0 {lay.holder_length_m:.9g}">'
        f'<site name="part_arm/holder" size="0.01"/>'
        + (wp_body if opts.holder == "part_arm" else "")
        + "</body>"
    )
    tx, ty, tz = lay.table_size_m
    top = lay.table_top_center
    fixture_in_top = Pose((0.0, 0.0, lay.fixture_height_m))
    table_xml = (
        f'<body name="table" {_pose_attrs(top)}>'
        f'<geom name="table/top" type="box" size="{tx / 2} {ty / 2} 0.02" pos="0 0 -0.02" '
        f'rgba="0.55 0.45 0.35 1" contype="{TABLE_BIT}" conaffinity="0"/>'
        f'<geom name="table/leg" type="box" size="{tx / 2 - 0.05} {ty / 2 - 0.05} {(tz - 0.04) / 2}" '
        f'pos="0 0 {-(tz + 0.04) / 2}" rgba="0.4 0.35 0.3 1" contype="0" conaffinity="0"/>'
        f'<geom name="table/fixture" type="cylinder" size="0.05 {lay.fixture_height_m / 2}" '
        f'pos="0 0 {lay.fixture_height_m / 2}" rgba="0.3 0.3 0.35 1" contype="0" conaffinity="0"/>'
        f'<body name="table/fixture" {_pose_attrs(fixture_in_top)}>'
        f'<site name="table/fixture" size="0.01"/>'
        + (wp_body if opts.holder == "table" else "")
        + "</body></body>"
    )
    tool_arm = _arm_xml(
        lay.tool_arm,
        lay.tool_arm_base,
        _tool_xml(tool, opts),
        tool_bit,
        tool_affinity,
        margin,
    )
    part_arm = _arm_xml(
        lay.part_arm, lay.part_arm_base, holder_xml, part_bit, part_affinity, margin
    )
    # the gripper holds the part: its wrist and holder touch it by design
    excludes = (
        "".join(
            f'<exclude body1="{b}" body2="workpiece"/>'
            for b in ("part_arm/link5", "part_arm/link6", "part_arm/flange_body", "part_arm/holder")
        )
        if opts.holder == "part_arm"
        else ""
    )
    actuators = []
    for arm in (lay.tool_arm, lay.part_arm):
        for i, j in enumerate(arm.joints):
            kp, kv = servo_gains(i)
            actuators.append(
                f'<position name="{arm.name}/{j.name}" joint="{arm.name}/{j.name}" kp="{kp}" '
                f'kv="{kv}" inheritrange="1" {actuator_history}/>'
            )
    burr_sensor = (
        f'\n    <contact name="truth/tip_on_burr" geom1="tool_arm/tool_tip" geom2="{BURR_BODY}" '
        f'data="found force" reduce="netforce" num="1" {sensor_history}/>'
        if burr
        else ""
    )
    home_q = np.concatenate([lay.tool_arm.home_rad, np.zeros(3), lay.part_arm.home_rad])
    home_ctrl = np.concatenate([lay.tool_arm.home_rad, lay.part_arm.home_rad])
    return f"""<mujoco model="duet_cell">
  <compiler angle="radian" autolimits="true" inertiafromgeom="auto"/>
  <option timestep="{opts.timestep_s:.9g}" integrator="implicitfast" cone="elliptic" gravity="0 0 -9.81"/>
  <visual><global offwidth="1280" offheight="800"/></visual>
  <asset>{wp_assets}</asset>
  <worldbody>
    <light pos="0.9 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="4 4 0.1" rgba="0.85 0.85 0.85 1" contype="0"
          conaffinity="0"/>
    {table_xml}
    {tool_arm}
    {part_arm}
  </worldbody>
  <contact>{excludes}</contact>
  <actuator>{"".join(actuators)}</actuator>
  <sensor>
    <force name="tool_arm/ft_force" site="tool_arm/ft_site" {sensor_history}/>
    <torque name="tool_arm/ft_torque" site="tool_arm/ft_site" {sensor_history}/>
    <!-- simulation truth (metrics only): contacts found and the net force, world axes, that the
         tool tip exerts on the workpiece -->
    <contact name="truth/tip_on_workpiece" geom1="tool_arm/tool_tip" body2="workpiece"
             data="found force" reduce="netforce" num="1" {sensor_history}/>{burr_sensor}
  </sensor>
  <keyframe><key name="home" qpos="{_v(home_q)}" ctrl="{_v(home_ctrl)}"/></keyframe>
</mujoco>"""
