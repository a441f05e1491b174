"""The compiled pass composes the stages as their own APIs do: one tick's report against the
stages called one by one (`task_frame.measure`, the hybrid law, the world twist, the redundancy
resolver, the arm monitor, the velocity limiter) on the same state."""

from __future__ import annotations

import numpy as np
import pytest

from server.control import control_pass as cp
from server.control.hybrid_law import hybrid_twist_into, world_twist_into
from server.control.kinematics import DualArmModel
from server.control.move import compile_move
from server.control.spatial import frame_jacobian_into
from server.control.task_controller import TaskController
from server.control.task_frame import measure
from task_library.schema import (
    DirectionsSpec,
    LimitsSpec,
    MoveSpec,
    RedundancySpec,
    RotationDirection,
    StopSpec,
    TranslationDirection,
)

DT = 0.004
FRAMES = ("tool_arm/tool_point", "workpiece", "tool_arm/wrist_centre", "part_arm/wrist_centre")


@pytest.fixture(scope="module")
def kin() -> DualArmModel:
    return DualArmModel(holder="part_arm")


def _q(seed: int) -> np.ndarray:
    q0 = np.deg2rad([10, -20, 20, 5, 60, 0, 170, -15, 25, 0, 50, 10])
    return q0 + np.random.default_rng(seed).uniform(-0.3, 0.3, 12)


@pytest.mark.parametrize("seed", range(5))
def test_frame_jacobians_from_the_joints_are_pinocchios(kin, seed):
    """A frame's Jacobian is its arm's joint twists shifted to its origin; the other arm's
    columns are zero."""
    kin.update(_q(seed))
    for frame in FRAMES:
        out = np.full((6, 12), np.nan)
        frame_jacobian_into(kin.joint_jacobians_world, kin.columns(frame), kin.position(frame), out)
        np.testing.assert_allclose(out, kin.jacobian(frame), atol=1e-12, err_msg=frame)
    assert kin.columns("tool_arm/tool_point") == (0, 6)
    assert kin.columns("workpiece") == (6, 12)


def _controller(kin: DualArmModel, mode: str) -> TaskController:
    """A move pressing along z (force), feeding along x and turning about z (velocity)."""
    ctl = TaskController(kin, kin.tool, RedundancySpec(mode=mode), DT)
    move = compile_move(
        MoveSpec(
            name="press_and_feed",
            directions=DirectionsSpec(
                x=TranslationDirection(velocity_mm_s=20.0),
                z=TranslationDirection(force_n=5.0),
                rz=RotationDirection(velocity_deg_s=10.0),
            ),
            stop=StopSpec(distance_mm=100.0),
            limits=LimitsSpec(max_force_n=40.0),
        )
    )
    q = _q(0)
    ctl.tare(np.zeros(6), q)
    ctl.start_move(move, q)
    return ctl


@pytest.mark.parametrize("mode", ["relative", "single"])
def test_a_tick_is_the_stages_composed(kin, mode):
    ctl = _controller(kin, mode)
    q = _q(0)
    qd = np.random.default_rng(1).normal(0.0, 0.05, 12)
    kin.update(q)
    R_s = kin.rotation("tool_arm/ft_site")
    raw = ctl.estimator.gravity_reading(R_s) + ctl.estimator.bias
    raw[:3] -= R_s.T @ np.array([0.0, 0.0, 3.0])  # the tool pushes 3 N along world z
    est, move, frame = ctl.estimator, ctl.move, ctl.frame

    # the stages one by one, at the tick's state (nothing ticked yet in this move)
    tp = "tool_arm/tool_point"
    m = measure(
        frame, kin.rotation(tp), kin.position(tp), kin.jacobian(tp), kin.rotation("workpiece"),
        kin.position("workpiece"), kin.jacobian("workpiece"), qd, raw, est.bias,
        (est.mass_kg, est.com_m), -kin.tool.tool_point_in_sensor.translation,
        move.contact_threshold_n,
    )  # fmt: skip
    t_cmd, t_world = np.empty(6), np.empty(6)
    hybrid_twist_into(move.velocity_part, move.force_gain, move.setpoint, m.wrench, 1.0, t_cmd)
    spin = world_twist_into(
        t_cmd, move.max_speed_m_s, move.max_rate_rad_s, m.on_tool,
        np.array(frame.z_tool_in_task), m.R, t_world,
    )  # fmt: skip
    res = ctl.redundancy.resolve(m.J_rel, t_world, q, m.R_w_wp)  # (holds its null-space term)
    conditions, _ = ctl.monitor.conditions(q)
    spin_before = frame.spin_rad

    rep = ctl.tick(q, qd, raw)
    assert rep.outcome is None and rep.contact
    np.testing.assert_allclose(rep.R_world_task, m.R, atol=1e-14)
    np.testing.assert_allclose(rep.p_world_task, m.p, atol=1e-14)
    np.testing.assert_allclose(rep.wrench_task, m.wrench, atol=1e-12)
    np.testing.assert_allclose(rep.twist_meas_task, m.twist, atol=1e-12)
    assert rep.force_n == pytest.approx(m.force_n, abs=1e-12)
    np.testing.assert_allclose(rep.twist_cmd_task, t_cmd, atol=1e-12)
    assert frame.spin_rad == pytest.approx(spin_before + spin * DT, abs=1e-15)
    assert rep.damping == pytest.approx(res.damping, abs=1e-12)
    assert rep.sigma_min == pytest.approx(res.sigma_min, abs=1e-12)
    assert rep.motion_share == pytest.approx(res.motion_share, abs=1e-12)
    assert rep.conditions.tool_arm == pytest.approx(conditions.tool_arm, abs=1e-12)
    if mode == "single":  # the part arm stands still: neither moves nor is re-assessed
        assert rep.qd_cmd[6:].tolist() == [0.0] * 6
    # from rest the limiter scales the resolved command as a whole: same direction
    s = float(rep.qd_cmd @ res.qd) / float(res.qd @ res.qd)
    assert 0.0 < s <= 1.0
    np.testing.assert_allclose(rep.qd_cmd, s * res.qd, atol=1e-12)
    assert float(np.abs(rep.qd_cmd).max()) == pytest.approx(8.0 * DT)  # the acceleration step


def test_the_pass_touches_nothing_on_a_non_finite_measurement(kin):
    ctl = _controller(kin, "relative")
    q = _q(0)
    before = [a.copy() for a in (ctl.frame.state, ctl.limiter.qd_prev, ctl.override.state)]
    rep = ctl.tick(q, np.full(12, np.inf), np.zeros(6))
    assert (rep.outcome, rep.reason) == ("aborted", "non-finite measurement")
    after = [ctl.frame.state, ctl.limiter.qd_prev, ctl.override.state]
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)
    assert rep.values.shape == (cp.OUT_WIDTH,)
