"""Each stage of the control tick on its own, with exact expected values, then the tick itself.

Stages: the compiled move (SI), the task frame (pose, relative Jacobian, wrench and twist in it),
the hybrid law (clamps, spin split), the tracker, redundancy resolution, safety and velocity
limits, stop conditions.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from scenes.rotations import rpy_to_matrix
from server.control.feed import FeedSettings
from server.control.hybrid_law import clamp_norm3, hybrid_twist, split_spin
from server.control.kinematics import DualArmModel
from server.control.move import compile_move, normal_axis, normal_sign, tangent_axis
from server.control.redundancy import MAX_NULLSPACE_RATE, RedundancyResolver, motion_share
from server.control.safety import (
    ContactWatch,
    SafetyLimits,
    SafetyMonitor,
    VelocityLimiter,
)
from server.control.spatial import shift_jacobian
from server.control.stop_conditions import (
    AngleTurned,
    ClosedLoop,
    ContactLost,
    DistanceTravelled,
    ForceAbove,
    ForceBelow,
    MoveProgress,
    StopRule,
    TimeElapsed,
    check_stop,
    closed_loop_met,
    compile_stop,
    is_met,
)
from server.control.task_controller import TaskController
from server.control.task_frame import (
    FrameOnAttachment,
    relative_jacobian,
    start_frame,
    task_pose,
    twist_in_task,
    wrench_in_task,
)
from server.control.tracking import ContactPointFilter, FrameTracker, SpeedOverride
from task_library.schema import (
    DirectionsSpec,
    FeedAdaptationSpec,
    GainsSpec,
    LimitsSpec,
    MoveSpec,
    PoseSpec,
    RedundancySpec,
    StopSpec,
    TaskFrameSpec,
    TrackingSpec,
    TranslationDirection,
)

DT = 0.004


def _track_move(**kw) -> MoveSpec:
    return MoveSpec(
        name="track",
        task_frame=TaskFrameSpec(pose=PoseSpec(xyz_mm=(0.0, 0.0, 10.0), rpy_deg=(0, 0, 90))),
        directions=DirectionsSpec(
            x=TranslationDirection(velocity_mm_s=20.0), z=TranslationDirection(force_n=-15.0)
        ),
        tracking=TrackingSpec(mode="velocity", axes=["rz"], chord_mm=2.0),
        gains=GainsSpec(force_gain_per_s=8.0, compliance_n_mm=5.0),
        limits=LimitsSpec(max_speed_mm_s=50.0, max_angular_speed_deg_s=45.0),
        stop=StopSpec(distance_mm=280.0, closed_loop=True, combine="any"),
        max_duration_s=30.0,
        **kw,
    )


# --- the compiled move ----------------------------------------------------------------------


def test_compiled_move_is_in_si_with_the_law_folded_in():
    m = compile_move(_track_move())
    assert m.setpoint.tolist() == [0.02, 0.0, -15.0, 0.0, 0.0, 0.0]
    assert m.force_mask.tolist() == [False, False, True, False, False, False]
    assert m.velocity_part.tolist() == [0.02, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert m.force_gain.tolist() == [0.0, 0.0, 8.0 / 5000.0, 0.0, 0.0, 0.0]
    assert m.compliance_m_n == 1.0 / 5000.0
    assert m.max_speed_m_s == 0.05
    assert m.max_rate_rad_s == math.radians(45.0)
    assert m.p_offset.tolist() == [0.0, 0.0, 0.01]
    np.testing.assert_allclose(m.R_offset, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    assert (m.tangent_axis, m.normal_axis, normal_sign(m)) == (0, 2, -1.0)
    assert m.tracking.rotation_mask == (False, False, True) and m.tracking.chord_m == 0.002
    assert m.stop == StopRule((DistanceTravelled(0.28), ClosedLoop()), "any", 30.0)
    assert m.feed is None
    with pytest.raises(ValueError):  # frozen: the tick cannot change its move
        m.setpoint[0] = 1.0


def test_the_normal_axis_is_the_largest_force_controlled_translation():
    mask = [True, False, True, False, False, False]
    assert normal_axis(mask, [3.0, 9.0, -5.0, 0, 0, 0]) == 2
    assert normal_axis(mask, [5.0, 9.0, -5.0, 0, 0, 0]) == 0  # the first of equals
    assert normal_axis([False] * 6, [1.0] * 6) is None
    assert tangent_axis(mask, [3.0, 9.0, -5.0, 0, 0, 0]) == 1
    assert tangent_axis([True] * 6, [1.0] * 6) == 0


# --- stop conditions ------------------------------------------------------------------------


def test_stop_table_compiles_to_one_type_per_kind_in_si():
    spec = StopSpec(
        force_above_n=5.0, force_below_n=1.0, distance_mm=20.0, angle_deg=90.0,
        closed_loop=True, time_s=2.0, contact_lost=True, combine="all",
    )  # fmt: skip
    rule = compile_stop(spec, 10.0)
    assert rule.conditions == (
        ForceAbove(5.0), ForceBelow(1.0), DistanceTravelled(0.02), AngleTurned(math.pi / 2),
        ClosedLoop(), TimeElapsed(2.0), ContactLost(),
    )  # fmt: skip
    assert [c.reason for c in rule.conditions] == [
        "force above 5.0 N", "force below 1.0 N", "20.0 mm travelled", "turned 90.0°",
        "back at the start after a closed loop", "2.0 s elapsed", "contact lost",
    ]  # fmt: skip


@pytest.mark.parametrize(
    ("cond", "kw", "expected"),
    [
        (ForceAbove(5.0), {"force_n": 5.5}, True),
        (ForceAbove(5.0), {"force_n": 5.0}, False),
        (ForceBelow(1.0), {"force_n": 0.5}, True),
        (DistanceTravelled(0.02), {"distance_m": 0.02}, True),
        (DistanceTravelled(0.02), {"distance_m": 0.0199}, False),
        (AngleTurned(1.0), {"angle_rad": 1.0}, True),
        (TimeElapsed(2.0), {"time_s": 1.996}, False),
        (ContactLost(), {"contact": False}, True),
        (ContactLost(), {"contact": True}, False),
    ],
)
def test_each_stop_condition(cond, kw, expected):
    progress = MoveProgress(
        time_s=kw.get("time_s", 0.0),
        distance_m=kw.get("distance_m", 0.0),
        angle_rad=kw.get("angle_rad", 0.0),
    )
    met = is_met(
        cond, force_n=kw.get("force_n", 0.0), contact=kw.get("contact", True),
        progress=progress, p_task_wp=(0.0, 0.0, 0.0),
    )  # fmt: skip
    assert met is expected


def test_an_unknown_stop_condition_is_refused():
    with pytest.raises(AssertionError):
        is_met("distance", force_n=0.0, contact=True, progress=MoveProgress(), p_task_wp=(0, 0, 0))  # type: ignore[arg-type]


def test_closed_loop_ends_one_tick_after_the_closest_return():
    pr = MoveProgress(distance_m=0.010)
    assert not closed_loop_met(pr, (0.0, 0.0, 0.0))  # start point taken here
    assert pr.loop_start_wp_m == (0.0, 0.0, 0.0)
    pr.angle_rad = math.radians(269.0)
    assert not closed_loop_met(pr, (0.003, 0.0, 0.0))  # not armed yet
    pr.angle_rad = math.radians(300.0)
    assert not closed_loop_met(pr, (0.006, 0.0, 0.0))  # outside the 5 mm radius
    assert not closed_loop_met(pr, (0.003, 0.0, 0.0))
    assert not closed_loop_met(pr, (0.001, 0.0, 0.0))  # still approaching
    assert closed_loop_met(pr, (0.002, 0.0, 0.0))  # moving away again: the closest was 1 mm
    assert pr.closest_return_m == 0.001


def test_stop_rule_any_all_and_timeout():
    rule_any = StopRule((ForceAbove(5.0), TimeElapsed(1.0)), "any", 2.0)
    rule_all = dataclasses.replace(rule_any, combine="all")
    pr = MoveProgress(time_s=0.5)
    kw = {"force_n": 6.0, "contact": True, "progress": pr, "p_task_wp": None, "dt": DT}
    assert tuple(check_stop(rule_any, **kw)) == ("completed", "force above 5.0 N")
    assert tuple(check_stop(rule_all, **kw)) == (None, "")
    pr.time_s = 1.0
    assert check_stop(rule_all, **kw).reason == "force above 5.0 N; 1.0 s elapsed"
    kw["force_n"] = 0.0
    pr.time_s = 1.997
    assert tuple(check_stop(rule_all, **kw)) == (
        "timeout",
        "no stop condition met within 2.0 s",
    )


# --- the hybrid law -------------------------------------------------------------------------


def test_hybrid_law_per_direction():
    m = compile_move(_track_move())
    wrench = [1.0, 2.0, -10.0, 0.1, 0.2, 0.3]  # only z is force-controlled
    t = hybrid_twist(
        m.velocity_part.tolist(), m.force_gain.tolist(), m.setpoint.tolist(), wrench, 0.5
    )
    assert t == [0.01, 0.0, 0.0016 * -5.0, 0.0, 0.0, 0.0]


def test_clamps_keep_the_direction():
    assert clamp_norm3([3.0, 4.0, 0.0], 1.0) == [0.6000000000000001, 0.8, 0.0]
    assert clamp_norm3([0.3, 0.4, 0.0], 1.0) == [0.3, 0.4, 0.0]


def test_spin_split_gives_the_turn_about_the_tool_axis_to_the_frame():
    arm, rate = split_spin([0.1, 0.2, 0.3], (0.0, 0.0, 1.0))
    assert (arm, rate) == ([0.1, 0.2, 0.0], 0.3)
    arm, rate = split_spin([0.1, 0.2, 0.0], (0.0, 0.0, 1.0))
    assert (arm, rate) == ([0.1, 0.2, 0.0], 0.0)


# --- the task frame -------------------------------------------------------------------------


def test_task_pose_on_the_tool_and_on_the_workpiece():
    R_w_tp = rpy_to_matrix((0.0, 0.0, math.pi / 2))
    p_w_tp = np.array([1.0, 0.0, 0.5])
    frame = FrameOnAttachment("tool", np.eye(3), np.array([0.0, 0.0, 0.01]))
    R, p = task_pose(frame, frame.R_att_task, R_w_tp, p_w_tp, np.eye(3), np.zeros(3))
    np.testing.assert_array_equal(R, R_w_tp)
    assert p.tolist() == [1.0, 0.0, 0.51]
    wp = FrameOnAttachment("workpiece", np.eye(3), np.array([0.1, 0.0, 0.0]))
    R, p = task_pose(wp, wp.R_att_task, R_w_tp, p_w_tp, R_w_tp, np.array([0.0, 2.0, 0.0]))
    np.testing.assert_allclose(p, [0.0, 2.1, 0.0], atol=1e-15)


def test_frame_spin_turns_the_task_axes_about_the_tool_axis():
    frame = FrameOnAttachment("tool", np.eye(3), np.zeros(3))
    frame.spin(math.pi / 2 / DT, DT)
    np.testing.assert_allclose(frame.R_att_task, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_a_move_frame_is_its_taught_pose_and_only_the_spin_carries_over():
    R90 = rpy_to_matrix((0.0, 0.0, math.pi / 2))
    first = start_frame("tool", np.eye(3), np.zeros(3), None)
    assert first.spin_rad == 0.0 and first.at_tool_point
    first.spin(0.25 / DT, DT)  # tracking turned the frame by 0.25 rad about the tool axis
    wp = start_frame("workpiece", R90, np.array([0.1, 0.0, 0.0]), first)
    np.testing.assert_array_equal(wp.R_att_task, R90)  # as taught: a workpiece frame never spins
    assert wp.p_m.tolist() == [0.1, 0.0, 0.0] and not wp.at_tool_point
    tool = start_frame("tool", np.eye(3), np.array([0.0, 0.0, 0.01]), wp)
    assert tool.p_m.tolist() == [0.0, 0.0, 0.01] and tool.spin_rad == 0.25  # the turn is kept
    np.testing.assert_allclose(tool.R_att_task, rpy_to_matrix((0.0, 0.0, 0.25)), atol=1e-15)


def test_relative_jacobian_subtracts_the_workpiece_at_the_task_origin():
    J_tp = np.zeros((6, 12))
    J_tp[5, 0] = 1.0  # joint 0 turns the tool about world z
    J_wp = np.zeros((6, 12))
    J_wp[0, 6] = 1.0  # joint 6 translates the workpiece along x
    p_task = np.array([0.0, 0.1, 0.0])
    J = relative_jacobian(J_tp, J_wp, p_task, np.zeros(3), np.zeros(3), at_tool_point=False)
    # v at p_task from ω_z = 1 about the tool point: ω × r = z × (0, 0.1, 0) = (−0.1, 0, 0)
    assert J[:, 0].tolist() == [-0.1, 0.0, 0.0, 0.0, 0.0, 1.0]
    assert J[:, 6].tolist() == [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    qd = np.zeros(12)
    qd[0] = 2.0
    tw = twist_in_task(J, qd, rpy_to_matrix((0.0, 0.0, math.pi / 2)))
    np.testing.assert_allclose(tw, [[0.0, 0.2, 0.0], [0.0, 0.0, 2.0]], atol=1e-15)


def test_wrench_moves_from_the_sensor_to_the_task_origin():
    # sensor 0.1 m behind the tool point along z; a 10 N force along x at the sensor origin
    w = wrench_in_task(
        np.array([10.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        np.eye(3),
        np.array([0.0, 0.0, -0.1]),
        np.eye(3),
        np.zeros(3),
    )
    assert w.tolist() == [10.0, 0.0, 0.0, 0.0, -1.0, 0.0]  # m = p × f = (0,0,−0.1) × (10,0,0)


# --- the tracker ----------------------------------------------------------------------------


def test_tracking_on_force_turns_the_normal_onto_the_measured_force():
    tr = FrameTracker(
        mode="force", gain_per_s=8.0, feedforward=False, tangent_axis=0, normal_axis=2,
        normal_sign=1.0, rotation_mask=np.ones(3), chord_m=0.002, min_force_n=2.0,
        max_rate_rad_s=1.0,
    )  # fmt: skip
    out = tr.update([0.0, 0.0, 0.0], np.eye(3).tolist(), [0.0, 3.0, 4.0], DT)
    # n̂ = (0, 0.6, 0.8); e = ẑ × n̂ = (−0.6, 0, 0); ω = 8 e, clamped to the 1 rad/s limit
    assert out.tolist() == [-1.0, 0.0, 0.0]
    assert tr.rate_demand == pytest.approx(4.8, abs=1e-12)
    assert tr.angle_error_rad == pytest.approx(math.asin(0.6), abs=1e-12)


@pytest.mark.parametrize("curvature_model", [False, True])
def test_the_first_turn_waits_for_the_whole_chord_with_either_feed_forward(curvature_model):
    """On a straight path 10° off the frame's tangent the tracker sees the error after the
    whole 3 mm chord, with the curvature filter as with the integral feed-forward (a shorter
    first chord would measure the ball settling into the contact); after a lost contact the
    same again."""
    tr = FrameTracker(
        mode="velocity", gain_per_s=4.0, feedforward=True, tangent_axis=0, normal_axis=1,
        normal_sign=1.0, rotation_mask=np.array([0.0, 0.0, 1.0]), chord_m=0.003,
        min_force_n=2.0, max_rate_rad_s=1.0, curvature_model=curvature_model,
    )  # fmt: skip
    a = math.radians(10.0)
    step = 0.0001  # 0.1 mm per tick

    def seen_after_mm() -> float:
        for k in range(1, 60):
            p = [k * step * math.cos(a), k * step * math.sin(a), 0.0]
            tr.update(p, np.eye(3).tolist(), [0.0, 20.0, 0.0], DT, 0.025)
            if tr.angle_error_rad > 0.0:  # travelled since the first point: the chord [mm]
                return (k - 1) * step * 1e3
        return math.inf

    assert 3.0 <= seen_after_mm() < 3.0 + 0.15
    assert tr.angle_error_rad == pytest.approx(a, abs=1e-9)
    tr.reset_trail()
    assert 3.0 <= seen_after_mm() < 3.0 + 0.15


def test_a_trail_that_outgrows_its_buffer_keeps_the_chord():
    """Standing still in contact (a slow start, a stop) every tick adds a point within the
    chord: the trail's ring buffer doubles and the chord taken after it is the same."""
    tr = FrameTracker(
        mode="velocity", gain_per_s=4.0, feedforward=False, tangent_axis=0, normal_axis=1,
        normal_sign=1.0, rotation_mask=np.array([0.0, 0.0, 1.0]), chord_m=0.003,
        min_force_n=2.0, max_rate_rad_s=1.0,
    )  # fmt: skip
    rows = len(tr._trail)
    for _ in range(rows + 50):  # more points than the buffer holds, all at the start
        tr.update([0.0, 0.0, 0.0], np.eye(3), [0.0, 20.0, 0.0], DT, 0.02)
    assert len(tr._trail) == 2 * rows and tr.angle_error_rad == 0.0
    a = math.radians(10.0)
    for k in range(1, 40):  # then 3.9 mm along a line 10° off the tangent
        tr.update([k * 1e-4 * math.cos(a), k * 1e-4 * math.sin(a), 0.0], np.eye(3),
                  [0.0, 20.0, 0.0], DT, 0.02)  # fmt: skip
    assert tr.angle_error_rad == pytest.approx(a, abs=1e-9)


def test_contact_point_filter_and_speed_override():
    f = ContactPointFilter(DT, 0.03)
    assert f.alpha == DT / 0.034
    # the integral feed-forward's point: tool point − low-passed F c, no delay
    assert f.lag_s == 0.0
    assert f.update([0.5, 0.0, 0.0], [1.0, 0.0, 0.0], 0.001).tolist() == [0.5 - 0.001, 0, 0]  # sets
    p = f.update([0.6, 0.0, 0.0], [2.0, 0.0, 0.0], 0.001)  # then the deflection is low-passed
    assert p == pytest.approx([0.6 - 0.001 * (1 + f.alpha), 0.0, 0.0], abs=1e-15)
    # the curvature filter's: tool point and deflection through one low-pass, delayed by τ
    f.reset(filter_tool_point=True)
    assert f.lag_s == 0.03
    assert f.update([0.5, 0.0, 0.0], [1.0, 0.0, 0.0], 0.001).tolist() == [0.5 - 0.001, 0, 0]
    p = f.update([0.6, 0.0, 0.0], [2.0, 0.0, 0.0], 0.001)
    assert p == pytest.approx([0.499 + f.alpha * (0.598 - 0.499), 0.0, 0.0], abs=1e-15)
    # and the weight on the compliance (m g, here 0.6 kg, workpiece axes) sags the ball further
    f.reset(filter_tool_point=True)
    p = f.update([0.0, 0.0, 0.0], [0.0, 0.0, 20.0], 0.0002, [0.0, 0.0, -5.886])
    assert p == pytest.approx([0.0, 0.0, -(20.0 + 5.886) * 0.0002], abs=1e-15)
    f.reset()
    assert f.update([0.0, 0.2, 0.0], [0.0, 0.0, 0.0], 0.001).tolist() == [0.0, 0.2, 0.0]
    ov = SpeedOverride(DT, tau_s=0.2, rate_fraction=0.8, minimum=0.1)
    alpha = DT / 0.204
    assert ov.update(2.0, 1.0) == 1.0 + alpha * (0.4 - 1.0)  # demand 2 vs limit 0.8 → target 0.4
    assert ov.update(0.0, 1.0) > ov.value - 1e-15  # no demand: back towards 1
    low = SpeedOverride(DT, tau_s=0.2, rate_fraction=0.8, minimum=0.1)
    assert low.update(100.0, 1.0) == 1.0 + alpha * (0.1 - 1.0)  # never below the minimum
    # it may fall faster than it rises
    fast = SpeedOverride(DT, tau_s=0.2, tau_down_s=0.05, rate_fraction=0.8, minimum=0.1)
    v = fast.update(2.0, 1.0)
    assert v == 1.0 + DT / 0.054 * (0.4 - 1.0)
    assert fast.update(0.0, 1.0) == v + alpha * (1.0 - v)


# --- redundancy resolution ------------------------------------------------------------------


@pytest.fixture(scope="module")
def kin() -> DualArmModel:
    return DualArmModel(holder="part_arm")


def _q_work() -> np.ndarray:
    return np.deg2rad([10, -20, 20, 5, 60, 0, 170, -15, 25, 0, 50, 10])


def test_motion_share_projects_each_arm_on_the_relative_twist():
    J = np.hstack([np.eye(6), -np.eye(6)])
    qd = np.zeros(12)
    qd[0], qd[6] = 1.0, -1.0
    assert motion_share(J, qd) == (2.0, 2.0)
    qd[6] = 1.0  # both arms move together: no relative twist, no share
    assert motion_share(J, qd) == (0.0, 0.0)


def test_relative_mode_meets_the_task_and_bounds_the_null_space(kin):
    res = RedundancyResolver(kin, RedundancySpec(mode="relative", damping_max=0.0))
    q = _q_work()
    kin.update(q)
    J = kin.jacobian("tool_arm/tool_point") - kin.jacobian("workpiece")  # any (6, 12) will do
    t = np.array([0.02, -0.01, 0.005, 0.0, 0.1, 0.0])
    r = res.resolve(J, t, q, np.eye(3))
    np.testing.assert_allclose(J @ r.qd, t, atol=1e-12)
    assert r.damping == 0.0 and r.task_residual == 0.0
    assert float(np.abs(res.nullspace_velocity(q)).max()) <= MAX_NULLSPACE_RATE


def test_single_mode_moves_the_tool_arm_only(kin):
    res = RedundancyResolver(kin, RedundancySpec(mode="single"))
    q = _q_work()
    kin.update(q)
    J = kin.jacobian("tool_arm/tool_point") - kin.jacobian("workpiece")
    t = np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.0])
    r = res.resolve(J, t, q, np.eye(3))
    assert r.qd[6:].tolist() == [0.0] * 6 and r.motion_share == (1.0, 0.0)
    np.testing.assert_allclose(J[:, :6] @ r.qd[:6], t, atol=1e-12)


# --- safety and velocity limits -------------------------------------------------------------


def _monitor(kin, **kw) -> SafetyMonitor:
    opts = {"moving_arms": ("tool_arm", "part_arm"), "min_manipulability": 0.1}
    opts.update(kw)
    return SafetyMonitor(kin, sigma_threshold=0.05, **opts)


def _conditions(kin, q):
    ctl = TaskController(kin, kin.tool, RedundancySpec(mode="relative"), DT)
    return ctl.arm_conditions(q)


def test_safety_checks_in_order(kin):
    q = _q_work()
    cond = _conditions(kin, q)
    mon = _monitor(kin)
    lim = SafetyLimits(max_force_n=60.0, joint_margin_stop=0.02, require_contact=True,
                       contact_threshold_n=2.0)  # fmt: skip
    kw = {"qd_cmd": np.zeros(12), "force_n": 20.0, "q": q, "margin_min": 0.3,
          "conditions": cond, "sigma_min": 0.5, "contact": None, "contact_now": True}  # fmt: skip
    assert mon.check(lim, **kw) is None
    assert mon.check(lim, **{**kw, "qd_cmd": np.full(12, np.nan)}).outcome == "aborted"
    assert tuple(mon.check(lim, **{**kw, "force_n": 61.0})) == (
        "force_limit",
        "contact force 61.0 N above the limit 60.0 N",
    )
    assert mon.check(lim, **{**kw, "sigma_min": 0.0099}).outcome == "singularity"
    low = cond._replace(part_arm=cond.part_arm._replace(manipulability=0.05))
    assert mon.check(lim, **{**kw, "conditions": low}).reason == (
        "part_arm manipulability 0.0500 below 0.1"
    )
    assert _monitor(kin, moving_arms=("tool_arm",)).check(lim, **{**kw, "conditions": low}) is None


def test_joint_limit_stops_only_a_joint_moving_towards_it(kin):
    mon = _monitor(kin)
    q = _q_work()
    q[4] = kin.upper[4] - 0.01 * (kin.upper[4] - kin.lower[4])  # A5 at 1 % of its range
    qd = np.zeros(12)
    lim = SafetyLimits(60.0, 0.02, False, 2.0)
    kw = {"force_n": 0.0, "q": q, "margin_min": 0.01, "conditions": _conditions(kin, q),
          "sigma_min": 0.5, "contact": None, "contact_now": False}  # fmt: skip
    qd[4] = -0.1  # away from the limit
    assert mon.check(lim, qd_cmd=qd, **kw) is None
    qd[4] = 0.1
    assert tuple(mon.check(lim, qd_cmd=qd, **kw)) == (
        "joint_limit",
        "tool_arm/A5 within 2% of its limit",
    )


def test_contact_lost_after_the_debounce():
    w = ContactWatch(DT)
    assert not w.lost(False)  # never touched: nothing to lose
    assert not w.lost(True)
    n = 0
    while not w.lost(False):
        n += 1
    assert n == 12  # the 13th tick without contact: 13 × 4 ms ≥ 50 ms


def test_velocity_limiter(kin):
    lim = VelocityLimiter(kin, DT, delay_samples=1)
    q = _q_work()
    qd = np.zeros(12)
    qd[0] = 1.0
    out = lim.limit(q, qd, near_limits=False)
    assert out.tolist() == [8.0 * DT] + [0.0] * 11  # 8 rad/s² acceleration limit
    vmax = kin.velocity_limit
    cmd = 1.8 * vmax * np.array([1, -1] * 6)  # twice the 90 % limit on every joint
    lim.qd_prev = cmd.copy()  # no acceleration: the velocity limit alone
    np.testing.assert_allclose(lim.limit(q, cmd, near_limits=False), cmd / 2.0, rtol=1e-15)
    # near a limit the command shrinks so that no joint reaches it within the look-ahead
    lim.qd_prev = np.zeros(12)
    q_near = q.copy()
    q_near[0] = kin.upper[0] - 1e-4  # 0.1 mrad of room
    cmd = np.zeros(12)
    cmd[0] = 0.03
    out = lim.limit(q_near, cmd, near_limits=True)
    assert out[0] == pytest.approx(1e-4 / ((1 + 3.0) * DT), rel=1e-6)  # room / look-ahead
    lim.stopped()
    assert lim.qd_prev.tolist() == [0.0] * 12


# --- the tick -------------------------------------------------------------------------------


def _controller(kin) -> TaskController:
    ctl = TaskController(kin, kin.tool, RedundancySpec(mode="relative"), DT)
    move = compile_move(
        MoveSpec(
            name="approach",
            directions=DirectionsSpec(z=TranslationDirection(velocity_mm_s=10.0)),
            stop=StopSpec(force_above_n=5.0),
            limits=LimitsSpec(max_force_n=40.0),
        )
    )
    q = _q_work()
    ctl.tare(np.zeros(6), q)
    ctl.start_move(move, q)
    return ctl


def test_a_tick_in_free_air_commands_the_setpoint(kin):
    ctl = _controller(kin)
    q = _q_work()
    rep = ctl.tick(
        q,
        np.zeros(12),
        ctl.estimator.gravity_reading(kin.rotation("tool_arm/ft_site")) + ctl.estimator.bias,
    )
    assert rep.outcome is None and not rep.contact
    np.testing.assert_allclose(rep.wrench_task, 0.0, atol=1e-9)
    np.testing.assert_allclose(rep.twist_cmd_task, [0, 0, 0.01, 0, 0, 0], atol=1e-12)
    # the first command is the acceleration-limited step towards the resolved one
    assert float(np.abs(rep.qd_cmd).max()) == pytest.approx(8.0 * DT)
    kin.update(q)
    r = kin.position("tool_arm/tool_point") - kin.position("workpiece")
    J = kin.jacobian("tool_arm/tool_point") - shift_jacobian(kin.jacobian("workpiece"), r)
    t = J @ rep.qd_cmd  # (6,) relative twist at the tool point, world axes
    direction = rep.R_world_task[:, 2]
    assert float(t[:3] @ direction) / np.linalg.norm(t[:3]) == pytest.approx(1.0, abs=1e-6)


def test_a_tick_stops_on_force_and_on_bad_input(kin):
    ctl = _controller(kin)
    q = _q_work()
    kin.update(q)
    R_w_s = kin.rotation("tool_arm/ft_site")
    push = ctl.estimator.gravity_reading(R_w_s) + ctl.estimator.bias
    push[:3] -= R_w_s.T @ np.array([0.0, 0.0, 45.0])  # the flange pulls: the tool pushes 45 N
    rep = ctl.tick(q, np.zeros(12), push)
    assert rep.outcome == "force_limit" and rep.force_n == pytest.approx(45.0)
    assert rep.qd_cmd.tolist() == [0.0] * 12
    bad = ctl.tick(q, np.full(12, np.nan), push)
    assert (bad.outcome, bad.reason) == ("aborted", "non-finite measurement")
    assert bad.qd_cmd.tolist() == [0.0] * 12
    assert bad.force_n == rep.force_n  # the last figures kept


def test_the_feed_law_is_compiled_in_si():
    spec = _track_move(
        feed=FeedAdaptationSpec(
            enabled=True, axis="x", cutting_force_n=4.0, gain_per_s=3.0, min_feed_mm_s=2.0,
            max_feed_mm_s=10.0, max_feed_accel_mm_s2=20.0, filter_ms=50.0,
        )
    )  # fmt: skip
    assert compile_move(spec).feed == FeedSettings(0, 4.0, 3.0, 0.002, 0.01, 0.02, 0.05)
    assert compile_move(_track_move()).feed is None


def test_travel_is_measured_along_the_velocity_controlled_directions():
    """A pass along an edge (x at a feed, y and z pushing) travels along x only: the tool's
    motion along the pushed directions follows the part and must not end the pass early."""
    from server.control.move import travel_axes

    assert travel_axes([False, True, True, False, False, False]) == (0,)
    assert travel_axes([False, True, False, False, False, False]) == (0, 2)
    assert travel_axes([True, True, True, False, False, False]) == (0, 1, 2)  # nothing else
