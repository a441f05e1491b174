"""Controller kinematics of the two arms as one 12-joint manipulator (pinocchio).

The pinocchio model is built joint by joint from `scenes.arms` — the same dataclasses the MuJoCo
cell is generated from — instead of `pin.buildModelFromMJCF`, whose parser (pinocchio 4.1) reads
only the first top-level body and misplaces nested sites. `tests/test_kinematics_parity.py` keeps
the two models in agreement (poses and Jacobians ≤ 1e-9).

Configuration order: q = [tool_arm A1..A6, part_arm A1..A6] (rad). The tool's compliance is not
part of this model: the controller treats the tool as rigid at zero deflection.

Per tick the controller calls `update(q)`, which runs `pin.computeJointJacobians` (forward
kinematics + all joint Jacobians in one pass) and `pin.updateFramePlacements`; after that
`pose()` and `jacobian()` are cheap look-ups (`pin.getFrameJacobian`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from scenes.arms import ARM_NAMES, DEFAULT_LAYOUT, TOOLS, ArmSpec, CellLayout, Pose, ToolSpec

_JOINT_MODEL = {"x": pin.JointModelRX, "y": pin.JointModelRY, "z": pin.JointModelRZ}
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _se3(p: Pose) -> pin.SE3:
    return pin.SE3(p.rotation, p.translation)


@dataclass(frozen=True)
class ArmIndex:
    """Where one arm's joints sit in the 12-vector."""

    name: str
    cols: slice
    spec: ArmSpec


class DualArmModel:
    """Pinocchio model of both arms, with named frames for every place the controller needs.

    Frames: `{arm}/flange`, `{arm}/wrist_centre`, `tool_arm/ft_site`, `tool_arm/tool_point`,
    `part_arm/holder`, `table/fixture`, and `workpiece` (on the part arm's holder or the table).
    """

    def __init__(
        self,
        *,
        layout: CellLayout = DEFAULT_LAYOUT,
        tool: ToolSpec = TOOLS["stylus"],
        holder: str = "table",
        workpiece_in_holder: Pose = Pose(),
    ) -> None:
        self.layout = layout
        self.tool = tool
        self.holder = holder
        model = pin.Model()
        self.arms: dict[str, ArmIndex] = {}
        for k, name in enumerate(ARM_NAMES):
            arm = layout.arm(name)
            self.arms[name] = ArmIndex(name, slice(6 * k, 6 * k + 6), arm)
            parent = 0
            placement = _se3(layout.base(name))
            for j in arm.joints:
                placement = placement * pin.SE3(np.eye(3), np.array(j.origin_m))
                parent = model.addJoint(
                    parent,
                    _JOINT_MODEL[j.axis](),
                    placement,
                    f"{name}/{j.name}",
                    np.array([1e4]),
                    np.array([j.max_velocity_rad_s]),
                    np.array([j.lower_rad]),
                    np.array([j.upper_rad]),
                )
                com = (np.array(j.link_from_m) + np.array(j.link_to_m)) / 2
                model.appendBodyToJoint(
                    parent,
                    pin.Inertia.FromSphere(j.link_mass_kg, j.link_radius_m),
                    pin.SE3(np.eye(3), com),
                )
                placement = pin.SE3.Identity()
            flange = _se3(arm.flange_in_a6)
            self._add_frame(model, f"{name}/flange", parent, flange)
            self._add_frame(model, f"{name}/wrist_centre", parent, pin.SE3.Identity())
            if name == "tool_arm":
                self._add_frame(
                    model, "tool_arm/ft_site", parent, flange * _se3(tool.sensor_in_flange)
                )
                self._add_frame(
                    model, "tool_arm/tool_point", parent, flange * _se3(tool.tool_point_in_flange)
                )
            else:
                holder_se3 = flange * _se3(layout.holder_in_flange)
                self._add_frame(model, "part_arm/holder", parent, holder_se3)
                if holder == "part_arm":
                    self._add_frame(
                        model, "workpiece", parent, holder_se3 * _se3(workpiece_in_holder)
                    )
        self._add_frame(model, "table/fixture", 0, _se3(layout.fixture))
        if holder == "table":
            self._add_frame(model, "workpiece", 0, _se3(layout.fixture) * _se3(workpiece_in_holder))
        self.model = model
        self.data = model.createData()
        # the frame placements' vector, looked up once: `data.oMf` builds a new proxy per access
        # (~1 µs, as much as a frame Jacobian); the vector itself is updated in place
        self._oMf = self.data.oMf
        self.frame_ids = {f.name: i for i, f in enumerate(model.frames)}
        # a frame's translation and rotation are numpy views of its placement in that vector
        # (eigenpy returns references): made once per frame they follow every `update`, where
        # making them per call costs ~1.5 µs each, ~5–9 µs in the tick between MuJoCo's steps
        self._translations: dict[str, np.ndarray] = {}
        self._rotations: dict[str, np.ndarray] = {}
        # (6, 12) every joint's motion axis as a twist at the world origin, world axes (filled
        # by `update`; a view, like the placements): a frame's Jacobian is its arm's columns
        # shifted to the frame's origin (`spatial.frame_jacobian_into`), no pinocchio call
        self.joint_jacobians_world = self.data.J
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()
        self.velocity_limit = model.velocityLimit.copy()
        for a in (self.lower, self.upper, self.velocity_limit):
            a.setflags(write=False)
        self.joint_names = tuple(model.names[1:])

    @staticmethod
    def _add_frame(model: pin.Model, name: str, joint: int, placement: pin.SE3) -> None:
        parent_frame = model.getFrameId(model.names[joint]) if joint else 0
        model.addFrame(pin.Frame(name, joint, parent_frame, placement, pin.FrameType.OP_FRAME))

    @property
    def nq(self) -> int:
        return self.model.nq

    def home(self) -> np.ndarray:
        return np.concatenate([self.layout.tool_arm.home_rad, self.layout.part_arm.home_rad])

    def update(self, q: np.ndarray) -> None:
        """Forward kinematics and all joint Jacobians for configuration q (12,) [rad]."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)

    def pose(self, frame: str) -> np.ndarray:
        """T_world_frame (4, 4) from the last `update`."""
        return self._oMf[self.frame_ids[frame]].homogeneous

    def position(self, frame: str) -> np.ndarray:
        """(3,) frame origin, world [m]: a view that follows `update` (copy to keep a value)."""
        v = self._translations.get(frame)
        if v is None:
            v = self._translations[frame] = self._oMf[self.frame_ids[frame]].translation
        return v

    def rotation(self, frame: str) -> np.ndarray:
        """(3, 3) R_world_frame: a view that follows `update` (copy to keep a value)."""
        v = self._rotations.get(frame)
        if v is None:
            v = self._rotations[frame] = self._oMf[self.frame_ids[frame]].rotation
        return v

    def columns(self, frame: str) -> tuple[int, int]:
        """(first, end): the velocity columns of the joints that move `frame` (its arm's; (0, 0)
        for a frame fixed in the world)."""
        joint = self.model.frames[self.frame_ids[frame]].parentJoint
        cols = [self.model.joints[j].idx_v for j in self.model.supports[joint] if j > 0]
        if not cols:
            return (0, 0)
        assert cols == list(range(cols[0], cols[-1] + 1)), "a serial chain's columns"
        return (cols[0], cols[-1] + 1)

    def jacobian(self, frame: str) -> np.ndarray:
        """(6, 12) Jacobian of `frame`: twist [v; ω] at the frame origin, world axes."""
        return pin.getFrameJacobian(self.model, self.data, self.frame_ids[frame], _LWA)

    def forward(self, q: np.ndarray, frame: str) -> np.ndarray:
        """Convenience (not for the hot path): update + pose."""
        self.update(q)
        return self.pose(frame).copy()
