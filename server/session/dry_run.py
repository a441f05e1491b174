"""The kinematic dry run of a task before Run: the tracking move walked along the part.

The check before Run (`precheck`) looked at the start only; a task whose start is fine can still
run into a joint limit, a singularity, the other arm or the part half-way round (ring_3d_single
stops at A5's limit after 58 % of the ring). This walks the path the tracking move will follow —
the part's seam, or the section of the part through the taught point (`setup.taught_path`'s
plane, ordered as a loop; also when the move goes round a closed loop on a part whose seam is
open, as on a wall's face) — from the task's start configuration, with the task's own redundancy
resolution (`redundancy.RedundancyResolver`: the mode, the arm weights, the damped least squares
and the null-space objectives; in relative mode both arms share the motion as the controller
would), and records per sample (every `SAMPLE_M`):

- the smallest joint margin of the moving arms (fraction of range) against the move's
  `limits.joint_margin_stop` (the safety stop `joint_limit`);
- each moving arm's manipulability against `redundancy.min_manipulability` and the task
  Jacobian's smallest singular value against the stop's fraction of the damping threshold
  (`singularity`);
- how far the resolved pose is from the path (`reach`: a target the arms cannot follow);
- the clearances of the arms to each other, to the part and to the table, and of the tool's
  stem to the part, from MuJoCo's own collision detection on the cell's model (the same contact
  list `server.cell.clearance` scans in a run): below zero is the run's `collision`;
- the collision model's error at the path point (`scenes.collision`), against
  `collision_error_bound`: what tracking tolerates, at most half the tip radius (Run refuses a
  path where the simulated ball would ride on a surface that is not the part's).

The walk ends where the move's stop rule ends it, or where it runs out of time
(`max_duration_s` at its speed: the run ends `timeout` there, and nothing beyond is reached).

The tool point is walked on the ball centre's path: the path point plus the offset the ball has
from it at the first contact (tip radius along the outward normal, and the start's lean along
the path's binormal), carried along in the path's frame (tangent, normal, binormal). The tool's
axis keeps its angle to that frame; its turn about its own axis is free (the tracker turns the
frame there, not the wrist: `hybrid_law.split_spin`). Time runs at the move's speed, which only
matters for the null-space objectives' rate and the part arm's own motion (feedforward); the
steps are 1 mm and at most 50 ms. Not modelled: the compliance's deflection (the arms stand
F/k_c, 4 mm at 20 N on 5 N/mm, closer to the part than the rigid model says), the tracker's lag
and the speed override; measured against real runs: ring_3d_single flagged at 183 mm, run
stopped at 183 mm (A5); a 0.8 m wall's loop flagged at (20, −400, 20) mm, run stopped within
9 mm of it (singularity); the closest arm-to-arm clearance on a held ellipse 14.4 mm against
the run's 14.0 mm; but on an imported wavy wall held by the part arm, flagged (tool arm on the
part) at 270 mm where the run collided at 184 mm, where the dry run had 12 mm clearance.

The first failing sample is the result (`DryRun.first`): its index, the point in the workpiece
frame, the check, the number against its limit, and one line naming the field to change.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from scenes.arms import ARM_NAMES, JOINT_NAMES, TOOLS
from scenes.collision import collision_error_bound
from scenes.workpiece import Workpiece
from server.control.kinematics import DualArmModel
from server.control.redundancy import RedundancyResolver
from server.control.safety import SIGMA_STOP_FRACTION, ArmMonitor
from server.control.task_frame import relative_jacobian
from server.session.plant_config import pose_from_spec
from task_library.schema import TRANSLATIONS, MoveSpec, Preset

SAMPLE_M = 3e-3  # the checks' spacing along the path
SUBSTEP_M = 1e-3  # the resolution's step along the path
REACH_TOL_M = 2e-3  # the resolved tool point further than this off the path: not reached
REACH_TOL_RAD = np.deg2rad(3.0)
CLEARANCE_MIN_M = 0.0  # below: a collision (the run's `collision` outcome)
MAX_PATH_M = 5.0  # a walk never goes further than this (a pass with no length of its own)
CATCH_UP_STEPS = 8  # steps at most towards one target (one where the path runs smooth)
MAX_STEP_S = 0.05  # the resolution's time step at most (a slow move: several per SUBSTEP_M)

CHECKS = ("reach", "joint_limit", "singularity", "clearance", "collision_model")
_CLEARANCE_WORDS = {
    "tool_arm_to_part_arm": "the tool arm to the part arm",
    "tool_arm_to_workpiece": "the tool arm to the part",
    "tool_arm_to_table": "the tool arm to the table",
    "tool_to_workpiece": "the tool's stem to the part",
    "part_arm_to_table": "the part arm to the table",
    "part_arm_to_workpiece": "the part arm to the part",
}


@dataclass(frozen=True)
class DryRunFailure:
    index: int  # the sample (0: the first contact)
    point_wp_m: np.ndarray  # (3,) the path point there, workpiece frame [m]
    check: str  # one of CHECKS
    value: float  # the number found (the check's unit: fraction, m³, m, rad…)
    limit: float  # the limit it crossed
    travel_m: float  # how far along the pass it is
    field: str  # the schema path the line names
    line: str  # `field: …` in the operator's words (the check before Run's problem)


@dataclass
class DryRun:
    """Per sample along the pass (N,) and the first failure (None: it passes)."""

    move_index: int | None  # the tracking move walked (None: no move tracks a contour)
    points_wp_m: np.ndarray  # (N, 3) path points, workpiece frame
    travel_m: np.ndarray  # (N,) distance along the pass
    joint_margin: np.ndarray  # (N,) smallest of the moving joints (fraction of range)
    manipulability: np.ndarray  # (N, 2) tool arm, part arm [m³]
    sigma_min: np.ndarray  # (N,) of the weighted task Jacobian
    reach_error_m: np.ndarray  # (N,)
    clearance_m: dict[str, np.ndarray]  # kind → (N,) (capped at the cell's contact margin)
    collision_error_m: np.ndarray  # (N,) (zeros where the collision model is exact)
    first: DryRunFailure | None
    pass_length_m: float  # what the move would travel (the stop rule's length)
    elapsed_s: float
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.first is None


# --- the path --------------------------------------------------------------------------------
def _tracking_move(preset: Preset) -> tuple[int, MoveSpec] | None:
    for i, m in enumerate(preset.moves):
        if m.tracking.mode != "off":
            return i, m
    return None


def _ordered_path(preset: Preset, workpiece: Workpiece, move: MoveSpec, p0: np.ndarray):
    """(points, normals, closed) of the contour the move tracks, ordered: the part's seam,
    or, when the part has none or the move goes round a closed loop where the seam is open (a
    wall's face: the tool goes on round the wall's end), the part's section loop through the
    start square to the axis the tracking turns about. None when neither exists."""
    s = workpiece.seam
    seam = None if s is None else (np.asarray(s.points_m), np.asarray(s.normals), bool(s.closed))
    # a move that runs to the contour's end goes on past an open seam's end (it stops short of
    # the part's edge) to the edge itself: walked on the section loop too, up to the corner
    to_end = getattr(move.stop, "contour_end_after_mm", None) is not None
    if seam is not None and (seam[2] or not (move.stop.closed_loop or to_end)):
        return seam
    from scenes.mesh_seam import section_seam
    from scenes.workpiece import WorkpieceError

    axes = move.tracking.axes
    if len(axes) != 1:
        return seam
    R_tool_task = pose_from_spec(move.task_frame.pose).rotation
    R_wp_tool = pose_from_spec(preset.start.tool_in_workpiece).rotation
    R_wp_task = R_wp_tool @ R_tool_task
    b = R_wp_task[:, "xyz".index(axes[0][1])]
    try:
        loop = section_seam(workpiece.mesh, p0, b)
    except WorkpieceError:
        return seam
    return np.asarray(loop.points_m), np.asarray(loop.normals), True


def _pass_length(move: MoveSpec, points: np.ndarray, closed: bool) -> float:
    """How far the tracking move goes along the ordered `points`: its stop rule's length (a
    closed loop: the loop; a distance: that; an end plane: where the path crosses it), else the
    path (to an open contour's end, or once round)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    whole = float(s[-1])
    st = move.stop
    lengths = []
    if st.closed_loop:
        lengths.append(whole)
    if st.distance_mm is not None:
        lengths.append(st.distance_mm / 1000.0)
    plane = getattr(st, "past_plane", None)  # an end point clicked on the contour
    if plane is not None:
        from task_library.schema import END_PLANE_RADIUS_MM

        P, n = np.array(plane.point_mm) / 1000.0, np.array(plane.normal)
        d = (points - P) @ n
        near = np.linalg.norm(points - P, axis=1) < END_PLANE_RADIUS_MM / 1000.0
        crossed = np.flatnonzero((d[1:] >= 0.0) & (d[:-1] < 0.0) & near[1:])
        if len(crossed):
            lengths.append(float(s[crossed[0] + 1]))
    if getattr(st, "contour_end_after_mm", None) is not None:
        lengths.append(_first_corner(points, s, st.contour_end_after_mm / 1000.0, whole))
    if not lengths:
        lengths.append(whole)
    length = min(lengths) if st.combine == "any" else max(lengths)
    return float(min(length, MAX_PATH_M, whole))


CORNER_DEG = 45.0  # the contour's end: its tangent turns this much within CORNER_SPAN_M
CORNER_SPAN_M = 0.01
CORNER_ROLL_M = 0.005  # the ball rolls this far round the edge before the move ends


def _first_corner(points: np.ndarray, s: np.ndarray, after_m: float, whole: float) -> float:
    """How far along the ordered `points` (arc length `s`) the contour ends: the first corner
    (the tangent turning by CORNER_DEG within CORNER_SPAN_M) beyond `after_m`, plus the ball's
    roll round it; the whole path when there is none."""
    t = np.diff(points, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    mid = 0.5 * (s[1:] + s[:-1])
    back = np.searchsorted(mid, mid - CORNER_SPAN_M).clip(0, len(mid) - 1)
    turned = np.degrees(np.arccos(np.clip(np.sum(t * t[back], axis=1), -1.0, 1.0)))
    found = np.flatnonzero((turned > CORNER_DEG) & (mid > after_m))
    return float(min(whole, mid[found[0]] + CORNER_ROLL_M)) if len(found) else whole


def _frames(points: np.ndarray, normals: np.ndarray, closed: bool):
    """(tangents, normals ⟂ tangents, binormals) along ordered points."""
    if closed:
        t = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    else:
        t = np.gradient(points, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    n = normals - t * np.sum(normals * t, axis=1, keepdims=True)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return t, n, np.cross(t, n)


def _walk_order(points, normals, closed, p_contact, travel_wp):
    """The path from the point nearest the contact, in the direction of travel."""
    k0 = int(np.argmin(np.linalg.norm(points - p_contact, axis=1)))
    t, _, _ = _frames(points, normals, closed)
    forward = float(t[k0] @ travel_wp) >= 0.0
    n = len(points)
    if closed:
        idx = (k0 + np.arange(n + 1)) % n if forward else (k0 - np.arange(n + 1)) % n
    else:
        idx = np.arange(k0, n) if forward else np.arange(k0, -1, -1)
    return points[idx], normals[idx]


def _approach_direction(preset: Preset, T_wp_start: np.ndarray) -> np.ndarray:
    """(3,) the first move's velocity-controlled translation, workpiece frame (unit; zeros: none)."""
    m = preset.moves[0]
    v = np.array([getattr(m.directions, a).velocity_mm_s or 0.0 for a in TRANSLATIONS])
    R = pose_from_spec(m.task_frame.pose).rotation
    R_wp = R if m.task_frame.attached_to == "workpiece" else T_wp_start[:3, :3] @ R
    n = float(np.linalg.norm(v))
    return R_wp @ v / n if n > 0 else np.zeros(3)


def _resample(points: np.ndarray, normals: np.ndarray, step: float, length: float):
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    length = min(length, float(s[-1]))
    n = max(2, int(np.ceil(length / step)) + 1)
    s_new = np.linspace(0.0, length, n)
    p = np.column_stack([np.interp(s_new, s, points[:, k]) for k in range(3)])
    nn = np.column_stack([np.interp(s_new, s, normals[:, k]) for k in range(3)])
    return s_new, p, nn


# --- the walk --------------------------------------------------------------------------------
class _Clearance:
    """MuJoCo's collision detection on the cell's model at given joints (own MjData)."""

    def __init__(self, preset: Preset, workpiece: Workpiece) -> None:
        import mujoco

        from scenes.cell_mjcf import build_cell_xml
        from server.cell.clearance import CLEARANCE_KINDS, ClearanceMonitor
        from server.session.plant_config import cell_config

        self._mj = mujoco
        config = cell_config(preset, workpiece)
        steps = max(1, round(config.servo.control_period_s / config.cell.timestep_s))
        model = mujoco.MjModel.from_xml_string(
            build_cell_xml(config.workpiece, config.cell, steps_per_period=steps)
        )
        self.model = model
        self.data = mujoco.MjData(model)
        names = [f"{a}/{j}" for a in ARM_NAMES for j in JOINT_NAMES]
        self._qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in names])
        self._margin = config.cell.clearance_margin_m
        self._mon = ClearanceMonitor(model, margin_m=self._margin)
        self.kinds = tuple(CLEARANCE_KINDS)

    def at(self, q: np.ndarray) -> np.ndarray:
        from server.cell.clearance import scan_contacts

        mj, d = self._mj, self.data
        d.qpos[self._qadr] = q
        mj.mj_kinematics(self.model, d)
        mj.mj_collision(self.model, d)
        now, least = np.empty(len(self.kinds)), np.full(len(self.kinds), np.inf)
        con = d.contact
        scan_contacts(con.geom, con.dist, self._mon.geom_class, self._mon.pair_kind,
                      self._margin, now, least)  # fmt: skip
        return now


def _collision_errors(workpiece: Workpiece, points: np.ndarray, bound: float) -> np.ndarray:
    if workpiece.collision_error_max_m <= bound or not len(points):
        return np.zeros(len(points))
    from scenes.collision import distance_to_collision_surface

    if workpiece.seam is not None:
        return np.asarray(distance_to_collision_surface(points, workpiece.collision_pieces))
    # an imported mesh's section: the path point nearest the true surface, then its distance
    import trimesh

    on, _, _ = trimesh.proximity.closest_point(workpiece.mesh, points)
    return np.asarray(distance_to_collision_surface(on, workpiece.collision_pieces))


def _contact_offset(p_start, p_path, b, approach) -> np.ndarray:
    """The ball centre at the first contact, as an offset in the path frame (t, n, b): the tip
    radius out along n (added by the caller), the start's lean along b kept unless the approach
    runs along b."""
    lean_b = float((p_start - p_path) @ b) if abs(float(approach @ b)) < 0.5 else 0.0
    return np.array([0.0, 0.0, lean_b])


def dry_run(
    preset: Preset,
    workpiece: Workpiece,
    kin: DualArmModel,
    q_start: np.ndarray,
) -> DryRun:
    """Walk the task's tracking move from `q_start` (module docstring). Deterministic; never
    raises for a task that cannot run (that is its result)."""
    t_begin = time.perf_counter()
    found = _tracking_move(preset)
    empty = np.zeros((0, 3))
    if found is None:
        return DryRun(None, empty, np.zeros(0), np.zeros(0), np.zeros((0, 2)), np.zeros(0),
                      np.zeros(0), {}, np.zeros(0), None, 0.0, time.perf_counter() - t_begin,
                      ["no move tracks a contour: only the start was checked"])  # fmt: skip
    mi, move = found
    tool = TOOLS[preset.cell.tool]
    T_wp_start = pose_from_spec(preset.start.tool_in_workpiece).matrix()
    p_start = T_wp_start[:3, 3]
    path = _ordered_path(preset, workpiece, move, p_start)
    if path is None:
        return DryRun(mi, empty, np.zeros(0), np.zeros(0), np.zeros((0, 2)), np.zeros(0),
                      np.zeros(0), {}, np.zeros(0), None, 0.0, time.perf_counter() - t_begin,
                      ["no contour passes the start: only the start was checked"])  # fmt: skip
    points, normals, closed = path
    # the direction of travel: the move's velocity-controlled translation, in the workpiece
    R_tool_task = pose_from_spec(move.task_frame.pose).rotation
    R_wp_task = T_wp_start[:3, :3] @ R_tool_task
    v_task = np.array([getattr(move.directions, a).velocity_mm_s or 0.0 for a in TRANSLATIONS])
    speed = max(float(np.linalg.norm(v_task)) / 1000.0, 1e-3)
    travel_wp = R_wp_task @ v_task
    ordered_p, ordered_n = _walk_order(points, normals, closed, p_start, travel_wp)
    length = _pass_length(move, ordered_p, closed)
    # no further than the move gets in the time it may take (it then ends `timeout`)
    length = min(length, move.max_duration_s * speed)
    s_fine, p_fine, n_fine = _resample(ordered_p, ordered_n, SUBSTEP_M, length)
    t_f, n_f, b_f = _frames(p_fine, n_fine, closed=False)
    # the ball centre's offset at the first contact, carried in the path frame
    off = _contact_offset(p_start, p_fine[0], b_f[0], _approach_direction(preset, T_wp_start))
    off[1] = tool.tip_radius_m
    centres = p_fine + off[0] * t_f + off[1] * n_f + off[2] * b_f
    F0 = np.column_stack([t_f[0], n_f[0], b_f[0]])
    z0_in_F = F0.T @ T_wp_start[:3, 2]  # the tool axis, in the first path frame
    # the path frames as matrices with columns t, n, b (a row-stacked reshape is their
    # transpose: equal on a part whose b is its z, wrong for an axis lying on its side)
    z_goal = np.stack([t_f, n_f, b_f], axis=2) @ z0_in_F  # (N, 3) wp axes

    red = preset.redundancy
    if red.mode == "feedforward" and not red.part_motion.feedforward_to_tool:
        # the kinematic question is whether the tool arm can follow the part's own motion; the
        # run's force loop absorbs what is not fed forward (a force error, not a reach limit)
        part_motion = red.part_motion.model_copy(update={"feedforward_to_tool": True})
        red = red.model_copy(update={"part_motion": part_motion})
    resolver = RedundancyResolver(kin, red)
    resolver.q_posture = q_start  # the tare's posture reference
    monitor = ArmMonitor(kin, resolver.objectives)
    moving = (True, red.mode != "single")
    cols = [slice(0, 6), slice(6, 12)]
    lower, upper = kin.lower, kin.upper
    inv_span = 1.0 / (upper - lower)
    holder_on_arm = kin.holder == "part_arm"
    margin_stop = move.limits.joint_margin_stop
    min_manip = red.min_manipulability
    sigma_stop = SIGMA_STOP_FRACTION * red.singular_value_threshold
    clear = _Clearance(preset, workpiece)
    bound, bound_what = collision_error_bound(tool.tip_radius_m, tool.name)
    every = max(1, round(SAMPLE_M / SUBSTEP_M))
    sample_idx = list(range(0, len(s_fine), every))
    if sample_idx[-1] != len(s_fine) - 1:
        sample_idx.append(len(s_fine) - 1)
    coll_err = _collision_errors(workpiece, p_fine[sample_idx], bound)

    q = np.array(q_start, dtype=float)
    rows: dict[str, list] = {k: [] for k in ("margin", "manip", "sigma", "reach")}
    clear_rows: list[np.ndarray] = []
    first: DryRunFailure | None = None
    dt = SUBSTEP_M / speed
    sigma = np.inf
    k_sample = 0
    # the first leg: from the start pose onto the first contact (the approach), then the pass
    targets = [(centres[0], z_goal[0], 2.0 * dt)] + [
        (centres[i], z_goal[i], dt) for i in range(1, len(centres))
    ]
    for i, (c_goal, zg, step_dt) in enumerate(targets):
        # steps of at most MAX_STEP_S towards each target (the null-space objectives and the
        # part arm's own motion act per time: a slow move gets more of them per mm, as in the
        # run); more where the path jumps (the approach leg, the ball rolling round a sharp
        # corner: its centre's offset turns with the normal), until it is reached
        n_steps = max(1, int(np.ceil(step_dt / MAX_STEP_S - 1e-9)))
        h = step_dt / n_steps
        for it in range(n_steps + CATCH_UP_STEPS - 1):
            kin.update(q)
            T_w_wp = kin.pose("workpiece")
            T_w_tp = kin.pose("tool_arm/tool_point")
            p_goal_w = T_w_wp[:3, :3] @ c_goal + T_w_wp[:3, 3]
            z_goal_w = T_w_wp[:3, :3] @ zg
            z = T_w_tp[:3, 2]
            e_p = p_goal_w - T_w_tp[:3, 3]
            cr = np.cross(z, z_goal_w)
            s = float(np.linalg.norm(cr))
            e_r = cr / s * np.arctan2(s, float(z @ z_goal_w)) if s > 1e-12 else np.zeros(3)
            J_tp = kin.jacobian("tool_arm/tool_point")
            J_wp = kin.jacobian("workpiece") if holder_on_arm else None
            J_rel = relative_jacobian(J_tp, J_wp, T_w_tp[:3, 3], T_w_tp[:3, 3], T_w_wp[:3, 3],
                                      at_tool_point=True)  # fmt: skip
            if (
                it >= n_steps
                and np.linalg.norm(e_p) < 0.2 * REACH_TOL_M
                and s < 0.2 * REACH_TOL_RAD
            ):
                break
            share = 1.0 / (n_steps - it) if it < n_steps else 1.0  # the rest of the way, evenly
            twist = np.concatenate([e_p, e_r]) * (share / h)
            res = resolver.resolve(J_rel, twist, q, T_w_wp[:3, :3])
            sigma = res.sigma_min
            q = q + res.qd * h
        if i != sample_idx[k_sample]:
            continue
        k_sample += 1
        # the sample's figures at the resolved q
        kin.update(q)
        T_w_wp = kin.pose("workpiece")
        T_w_tp = kin.pose("tool_arm/tool_point")
        p_tp_wp = T_w_wp[:3, :3].T @ (T_w_tp[:3, 3] - T_w_wp[:3, 3])
        z_wp = T_w_wp[:3, :3].T @ T_w_tp[:3, 2]
        e_pos = float(np.linalg.norm(p_tp_wp - c_goal))
        e_ang = float(np.arccos(np.clip(z_wp @ zg, -1.0, 1.0)))
        conds, _ = monitor.conditions(q)
        marg = np.minimum(q - lower, upper - q) * inv_span
        margin = min(float(marg[cols[a]].min()) for a in range(2) if moving[a])
        manip = (conds.tool_arm.manipulability, conds.part_arm.manipulability)
        cl = clear.at(q)
        rows["margin"].append(margin)
        rows["manip"].append(manip)
        rows["sigma"].append(sigma)
        rows["reach"].append(e_pos)
        clear_rows.append(cl)
        if first is not None:
            continue
        n = len(rows["margin"]) - 1
        where = p_fine[i]
        checks: list[tuple[str, float, float, str]] = []
        if margin < margin_stop:
            arm_j = int(np.argmin(np.where(np.repeat(moving, 6), marg, np.inf)))
            checks.append(("joint_limit", margin, margin_stop,
                           f"{kin.joint_names[arm_j]} within {margin:.1%} of its limit "
                           f"(the stop is at {margin_stop:.0%})"))  # fmt: skip
        for a, arm in enumerate(("tool_arm", "part_arm")):
            if min_manip > 0 and moving[a] and manip[a] < min_manip:
                checks.append(("singularity", manip[a], min_manip,
                               f"{arm} manipulability {manip[a]:.4f} below "
                               f"{min_manip:g}"))  # fmt: skip
        if sigma < sigma_stop:
            checks.append(("singularity", sigma, sigma_stop,
                           f"smallest singular value {sigma:.4f} of the task Jacobian below "
                           f"{sigma_stop:.4f}"))  # fmt: skip
        if e_pos > REACH_TOL_M or e_ang > REACH_TOL_RAD:
            checks.append(("reach", e_pos, REACH_TOL_M,
                           f"the arms cannot follow the path: the tool point stays "
                           f"{e_pos * 1e3:.1f} mm / {np.rad2deg(e_ang):.1f}° off it"))  # fmt: skip
        # the collision model first: where it is off, the clearances to the part mean nothing
        if coll_err[n] > bound:
            checks.append(("collision_model", float(coll_err[n]), bound,
                           f"the collision surface is {coll_err[n] * 1e3:.2f} mm off the real "
                           f"surface there (the bound is {bound_what})"))  # fmt: skip
        for k, kind in enumerate(clear.kinds):
            if cl[k] < CLEARANCE_MIN_M:
                checks.append(
                    (
                        "clearance",
                        float(cl[k]),
                        CLEARANCE_MIN_M,
                        f"{_CLEARANCE_WORDS[kind]} {cl[k] * 1e3:.1f} mm: a collision",
                    )
                )
        if checks:
            check, value, limit, what = checks[0]
            first = _failure(preset, mi, move, n, where, check, value, limit,
                             float(s_fine[i]), length, what)  # fmt: skip
    elapsed = time.perf_counter() - t_begin
    result = DryRun(
        mi, p_fine[sample_idx], s_fine[sample_idx], np.array(rows["margin"]),
        np.array(rows["manip"]).reshape(-1, 2), np.array(rows["sigma"]), np.array(rows["reach"]),
        {k: np.array([c[j] for c in clear_rows]) for j, k in enumerate(clear.kinds)},
        coll_err, first, length, elapsed,
    )  # fmt: skip
    return result


def _failure(preset, mi, move, n, where, check, value, limit, travel, length, what):
    """The failure's line, naming the field whose change fixes it."""
    at = np.round(where * 1e3, 1).tolist()
    place = (
        f"the dry run of move {mi + 1} ({move.name}) fails {travel * 1e3:.0f} mm into its "
        f"{length * 1e3:.0f} mm pass, at {at} mm on the part: {check.replace('_', ' ')} — {what}"
    )
    if check == "collision_model":
        field_ = "cell.workpiece"
        fix = "export the part as an extrusion, or split it finer"
    elif check == "clearance" and travel < 5e-3:
        field_ = "start.tool_in_workpiece"
        fix = "start the task elsewhere on the part"
    else:
        shorter = max(0.0, travel - 10e-3)
        field_ = f"moves.{mi}.stop.distance_mm"  # the pass's length: a shorter one fixes it
        fixes = []
        if shorter >= 10e-3:
            fixes.append(f"stop the pass short of it (moves.{mi}.stop.distance_mm = "
                         f"{shorter * 1e3:.0f})")  # fmt: skip
        if preset.cell.holder == "part_arm":
            if preset.redundancy.mode != "relative":
                fixes.append("share the turn with the part arm (redundancy.mode = relative)")
            fixes.append("turn the part to start elsewhere (start.part_arm_deg)")
        else:
            fixes.append("hold the part with the part arm so that both arms share the turn "
                         "(cell.holder = part_arm, redundancy.mode = relative)")  # fmt: skip
        fix = ", or ".join(fixes)
    line = f"{field_}: {place}; {fix}"
    return DryRunFailure(n, np.array(where), check, float(value), float(limit), travel,
                         field_, line)  # fmt: skip
