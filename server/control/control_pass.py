"""The tick's arithmetic in one compiled pass: every stage's kernel, composed in the law's order.

Each stage lives in its own module with its own Python API and tests (`task_frame`,
`hybrid_law`, `feed`, `tracking`, `redundancy`/`resolution`, `safety`); this module only calls
their compiled forms one after another, so that a tick crosses from Python into compiled code
once instead of a dozen times (each crossing costs microseconds of argument checks, more than
most stages' arithmetic). `TaskController.tick` prepares the inputs (pinocchio's kinematics),
calls `control_pass` and turns its verdict into the typed outcome and the report.

The inputs come in groups, each a tuple built by the controller: this tick's (`sensed`,
`nullspace_due`) and the move's, which stay as they are through a move (their arrays are edited in
place) and are handed over as one compiled record of their tuple (`server.compiled_record`: one
object to unbox instead of some seventy arrays, ~3 µs a tick instead of ~26 µs here).

    sensed       q, q̇, raw wrench, this tick's sensor bias
    nullspace_due  the held null-space preference is to be recomputed this tick
    kinematics   the joints' world Jacobians (pinocchio's, after its update at q); tool point,
                 workpiece and wrist-centre poses and the columns of the arm moving each (their
                 frame Jacobians are made here) — views that follow every update
    frame        attached to the tool?, R0, the spin ψ (advanced here), origin, the tool's axis
                 in task axes, the payload and the sensor's place on the tool
    law          the move's hybrid-law arrays and limits
    feed         deburring's feed law (`feed.feed_update`)
    tracking     contact-point filter, stall watch, tracker, speed override (`tracking.track_stage`)
    redundancy   mode, weights, the held null-space preference and the objectives' constants
    safety       the checks' constants and the contact watch (`safety.first_stop`)
    limiter      the velocity limiter's previous command and constants (`safety.limit_into`)
    stop         the move's stop rule (`stop_conditions.rule_verdict`: its kinds and values, all
                 or any, the time limit), its progress and the conditions met

and everything the tick measured and decided is written into one buffer, `out`, laid out
below: it is the tick's report (`TickReport.values`, a fresh buffer per tick), which telemetry
copies into its row in one compiled pass.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from server.control.feed import feed_update
from server.control.hybrid_law import hybrid_twist_into, world_twist_into
from server.control.redundancy import MODE_RELATIVE, nullspace_velocity_into, resolve_task_into
from server.control.safety import (
    VERDICT_CONTACT_LOST,
    VERDICT_OK,
    arm_figures_into,
    first_stop,
    limit_into,
)
from server.control.spatial import frame_jacobian_into
from server.control.stop_conditions import (
    STOP_COMPLETED,
    STOP_TIMEOUT,
    advance_into,
    contour_end_due,
    corner_turn_into,
    rule_verdict,
)
from server.control.task_frame import measure_into
from server.control.tracking import ANGLE_ERROR as TRACKER_ANGLE_ERROR
from server.control.tracking import ARRAYS_STATE, TRACK_NO_CONTACT, track_stage

# the verdicts beyond `safety.first_stop`'s: the stall watch found the tool blocked; a
# measurement was not finite; the move's stop rule: completed, timed out
BLOCKED, NON_FINITE_INPUT, COMPLETED, TIMEOUT = 100, 101, 102, 103

# `out`'s layout, the start of each block (the compiled writers index it by these):
# the joint velocity command [rad/s]; the contact wrench, task axes; the commanded twist, task
# axes (clamped, before the spin split); the measured twist, task axes; the task axes in world
# (row-major) and its origin [m]; the arms' `ArmCondition` fields (tool arm, then part arm);
# the task origin in the workpiece frame [m]
QD, WRENCH, TWIST_CMD, TWIST_MEAS, R_TASK, P_TASK, CONDITIONS, P_TASK_WP = (
    0, 12, 18, 24, 30, 39, 42, 52
)  # fmt: skip
# then one value each
(
    FORCE_N,  # |contact force| [N]
    CONTACT,  # 1.0: the force above the move's contact threshold
    SPIN_RATE,  # the frame's spin rate ψ̇ [rad/s]
    TRAVEL_SPEED,  # measured speed along the move's travel axes [m/s]
    TURN_RATE,  # |measured rotation + spin| [rad/s]
    DAMPING,  # λ
    SIGMA_MIN,
    TASK_RESIDUAL,
    SHARE_TOOL,  # motion share (`redundancy.motion_share`)
    SHARE_PART,
    MARGIN_MIN,  # smallest joint margin of all 12 (fraction of range)
    STALL_SPEED,  # the stall watch's contact-point speed [m/s]
    V_TANGENT,  # the law's tangential speed, before the limits [m/s]
    ANGLE_ERROR,  # the tracker's [rad] (0 without one)
    FEED_FORCE,  # the feed law's filtered force [N] (0 without one)
    SPEED_OVERRIDE,
) = range(55, 71)
OUT_WIDTH = 71
OUT_QD, OUT_WRENCH, OUT_TWIST_CMD, OUT_TWIST_MEAS = (
    slice(QD, QD + 12), slice(WRENCH, WRENCH + 6), slice(TWIST_CMD, TWIST_CMD + 6),
    slice(TWIST_MEAS, TWIST_MEAS + 6),
)  # fmt: skip
OUT_R, OUT_P, OUT_CONDITIONS, OUT_P_TASK_WP = (
    slice(R_TASK, R_TASK + 9), slice(P_TASK, P_TASK + 3), slice(CONDITIONS, CONDITIONS + 10),
    slice(P_TASK_WP, P_TASK_WP + 3),
)  # fmt: skip
OUT_PART_CONDITION = slice(CONDITIONS + 5, CONDITIONS + 10)


@numba.njit(cache=True)
def control_pass(sensed, nullspace_due, groups, out):
    """One tick of the law (`task_controller` says what each stage does) on this tick's
    measurements and the move's groups (a `Record` of their tuple); returns (verdict, index):
    `safety.first_stop`'s code and index, `BLOCKED`, or the move's own `COMPLETED` / `TIMEOUT`
    (the stop group's `met` says which conditions)."""
    q, qd, w_raw, bias = sensed
    kinematics, frame, law, feed, tracking, redundancy, safety, limiter, stop = groups.items
    J_world, R_w_tp, p_w_tp, R_w_wp, p_w_wp, has_wp, p_wc_tool, p_wc_part, columns = kinematics
    on_tool, R0, frame_state, p_att, z_tool, mass_kg, com, p_sensor_tp = frame
    velocity_part, force_gain, setpoint, contact_threshold, tangent_axis, max_speed, max_rate, \
        compliance, travel_mask, dt = law  # fmt: skip
    has_feed, feed_state = feed
    has_tracker, weight_n, override, contact_point, stall, tracker = tracking
    mode, w_inv, z, damping_max, sigma_threshold, qd_part, ff_to_tool, lever2, objectives = \
        redundancy  # fmt: skip
    arms, checks = safety
    qd_prev, dqd_max, inv_vmax, lookahead_s, damper_zone = limiter
    kinds, values, geometry, combine_all, max_duration_s, progress, met = stop
    if not (_finite(q) and _finite(qd) and _finite(w_raw)):
        return NON_FINITE_INPUT, -1  # nothing computed, no state touched
    R, p, wrench = out[OUT_R].reshape(3, 3), out[OUT_P], out[OUT_WRENCH]
    twist, t_cmd, qd_cmd = out[OUT_TWIST_MEAS], out[OUT_TWIST_CMD], out[OUT_QD]

    # 1. task frame: pose, relative Jacobian, measured twist and contact wrench in it
    J_tp, J_wp = np.empty((6, 12)), np.empty((6, 12))
    frame_jacobian_into(J_world, columns[0], p_w_tp, J_tp)
    if has_wp:
        frame_jacobian_into(J_world, columns[1], p_w_wp, J_wp)
    J = np.empty((6, 12))
    p_tp_wp = np.empty(3)
    spin = frame_state[0] if on_tool else 0.0  # a workpiece frame does not spin
    force_n = measure_into(
        on_tool, R0, spin, p_att, R_w_tp, p_w_tp, J_tp, R_w_wp, p_w_wp, J_wp, has_wp, qd, w_raw,
        bias, mass_kg, com, p_sensor_tp, R, p, J, twist, wrench, p_tp_wp,
    )  # fmt: skip
    contact = force_n > contact_threshold

    # 2. the hybrid law per direction; deburring's feed follows the force resisting it
    ov = override[0]
    hybrid_twist_into(velocity_part, force_gain, setpoint, wrench, ov, t_cmd)
    if has_feed:
        a = int(feed_state[2])
        t_cmd[a] = feed_update(feed_state, wrench[a] * feed_state[3]) * ov
    v_tan = t_cmd[tangent_axis]

    # 3. tracking turns the frame (and watches for a stall); the speed and rate limits (in
    # place: the report keeps the clamped command); the spin about the tool's axis
    stall_out = np.zeros(3)  # stalled, blocked, the contact point's speed
    track_code = TRACK_NO_CONTACT
    if has_tracker:
        track_code = track_stage(
            *contact_point, *stall, *tracker, override, R_w_wp, R, wrench, p_tp_wp, contact,
            force_n, v_tan, compliance, weight_n, max_rate, dt, t_cmd[3:], stall_out,
        )  # fmt: skip
    t_world = np.empty(6)
    spin_rate = world_twist_into(t_cmd, max_speed, max_rate, on_tool, z_tool, R, t_world)
    frame_state[0] += spin_rate * dt

    # 4. redundancy resolution of the relative twist (world axes); the null-space preference z
    # is recomputed when due and held in between
    if mode == MODE_RELATIVE and nullspace_due:
        J_wc_tool, J_wc_part = np.empty((6, 12)), np.empty((6, 12))
        frame_jacobian_into(J_world, columns[2], p_wc_tool, J_wc_tool)
        frame_jacobian_into(J_world, columns[3], p_wc_part, J_wc_part)
        nullspace_velocity_into(q, p_wc_tool, p_wc_part, J_wc_tool, J_wc_part, *objectives, z)
    qd_res = np.empty(12)
    lam, sigma_min, residual, share_tool, share_part = resolve_task_into(
        mode, J, t_world, w_inv, z, damping_max, sigma_threshold, qd_part, ff_to_tool, lever2,
        qd_res,
    )  # fmt: skip

    # 5. safety: the arms' condition, the run-ending checks, a blocked tool; else the limits
    lower, upper, inv_span, beta, det_scale, base_p, base_R = arms
    conditions = out[OUT_CONDITIONS].reshape(2, 5)
    m_min = arm_figures_into(q, p_wc_tool, p_wc_part, base_p, base_R, lower, upper, inv_span,
                             beta, det_scale, conditions)  # fmt: skip
    max_force, joint_margin, tool_moves, part_moves, min_manip, sigma_stop, has_watch, watch = \
        checks  # fmt: skip
    verdict, index = first_stop(
        qd_res, force_n, max_force, q, m_min, joint_margin, lower, upper, inv_span,
        conditions[0, 3], conditions[1, 3], tool_moves, part_moves, min_manip, sigma_min,
        sigma_stop, has_watch, watch, contact, dt,
    )  # fmt: skip
    if verdict == VERDICT_OK and track_code != TRACK_NO_CONTACT and stall_out[1] != 0.0:
        verdict = BLOCKED
    # 6. progress on the workpiece: the measured speed along the travel axes, the turn rate
    # (tool rotation + frame spin), the task origin in the workpiece frame
    travel = turn = 0.0
    omega = np.empty(3)  # the frame's turn rate, task axes
    for i in range(3):
        travel += travel_mask[i] * twist[i] * twist[i]
        omega[i] = twist[3 + i] + spin_rate * z_tool[i]
        turn += omega[i] * omega[i]
    travel, turn = math.sqrt(travel), math.sqrt(turn)
    p_task_wp = out[OUT_P_TASK_WP]
    for i in range(3):  # R_w_wpᵀ (p − p_wp)
        p_task_wp[i] = (R_w_wp[0, i] * (p[0] - p_w_wp[0]) + R_w_wp[1, i] * (p[1] - p_w_wp[1])
                        + R_w_wp[2, i] * (p[2] - p_w_wp[2]))  # fmt: skip

    # 7. no stop so far: the velocity limits, the progress, the move's own stop rule (contact
    # lost after an open contour's travel is its end: the rule's `ContourEnd`)
    ended = verdict == VERDICT_CONTACT_LOST and contour_end_due(kinds, values, progress)
    if ended:
        verdict = VERDICT_OK
    if verdict == VERDICT_OK:
        limit_into(q, qd_res, qd_prev, dqd_max, inv_vmax, m_min < damper_zone, lower, upper,
                   lookahead_s, qd_cmd)  # fmt: skip
        qd_prev[:] = qd_cmd
        advance_into(progress, travel, turn, dt)
        corner_turn_into(kinds, geometry, progress, omega, travel, dt)
        rule = rule_verdict(kinds, values, geometry, combine_all, max_duration_s, force_n,
                            contact, progress, p_task_wp, dt, met)  # fmt: skip
        if rule == STOP_COMPLETED:
            verdict = COMPLETED
        elif ended:  # the rule wants more than the end ('all'): the loss stays a loss
            verdict = VERDICT_CONTACT_LOST
        elif rule == STOP_TIMEOUT:
            verdict = TIMEOUT
    else:
        qd_cmd[:] = qd_res
    progress[0] += dt  # the move's time

    out[FORCE_N], out[CONTACT], out[SPIN_RATE] = force_n, 1.0 if contact else 0.0, spin_rate
    out[TRAVEL_SPEED], out[TURN_RATE] = travel, turn
    out[DAMPING], out[SIGMA_MIN], out[TASK_RESIDUAL] = lam, sigma_min, residual
    out[SHARE_TOOL], out[SHARE_PART], out[MARGIN_MIN] = share_tool, share_part, m_min
    out[STALL_SPEED], out[V_TANGENT] = stall_out[2], v_tan
    out[ANGLE_ERROR] = tracker[ARRAYS_STATE][TRACKER_ANGLE_ERROR] if has_tracker else 0.0
    out[FEED_FORCE] = feed_state[1] if has_feed else 0.0
    out[SPEED_OVERRIDE] = override[0]
    return verdict, index


@numba.njit(cache=True)
def _finite(x):
    total = 0.0  # a finite sum means every value is finite (inf − inf is nan)
    for v in x:
        total += v
    return math.isfinite(total)
