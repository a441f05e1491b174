"""Pinocchio (controller) and MuJoCo (plant) must agree on every frame the controller uses."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from scenes.arms import Pose
from scenes.cell_mjcf import CellOptions
from scenes.rotations import rpy_to_matrix
from server.cell.mujoco_cell import CellConfig, MujocoCell
from server.control.kinematics import DualArmModel

# (pinocchio frame, MuJoCo site)
FRAMES = [
    ("tool_arm/flange", "tool_arm/flange"),
    ("tool_arm/ft_site", "tool_arm/ft_site"),
    ("tool_arm/tool_point", "tool_arm/tool_point"),
    ("part_arm/flange", "part_arm/flange"),
    ("part_arm/holder", "part_arm/holder"),
    ("table/fixture", "table/fixture"),
    ("workpiece", "workpiece/frame"),
]


def _random_q(model: DualArmModel, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(model.lower, model.upper)


@pytest.mark.parametrize("holder", ["table", "part_arm"])
@pytest.mark.parametrize("tool", ["stylus", "burr"])
def test_poses_and_jacobians_agree(plate, rng, holder, tool):
    wp_pose = Pose.from_matrix(
        np.block(
            [
                [rpy_to_matrix((0.1, -0.2, 0.3)), np.array([[0.01], [0.02], [0.03]])],
                [np.zeros((1, 3)), np.ones((1, 1))],
            ]
        )
    )
    cell = MujocoCell(
        CellConfig(plate, CellOptions(tool=tool, holder=holder, workpiece_in_holder=wp_pose))
    )
    kin = DualArmModel(tool=cell.config.cell.tool_spec, holder=holder, workpiece_in_holder=wp_pose)
    m, d = cell.model, cell.data
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    worst_pose, worst_jac = 0.0, 0.0
    for _ in range(200 if (holder, tool) == ("part_arm", "stylus") else 50):
        q = _random_q(kin, rng)
        d.qpos[:] = 0.0
        d.qpos[cell._qadr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        kin.update(q)
        for frame, site in FRAMES:
            sid = m.site(site).id
            T = kin.pose(frame)
            worst_pose = max(
                worst_pose,
                np.abs(T[:3, 3] - d.site_xpos[sid]).max(),
                np.abs(T[:3, :3] - d.site_xmat[sid].reshape(3, 3)).max(),
            )
            mujoco.mj_jacSite(m, d, jacp, jacr, sid)
            J_mj = np.vstack([jacp[:, cell._dadr], jacr[:, cell._dadr]])
            worst_jac = max(worst_jac, np.abs(kin.jacobian(frame) - J_mj).max())
    assert worst_pose <= 1e-9
    assert worst_jac <= 1e-9


def _log3(R: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    return pin.log3(R)


def test_jacobians_match_finite_differences(rng):
    """Every frame Jacobian against central differences on SE(3) (rotation via log3)."""
    kin = DualArmModel(holder="part_arm")
    eps = 1e-6
    for _ in range(20):
        q = _random_q(kin, rng)
        for frame, _ in FRAMES:
            kin.update(q)
            J = kin.jacobian(frame).copy()
            T0 = kin.pose(frame).copy()
            J_fd = np.zeros_like(J)
            for i in range(kin.nq):
                dq = np.zeros(kin.nq)
                dq[i] = eps
                Tp = kin.forward(q + dq, frame)
                Tm = kin.forward(q - dq, frame)
                J_fd[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * eps)
                # world-axes angular velocity: log(R(q+dq) R(q-dq)^T) / 2eps
                J_fd[3:, i] = _log3(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * eps)
            assert np.abs(J - J_fd).max() < 1e-6, frame
            assert T0.shape == (4, 4)
