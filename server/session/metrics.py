"""Run metrics (`metrics.json`) from telemetry and the workpiece's ground-truth seam.

The seam and the simulated contact are truth for judging a run; the controller never saw them.
The *tracking phase* is every tick of a move with tracking on, from 0.5 s after its first contact.
Force errors are taken on the simulated contact force (what the part really felt), projected on
the task's normal axis, against the normal setpoint; `measured_force_error_rms_n` is the same
from the F/T sensor estimate the controller used.

On a cell without ground truth (a robot: `Session.has_truth` False) the same figures come from
what was measured, and `metrics["ground_truth"]` says so: contact is the controller's own test
(the measured contact force above the move's threshold), the force error is the F/T estimate's,
the tool point is the controller's kinematic model on the measured joints with the compliance's
deflection estimated from the measured force (f / K_c), and the part's pose is the model's too.
Figures only a simulator can give (clearances, deburring's burr map) are left out.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scenes.arms import TOOLS
from scenes.workpiece import Seam, seam_from_samples
from server.cell.clearance import ARM_KINDS, KIND_NAMES
from server.control.move import normal_axis as control_normal_axis
from server.control.redundancy import motion_share
from server.control.task_frame import relative_jacobian
from server.session.deburr_metrics import deburring_metrics, deburring_phase
from server.session.loop import Session
from server.session.telemetry import tool_points_in_workpiece
from task_library.schema import END_PLANE_RADIUS_MM

TRACKING_SETTLE_S = 0.5
ARMS = ("tool_arm", "part_arm")


def contact_flags(session: Session) -> np.ndarray:
    """(n,) bool per tick: the simulated contact, or on a cell without truth the controller's own
    test (the measured contact force above the move's threshold)."""
    tel = session.telemetry
    if session.has_truth:
        return tel["contact_true"] > 0.5
    threshold = np.array([m.contact_threshold_n for m in session.run.moves])
    force_n = np.linalg.norm(tel["wrench_task"][:, :3], axis=1)
    return force_n > threshold[tel["move_index"].astype(int)]


def measured_tool_points(session: Session, mask: np.ndarray) -> np.ndarray:
    """(n, 3) the tool point in the workpiece frame at the ticks in mask, as the controller
    knows it: its kinematic model on the measured joints (the part's pose included), the
    compliance's deflection estimated from the measured contact force, −f / K_c."""
    run, tel = session.run, session.telemetry
    q = tel["q_rad"][mask]
    R_task = tel["task_R_world"][mask].reshape(-1, 3, 3)
    f_world = np.einsum("nij,nj->ni", R_task, tel["wrench_task"][mask][:, :3])
    c = np.array([m.compliance_m_n for m in run.moves])[tel["move_index"][mask].astype(int)]
    out = np.empty((len(q), 3))
    for k in range(len(q)):
        T_w_wp = run.kin.forward(q[k], "workpiece")
        p = run.kin.forward(q[k], "tool_arm/tool_point")[:3, 3] - c[k] * f_world[k]
        out[k] = T_w_wp[:3, :3].T @ (p - T_w_wp[:3, 3])
    return out


def tool_points(session: Session, mask: np.ndarray) -> np.ndarray:
    """(n, 3) the tool point in the workpiece frame at the ticks in mask: the simulation's truth,
    or on a cell without it what was measured (`measured_tool_points`)."""
    if session.has_truth:
        return tool_points_in_workpiece(session.telemetry, mask)
    return measured_tool_points(session, mask)


def measured_workpiece_rotations(session: Session, mask: np.ndarray) -> np.ndarray:
    """(n, 3, 3) the part's orientation in world by the controller's model on the measured q."""
    q = session.telemetry["q_rad"][mask]
    return np.array([session.run.kin.forward(x, "workpiece")[:3, :3] for x in q]).reshape(-1, 3, 3)


MOTION_SHARE_STRIDE = 5  # periods per sample of the measured motion share (20 ms at 4 ms)


def measured_motion_share(session: Session) -> tuple[float, float] | None:
    """(tool arm, part arm): each arm's share of the relative motion it really made — its
    twist at the task origin from the *measured* joint motion (q over `MOTION_SHARE_STRIDE`
    periods), projected on the relative twist both made (`redundancy.motion_share`, summed over
    the run). The telemetry's `arm_twist_along_relative` is the same from the command before the
    velocity limiter and the servo; the two differ where a limit or the servo's lag took motion
    from an arm. None when the arms made no relative motion."""
    run, tel = session.run, session.telemetry
    n = tel.n - MOTION_SHARE_STRIDE
    if n <= 0:
        return None
    kin = run.kin
    q = tel["q_rad"]
    p_task = tel["task_origin_world_m"]
    dt = MOTION_SHARE_STRIDE * run.cell.control_period_s
    sums = np.zeros(2)
    for k in range(0, n, MOTION_SHARE_STRIDE):
        kin.update(q[k])
        J = relative_jacobian(
            kin.jacobian("tool_arm/tool_point"), kin.jacobian("workpiece"), p_task[k],
            kin.position("tool_arm/tool_point"), kin.position("workpiece"), at_tool_point=False,
        )  # fmt: skip
        sums += motion_share(J, (q[k + MOTION_SHARE_STRIDE] - q[k]) / dt)
    total = float(sums.sum())
    return (float(sums[0] / total), float(sums[1] / total)) if total > 0 else None


def tracking_mask(session: Session) -> np.ndarray:
    tel = session.telemetry
    moves = session.run.moves
    mi = tel["move_index"].astype(int)
    tracked = np.array([m.spec.tracking.mode != "off" for m in moves])[mi]
    t = tel["time_s"]
    contact = contact_flags(session)
    out = np.zeros(tel.n, dtype=bool)
    for k in np.unique(mi[tracked]):
        sel = (mi == k) & contact
        if not sel.any():
            continue
        t0 = t[np.argmax(sel)] + TRACKING_SETTLE_S
        out |= (mi == k) & (t >= t0)
    return out


def nearest_points(P: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per point of X (n, 3): the index of the nearest point of P (m, 3) and the distance to it,
    exactly as the brute force `argmin(norm(X[:, None] - P[None], axis=2), axis=1)` gives them
    (the first of equal distances, the same floating-point distance) at a k-d tree's cost: the
    tree proposes every point of P within its nearest distance (plus a margin far above
    rounding), and the brute force's formula chooses among those. 8 800 points against a
    2 000-point seam: ~0.5 s brute force, ~0.03 s so."""
    from scipy.spatial import cKDTree

    n = len(X)
    if n == 0:
        return np.zeros(0, dtype=int), np.zeros(0)
    finite = np.isfinite(X).all(axis=1)
    if not finite.all():  # the tree takes finite points only: the rest by the brute force
        idx, dist = np.empty(n, dtype=int), np.empty(n)
        idx[finite], dist[finite] = nearest_points(P, X[finite])
        d = np.linalg.norm(X[~finite][:, None, :] - P[None, :, :], axis=2)
        idx[~finite] = np.argmin(d, axis=1)
        dist[~finite] = d[np.arange(len(d)), idx[~finite]]
        return idx, dist
    tree = cKDTree(P)
    d_tree, _ = tree.query(X)
    lists = tree.query_ball_point(X, r=d_tree * (1.0 + 1e-9) + 1e-12)
    counts = np.array([len(c) for c in lists])
    cand = np.concatenate([np.sort(np.asarray(c, dtype=np.intp)) for c in lists])
    owner = np.repeat(np.arange(n), counts)
    d = np.linalg.norm(X[owner] - P[cand], axis=1)  # the brute force's own formula
    # the first (lowest index) of the smallest distances per point: sort by (owner, d), stable
    order = np.lexsort((d, owner))
    first = np.concatenate(([0], np.cumsum(counts)[:-1]))
    best = order[first]
    return cand[best], d[best]


def seam_coverage(seam: Seam, pts_wp: np.ndarray, tip_radius_m: float) -> tuple[float, np.ndarray]:
    """Fraction of the seam's arc length passed in contact, and the nearest seam index per point."""
    if len(pts_wp) == 0:
        return 0.0, np.zeros(0, dtype=int)
    P = seam.points_m
    idx, dist = nearest_points(P, pts_wp)
    near = dist < tip_radius_m + 0.004
    visited = np.zeros(len(P), dtype=bool)
    visited[idx[near]] = True
    # fill gaps shorter than 3 mm between visited samples (sampling, not missed contour)
    seg = np.linalg.norm(np.diff(P, axis=0, append=P[:1] if seam.closed else P[-1:]), axis=1)
    total = seg.sum()
    covered = seg[visited].sum()
    return float(min(1.0, covered / total)), idx


def contact_in_tracked_moves(session: Session, mask: np.ndarray) -> np.ndarray:
    """(n,) bool: the ticks in contact during the moves that have a tracking phase (`mask`)."""
    mi = session.telemetry["move_index"].astype(int)
    return contact_flags(session) & np.isin(mi, np.unique(mi[mask]))


def tracking_normal(session: Session, mask: np.ndarray) -> tuple[int, float, float]:
    """(axis, sign, |setpoint| [N]) of the force-controlled normal of the tracking phase, from its
    first tick: the one rule the controller's tracker uses (a tracking move has one)."""
    tel = session.telemetry
    sp = tel["setpoint"][mask]
    fmask = tel["force_mask"][mask] > 0.5
    normal = control_normal_axis(fmask[0].tolist(), sp[0].tolist())
    axis = 0 if normal is None else normal
    return axis, float(np.sign(sp[0, axis])), float(abs(sp[0, axis]))


def normal_forces(
    session: Session, mask: np.ndarray, axis: int, sign: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per tick of mask: the force along the task normal [N] the part really felt (the F/T
    estimate on a cell without truth) and the F/T estimate."""
    tel = session.telemetry
    f_meas = tel["wrench_task"][mask][:, axis] * sign
    if not session.has_truth:
        return f_meas, f_meas  # the F/T estimate is all a robot has
    # the part's real contact force along the task normal (other contacts, e.g. against a
    # collar, are other directions of the same task and not part of this error)
    n_world = tel["task_R_world"][mask].reshape(-1, 3, 3)[:, :, axis] * sign
    # (with a cutting process on, its normal component is part of what the tool exerts)
    f_on_part = tel["contact_force_true_world_n"][mask] - tel["cutting_force_true_world_n"][mask]
    return np.sum(f_on_part * n_world, axis=1), f_meas


def orientation_errors(
    session: Session, mask: np.ndarray, axis: int, sign: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per tick of mask: the angle [deg] between the task's normal axis and the seam's inward
    normal at the nearest seam point (both in world), and that seam index."""
    tel, seam = session.telemetry, session.run.workpiece.seam
    tip_radius_m = TOOLS[session.run.preset.cell.tool].tip_radius_m
    _, idx = seam_coverage(seam, tool_points(session, mask), tip_radius_m)
    n_task = tel["task_R_world"][mask].reshape(-1, 3, 3)[:, :, axis] * sign
    R_wp = (
        tel["T_world_workpiece_true"][mask][:, :9].reshape(-1, 3, 3)
        if session.has_truth
        else measured_workpiece_rotations(session, mask)
    )
    n_seam = -np.einsum("nij,nj->ni", R_wp, seam.normals[idx])
    cosang = np.clip(np.sum(n_task * n_seam, axis=1), -1.0, 1.0)
    return np.rad2deg(np.arccos(cosang)), idx


def ball_centre_arc_m(seam: Seam, order: np.ndarray, tip_radius_m: float) -> np.ndarray:
    """Cumulative length [m] along the ball centre's path (the seam offset by the ball's radius
    along its normal) over the seam samples `order`, from its first: what a move's travel
    measures."""
    c = seam.points_m[order] + tip_radius_m * seam.normals[order]
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])


OPEN_ENDS = ("distance", "end point", "contour end")


def open_pass_move(session: Session, mask: np.ndarray) -> int | None:
    """The index of the first tracking move that is an open pass: one whose stop is a distance
    (`distance_mm`), an end point's plane (`past_plane`) or the contour's end
    (`contour_end_after_mm`), and not a closed loop. None when there is none."""
    mi = session.telemetry["move_index"].astype(int)
    for k in np.unique(mi[mask]):
        stop = session.run.moves[int(k)].spec.stop
        if stop.closed_loop:
            continue
        if stop.distance_mm or stop.past_plane or stop.contour_end_after_mm:
            return int(k)
    return None


def taught_stretch_indices(session: Session, k: int) -> tuple[np.ndarray, list[str]]:
    """The seam samples (in the order of travel) of the stretch move k was taught to pass, and
    which of its stops end the stretch there.

    The stretch starts at the seam point nearest the tool point where the move starts (its first
    tick in contact, else its first tick), and runs the way the move's velocity setpoint points
    there (in the workpiece frame, against the seam's local direction) to: the distance
    (`distance_mm`, along the ball centre's path), the first sample past the end point's plane
    within its radius (`past_plane`; else the sample nearest the end point), or the seam's end
    (`contour_end_after_mm`: where the contour ends; a closed seam, all of it). With several
    stops, `combine` any: the first reached; all: the last."""
    run, tel = session.run, session.telemetry
    seam = run.workpiece.seam
    stop = run.moves[k].spec.stop
    tip_radius_m = TOOLS[run.preset.cell.tool].tip_radius_m
    P, n = seam.points_m, len(seam.points_m)
    ticks = np.flatnonzero(tel["move_index"].astype(int) == k)
    touching = ticks[contact_flags(session)[ticks]]
    i0 = int(touching[0] if len(touching) else ticks[0])
    at = np.zeros(tel.n, dtype=bool)
    at[i0] = True
    k0 = int(nearest_points(P, tool_points(session, at))[0][0])
    # the velocity setpoint's direction there, in the workpiece frame
    v_task = tel["setpoint"][i0][:3] * (tel["force_mask"][i0][:3] < 0.5)
    v_world = tel["task_R_world"][i0].reshape(3, 3) @ v_task
    R_wp = (
        tel["T_world_workpiece_true"][i0][:9].reshape(3, 3)
        if session.has_truth
        else measured_workpiece_rotations(session, at)[0]
    )
    ahead = P[(k0 + 1) % n if seam.closed else min(k0 + 1, n - 1)]
    behind = P[(k0 - 1) % n if seam.closed else max(k0 - 1, 0)]
    step = -1 if float((R_wp.T @ v_world) @ (ahead - behind)) < 0.0 else 1
    if seam.closed:
        order = (k0 + step * np.arange(n + 1)) % n  # once round, back to the start
    else:
        order = np.arange(k0, n) if step > 0 else np.arange(k0, -1, -1)
    s = ball_centre_arc_m(seam, order, tip_radius_m)
    ends: list[tuple[int, str]] = []
    if stop.distance_mm:
        j = int(np.searchsorted(s, stop.distance_mm / 1000.0))
        ends.append((min(j, len(order) - 1), "distance"))
    if stop.past_plane is not None:
        p = np.asarray(stop.past_plane.point_mm) / 1000.0
        nrm = np.asarray(stop.past_plane.normal)
        c = P[order] + tip_radius_m * seam.normals[order] - p
        along = c @ nrm
        radial = np.linalg.norm(c - along[:, None] * nrm, axis=1)
        past = np.flatnonzero((along >= 0.0) & (radial <= END_PLANE_RADIUS_MM / 1000.0))
        past = past[past > 0]
        j = int(past[0]) if len(past) else int(np.argmin(np.linalg.norm(c, axis=1)))
        ends.append((j, "end point"))
    if stop.contour_end_after_mm:
        ends.append((len(order) - 1, "contour end"))
    j_end = (max if stop.combine == "all" else min)(j for j, _ in ends)
    return order[: j_end + 1], [name for j, name in ends if j == j_end]


def stretch_figures(session: Session, order: np.ndarray, mask: np.ndarray | None = None) -> dict:
    """The figures of a stretch of the seam (its samples `order`, in the order of travel): the
    fraction of it passed in contact during the tracking move(s), and the force error RMS [N and
    fraction of the setpoint] and orientation error RMS / max over the tracking phase's ticks
    whose nearest seam point lies in it (beyond an open seam's ends, e.g. round a wall's end,
    there is no seam to judge the frame by: points nearest its end samples are left out)."""
    seam = session.run.workpiece.seam
    mask = tracking_mask(session) if mask is None else mask
    tip_radius_m = TOOLS[session.run.preset.cell.tool].tip_radius_m
    n = len(seam.points_m)
    whole = seam.closed and len(np.unique(order)) == n
    sub = seam_from_samples(
        seam.points_m[order], seam.tangents[order], seam.normals[order], closed=whole
    )
    pts = tool_points(session, contact_in_tracked_moves(session, mask))
    cov, _ = seam_coverage(sub, pts, tip_radius_m)
    out: dict[str, Any] = {
        "coverage": cov,
        "length_mm": float(ball_centre_arc_m(seam, order, tip_radius_m)[-1] * 1000.0),
        "start_mm": (seam.points_m[order[0]] * 1000.0).tolist(),
        "end_mm": (seam.points_m[order[-1]] * 1000.0).tolist(),
        "ticks": 0,
    }
    nan = float("nan")
    out.update(force_error_rms_n=nan, force_error_rms_fraction=nan,
               orientation_error_rms_deg=nan, orientation_error_max_deg=nan)  # fmt: skip
    if not mask.any():
        return out
    axis, sign, f_set = tracking_normal(session, mask)
    ang, idx = orientation_errors(session, mask, axis, sign)
    member = np.zeros(n, dtype=bool)
    member[order] = True
    if not seam.closed:
        member[[0, n - 1]] = False  # nearest an open seam's end sample: beyond it, not on it
    inside = member[idx]
    if not inside.any():
        return out
    f_true, _ = normal_forces(session, mask, axis, sign)
    err = f_true[inside] - f_set
    rms = float(np.sqrt(np.mean(err**2)))
    out.update(
        ticks=int(inside.sum()),
        force_error_rms_n=rms,
        force_error_rms_fraction=rms / f_set if f_set > 0 else nan,
        orientation_error_rms_deg=float(np.sqrt(np.mean(ang[inside] ** 2))),
        orientation_error_max_deg=float(np.max(ang[inside])),
    )
    return out


def taught_stretch(session: Session, mask: np.ndarray) -> dict[str, Any] | None:
    """metrics.json's `tracking.stretch` for an open pass (`open_pass_move`): the stretch it was
    taught (`taught_stretch_indices`: from the move's start to its end point, distance or the
    contour's end) and its figures (`stretch_figures`). None for a closed contour or a task
    without an open pass."""
    k = open_pass_move(session, mask)
    if k is None:
        return None
    order, ends = taught_stretch_indices(session, k)
    return {
        "move": session.run.moves[k].name,
        "ends_at": ends,
        **stretch_figures(session, order, mask),
    }


def compute_metrics(session: Session, *, preset_name: str) -> dict[str, Any]:
    run = session.run
    tel = session.telemetry
    st = session.state
    sim_time = float(tel["time_s"][-1] - tel["time_s"][0]) if tel.n else 0.0
    wall = session.wall_time_s
    out: dict[str, Any] = {
        "preset": preset_name,
        "outcome": st.outcome,
        "reason": st.reason,
        "completed": st.outcome == "completed",
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "realtime_factor": sim_time / wall if wall > 0 else None,
        # True: figures judged on the simulation's truth; False: on what was measured (a robot)
        "ground_truth": session.has_truth,
        "moves": [
            {"name": m.name, "outcome": m.outcome, "reason": m.reason, "duration_s": m.duration_s}
            for m in st.moves
        ],
    }
    if tel.n == 0:
        return out
    truth = session.has_truth
    mask = tracking_mask(session)
    tool = TOOLS[run.preset.cell.tool]
    seam = run.workpiece.seam
    contact_all = contact_flags(session)
    tracking: dict[str, Any] = {"ticks": int(mask.sum())}
    if mask.any():
        normal_axis, sign, f_set = tracking_normal(session, mask)
        f_true, f_meas = normal_forces(session, mask, normal_axis, sign)
        contact = contact_all[mask]
        err = f_true - f_set
        tracking.update(
            force_source="simulated contact" if truth else "F/T sensor (measured)",
            force_setpoint_n=f_set,
            force_error_rms_n=float(np.sqrt(np.mean(err**2))),
            force_error_max_n=float(np.max(np.abs(err))),
            measured_force_error_rms_n=float(np.sqrt(np.mean((f_meas - f_set) ** 2))),
            contact_ratio=float(np.mean(contact)),
            # below 1 where the contour turned faster than the move's angular speed limit allows
            speed_override_min=float(np.min(tel["speed_override"][mask])),
            speed_mean_m_s=float(
                np.mean(np.linalg.norm(tel["twist_meas_task"][mask][:, :3], axis=1))
            ),
        )
        if seam is not None:
            pts_all = tool_points(session, contact_in_tracked_moves(session, mask))
            cov, _ = seam_coverage(seam, pts_all, tool.tip_radius_m)
            ang, _ = orientation_errors(session, mask, normal_axis, sign)
            tracking.update(
                coverage=cov,
                orientation_error_rms_deg=float(np.sqrt(np.mean(ang**2))),
                orientation_error_max_deg=float(np.max(ang)),
            )
            stretch = taught_stretch(session, mask)
            if stretch is not None:
                tracking["stretch"] = stretch
    out["tracking"] = tracking
    deburring = deburring_metrics(session, deburring_phase(session, mask))
    if deburring is not None:
        out["deburring"] = deburring
    clear: dict[str, float | None] = dict.fromkeys(KIND_NAMES)
    if run.cell.clearance is not None:
        clear_mm = np.min(tel["clearance_true_m"], axis=0) * 1e3  # (K,) over the whole run
        clear = dict(zip(KIND_NAMES, clear_mm.tolist(), strict=True))
        out["clearance"] = {
            # measured up to the contact margin: a value equal to it means "at least"
            "margin_mm": run.cell.clearance.margin_m * 1e3,
            **{f"{k}_mm": v for k, v in clear.items()},
        }
    share_raw = tel["arm_twist_along_relative"].sum(axis=0)
    total = float(share_raw.sum())
    share_meas = measured_motion_share(session)
    out["arms"] = {
        a: {
            "min_joint_margin": float(np.min(tel["min_joint_margin"][:, k])),
            "min_manipulability": float(np.min(tel["manipulability"][:, k])),
            "min_wrist": float(np.min(tel["wrist"][:, k])),
            "min_elbow": float(np.min(tel["elbow"][:, k])),
            "min_shoulder_m": float(np.min(tel["shoulder_m"][:, k])),
            "motion_share": float(share_raw[k] / total) if total > 0 else 0.0,  # commanded
            "motion_share_measured": None if share_meas is None else share_meas[k],
            "min_clearance_mm": (
                None if clear[ARM_KINDS[a][0]] is None else min(clear[n] for n in ARM_KINDS[a])
            ),
        }
        for k, a in enumerate(ARMS)
    }
    q = tel["q_rad"]
    lo, hi = run.kin.lower, run.kin.upper
    out["joint_limits_crossed"] = bool(np.any(q < lo - 1e-9) or np.any(q > hi + 1e-9))
    damped = tel["damping"] > 0
    out["damping"] = {
        "active_fraction": float(np.mean(damped)),
        "task_residual_max": float(np.max(tel["task_residual"])) if tel.n else 0.0,
    }
    tick = tel["tick_us"]
    out["control_tick_us"] = {
        "median": float(np.median(tick)),
        "p99": float(np.percentile(tick, 99)),
    }
    return out
