"""A complete contour task proposed from one click on the part (the workbench's new-task flow).

Input: the clicked point P with its outward normal n̂, in the workpiece frame, and the part's axis
â (the workpiece z unless told otherwise: built-in parts and imported meshes stand on their base).
The contour through P runs round â, so it turns about b̂ = â, and its tangent is t̂ = b̂ × n̂ with
n̂ the clicked normal square to â (the normal itself on a straight wall; on a drafted wall the
normal without its lean along â, `taught_frame` says why). The taught frame C at P has x = t̂
(travel), y = b̂ (the axis the contour turns about), z = n̂ (out of the surface) — z along the
wall's normal, as every clicked frame in the workbench. The proposal, each piece editable
afterwards:

1. start: the tool point (ball centre) standing off along n̂ by tip radius + clearance;
2. `approach`: guarded, along −n̂ in the taught frame C (attached to the workpiece: at its start
   the controller runs exactly C), until the contact force exceeds a few newtons;
3. `track`: a tool frame with the axes of C — z force-controlled at −F (the tool pushes into the
   part along −n̂), x velocity-controlled at the feed, tracking on velocity about y (b̂, the axis
   the contour turns about) with the curvature model, stop on a closed loop;
4. `retract`: the same tool frame, +z (away from the part) by 20 mm.

A contour is `closed` (round the part: the loop stop, the default) or `open` (a wall: it runs
from the click in the direction the operator chooses, `direction` +1 along t̂ or −1 against
it: the frame then turns half a turn about n̂, x = −t̂ and y = −b̂, so travel is always +x) and
ends where the operator says (`OpenEnd`):
- `point`: a second click on the contour, the end point E with its normal: the move ends when
  the task origin passes the plane through E square to the direction of travel there
  (`stop.past_plane`; the origin, the ball's centre, stands a ball radius off E in that plane);
- `distance`: that much travel [mm] (`stop.distance_mm`);
- `contour_end`: where the contour ends — the wall ends or turns away faster than the tool can
  follow, and contact is lost: `completed`, "the contour ended (contact lost after N mm)"
  (`stop.contour_end_after_mm`); contact lost within the first `CONTOUR_END_MIN_MM` is still
  `contact_lost` (the tool never got going: no contour end, a failure).

How the stylus stands follows from who can make the turn about b̂. On the table one 6-joint arm
cannot turn a full circle about b̂ (ring_3d_single stops at a joint limit), so the stylus stands
along −b̂ and the turn is the frame spin about its own axis (disc_single). Held by the part arm,
the part hangs from the flange with b̂ down, where a stylus along b̂ would have to reach up under
it; there the stylus points along −n̂ and both arms share the turn in relative mode
(ring_3d_dual), with that preset's gains: K_tr = k_f/2 since the turn closes through both servos.

The contour of a clicked part is one nobody tuned for: its feed-forward and speed look-ahead come
from the curvature filter (`tracking.curvature_model`), not the shipped presets' integral.
Measured by `benchmarks/bench_taught_tasks.py` (a disc, a star, an ellipse on the table; the
thesis ring and a profiled ring on the part arm; 20 and 50 mm/s): force error RMS 0.5–1.8 %
against 0.6–8.5 %, orientation error max 0.9–4.0° against 2.6–18.9° (the part arm's rings at
50 mm/s: 2.1° / 4.0° against 14.0° / 18.9°), at a lower mean speed (the override's look-ahead:
the runs took 2–55 % longer).
"""

from __future__ import annotations

import math
from typing import Any, Literal, NamedTuple

import numpy as np

from scenes.arms import PART_ARM
from scenes.errors import DuetError
from scenes.rotations import matrix_to_rpy_deg
from task_library.schema import MESH_SUFFIXES, SCHEMA_VERSION, Preset
from task_library.storage import validate

Holder = Literal["table", "part_arm"]
Contour = Literal["closed", "open"]

# an open contour's end is contact lost only beyond this much travel (before it: contact_lost)
CONTOUR_END_MIN_MM = 10.0
MIN_STRETCH_MM = 10.0  # an open stretch shorter than this is no task

APPROACH_SPEED_MM_S = 10.0
CONTACT_FORCE_N = 5.0  # the guarded approach stops here (well above sensor noise, below F)
RETRACT_MM = 20.0
PART_ARM_START_DEG = (0.0, 0.0, 10.0, 0.0, 75.0, 180.0)  # the part hangs, axis vertical
# In that pose the workpiece's +y (θ = 90° about its axis) faces the tool arm, and A6 turns the
# hanging part about its own axis: A6 = 180° + (90° − θ) brings a click at θ there
FACING_TOOL_ARM_DEG = 90.0
# below this the clicked normal is along the part's axis (a top or bottom face): no contour
# round the axis passes there
_MIN_SIDE = math.sin(math.radians(20.0))


class ProposalError(DuetError, ValueError):
    """The click cannot start a contour task; the message says what to click instead."""


class OpenEnd(NamedTuple):
    """Where an open contour's tracking ends (the module docstring): kind `point` with the end
    click (`point_wp_m`, `normal_wp`, workpiece frame), `distance` with `distance_mm`, or
    `contour_end`."""

    kind: Literal["point", "distance", "contour_end"]
    distance_mm: float | None = None
    point_wp_m: tuple[float, float, float] | None = None
    normal_wp: tuple[float, float, float] | None = None


class Proposal(NamedTuple):
    preset: Preset
    T_wp_taught: np.ndarray  # (4, 4) the taught frame C in the workpiece frame [m]


def taught_frame(
    point_wp_m: np.ndarray, normal_wp: np.ndarray, part_axis_wp: np.ndarray = (0.0, 0.0, 1.0)
) -> np.ndarray:
    """C at the click: x = t̂ (tangent), y = â (the part's axis: the contour's turn axis), z = n̂
    (outward) square to â.

    On a straight wall n̂ is the clicked normal. On a drafted (tapered) wall the clicked normal
    leans along â by the draft angle φ; the contour still runs round â, so the frame must turn
    about â itself (turning about the normal's own binormal it rolls off the contour, measured:
    the stem hit an 18°-draft frustum a third of the way round). z is then the normal with its
    â-part removed: the tool presses square to the axis, and the draft's share of the contact
    force (F·tan φ along â) is carried by the velocity-controlled y."""
    n = np.asarray(normal_wp, float)
    n = n / np.linalg.norm(n)
    a = np.asarray(part_axis_wp, float)
    a = a / np.linalg.norm(a)
    n_side = n - a * float(a @ n)
    if np.linalg.norm(n_side) < _MIN_SIDE:
        raise ProposalError(
            "the clicked face is square to the part's axis (a top or bottom face): click the "
            "side wall where the contour runs round the part"
        )
    n_side /= np.linalg.norm(n_side)
    t = np.cross(a, n_side)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([t, a, n_side])
    T[:3, 3] = np.asarray(point_wp_m, float)
    return T


def _rotation_onto_z(a: np.ndarray) -> np.ndarray:
    """The smallest rotation R with R a = +z (half a turn about x for a = −z)."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    z = np.array([0.0, 0.0, 1.0])
    c = float(a @ z)
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(a, z)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def axis_is_z(part_axis_wp: np.ndarray) -> bool:
    a = np.asarray(part_axis_wp, float)
    return bool(np.allclose(a / np.linalg.norm(a), (0.0, 0.0, 1.0), atol=1e-9))


def upright_in_holder(
    part_axis_wp: np.ndarray,
    vertices_wp_m: np.ndarray,
    *,
    normal_wp: np.ndarray | None = None,
    facing_holder: np.ndarray | None = None,
) -> np.ndarray:
    """(4, 4) T_holder_wp: the part placed with its axis â along the holder's z, as a part
    standing on its base is (on the table: â up, resting on the fixture; in the part arm: â along
    the flange, its end face at the flange), centred on the holder's axis.

    Why the placement turns and the stylus does not (measured: `benchmarks/bench_generality.py
    --on-side`): a contour round a horizontal axis passes under the part, through the table and
    fixture it rests on (or, held by the part arm at its side wall, through the holder), and one
    6-joint arm cannot turn the stylus a full circle about a horizontal axis (ring_3d_single
    stops at a joint limit round a vertical one). With â along the holder's z the tasks are the
    ones measured on standing parts: the stylus along −â on the table (the turn is its spin),
    and in the part arm A6 turning the part about its own axis (`part_arm_start_deg`).

    `normal_wp` and `facing_holder` (horizontal, holder frame): the part is also turned about
    the holder's z so that the clicked side faces that way (on the table: the tool arm's side,
    where the standing parts' tasks start)."""
    R = _rotation_onto_z(part_axis_wp)
    if normal_wp is not None and facing_holder is not None:
        m = R @ np.asarray(normal_wp, float)
        f = np.asarray(facing_holder, float)
        turn = math.atan2(float(f[1]), float(f[0])) - math.atan2(float(m[1]), float(m[0]))
        c, s_ = math.cos(turn), math.sin(turn)
        R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]) @ R
    p = np.asarray(vertices_wp_m, float) @ R.T
    lo, hi = p.min(axis=0), p.max(axis=0)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [-(lo[0] + hi[0]) / 2.0, -(lo[1] + hi[1]) / 2.0, -lo[2]]
    return T


def part_arm_start_deg(normal_wp: np.ndarray) -> list[float]:
    """The part arm's start: the hanging pose, its A6 turned so that the clicked side (normal n̂
    square to the part's axis, workpiece frame) faces the tool arm, as θ = 90° does in
    ring_3d_dual: every click then starts the arms in the posture that preset goes round from
    (clicked elsewhere, the tool arm could not reach the start: an `unreachable` run)."""
    theta = math.degrees(math.atan2(float(normal_wp[1]), float(normal_wp[0])))
    turn = (FACING_TOOL_ARM_DEG - theta + 180.0) % 360.0 - 180.0  # [−180°, 180°)
    a6 = PART_ARM_START_DEG[5] + turn
    if a6 > PART_ARM.upper_deg[5]:  # the same pose a turn lower
        a6 -= 360.0
    return [*PART_ARM_START_DEG[:5], round(a6, 4)]


_END_WORDS = {"point": "the end point", "distance": "a distance", "contour_end": "its end"}


def _open_stop(
    end: OpenEnd, C: np.ndarray, part_axis_wp: tuple[float, float, float], speed_mm_s: float
) -> tuple[dict[str, Any], float]:
    """The track move's stop and time limit for an open contour ending at `end`."""
    # time at a quarter of the speed (the override slows tight stretches down), +10 s
    if end.kind == "distance":
        d = end.distance_mm
        if d is None or not MIN_STRETCH_MM <= d <= 5000.0:
            raise ProposalError(f"distance {d!r} mm: use {MIN_STRETCH_MM:g}–5000 mm")
        return {"distance_mm": float(d)}, min(300.0, round(4.0 * d / speed_mm_s + 10.0, 1))
    if end.kind == "contour_end":
        return {"contour_end_after_mm": CONTOUR_END_MIN_MM}, 300.0
    if end.point_wp_m is None or end.normal_wp is None:
        raise ProposalError("an end point needs the second click's point and normal")
    E = np.asarray(end.point_wp_m, float)
    chord_mm = float(np.linalg.norm(E - C[:3, 3])) * 1000.0
    if chord_mm < MIN_STRETCH_MM:
        raise ProposalError(
            f"the end point is {chord_mm:.1f} mm from the start: click at least "
            f"{MIN_STRETCH_MM:g} mm further along the contour"
        )
    if float((E - C[:3, 3]) @ C[:3, 0]) <= 0.0:
        raise ProposalError(
            "the end point lies behind the start for this direction of travel: flip the "
            "direction (the arrow at the click) or click the end on the other side"
        )
    # the direction of travel at E: the contour's tangent there (as at the start), the way the
    # move runs (the start's travel x continues into it)
    T_end = taught_frame(E, np.asarray(end.normal_wp, float), part_axis_wp)
    t_end = T_end[:3, 0]
    if float(T_end[:3, 1] @ C[:3, 1]) < 0.0:
        t_end = -t_end  # the start's frame was turned (direction −1): so is the end's
    stop = {"past_plane": {"point_mm": _pose(T_end)["xyz_mm"], "normal": t_end.tolist()}}
    return stop, 300.0


def _pose(T: np.ndarray) -> dict[str, list[float]]:
    rpy = matrix_to_rpy_deg(tuple(tuple(float(v) for v in row) for row in T[:3, :3]))
    return {
        "xyz_mm": [round(float(v) * 1000.0, 4) for v in T[:3, 3]],
        "rpy_deg": [round(v, 4) for v in rpy],
    }


def propose_contour_task(
    *,
    name: str,
    workpiece: str,
    workpiece_params: dict[str, float] | None = None,
    mesh_unit: Literal["m", "mm", "inch"] = "m",
    holder: Holder,
    tool: Literal["stylus", "burr"] = "stylus",
    tip_radius_m: float,
    T_wp_taught: np.ndarray,
    clearance_mm: float = 10.0,
    force_n: float = 20.0,
    speed_mm_s: float = 20.0,
    description: str = "",
    contour: Contour = "closed",
    direction: Literal[1, -1] = 1,
    end: OpenEnd | None = None,
    part_axis_wp: tuple[float, float, float] = (0.0, 0.0, 1.0),
    workpiece_in_holder: np.ndarray | None = None,
) -> Proposal:
    """The task of the module docstring for the taught frame C (`taught_frame`); an open contour
    (`contour = "open"`) runs `direction` along C's x and ends at `end`.

    A part whose axis â is not its z (lying on its side) is placed in its holder by
    `workpiece_in_holder` (T_holder_wp, `upright_in_holder`: â along the holder's z), which the
    proposal writes to `cell.workpiece_pose`; the part arm's start is chosen from the clicked
    normal in the holder frame. A part standing on its base (â = z) keeps the default placement.

    Raises ProposalError for a clearance, force or speed out of range, an open contour without
    an end or with an end point too close, and PresetError (from validation) if the result
    would not be a valid preset."""
    if not 1.0 <= clearance_mm <= 200.0:
        raise ProposalError(f"clearance {clearance_mm!r} mm: use 1–200 mm")
    if not 1.0 <= force_n <= 50.0:
        raise ProposalError(f"contact force {force_n!r} N: use 1–50 N (the force limit is 60 N)")
    if not 1.0 <= speed_mm_s <= 100.0:
        raise ProposalError(f"speed {speed_mm_s!r} mm/s: use 1–100 mm/s")
    C = np.array(T_wp_taught, float)
    if workpiece_in_holder is None and not axis_is_z(np.asarray(part_axis_wp)):
        raise ProposalError(
            "a part whose axis is not its z needs its placement in the holder "
            "(workpiece_in_holder: upright_in_holder(axis, the part's vertices))"
        )
    T_holder_wp = np.eye(4) if workpiece_in_holder is None else np.asarray(workpiece_in_holder)
    if contour == "open":
        if end is None:
            raise ProposalError(
                "an open contour needs an end: a second click, a distance or the contour's end"
            )
        if direction not in (1, -1):
            raise ProposalError(f"direction {direction!r}: use +1 or −1 (along or against x)")
        if direction == -1:  # half a turn about n̂: travel is +x either way
            C[:3, 0] *= -1.0
            C[:3, 1] *= -1.0
    elif end is not None:
        raise ProposalError("a closed contour ends where it began: give no end")
    t, b, n = C[:3, 0], C[:3, 1], C[:3, 2]
    standoff_m = tip_radius_m + clearance_mm / 1000.0
    start = np.eye(4)
    start[:3, 3] = C[:3, 3] + n * standoff_m
    if holder == "table":  # stylus along −b̂ (against the part's axis, whichever way the travel)
        flip = -1.0 if direction == -1 and contour == "open" else 1.0
        start[:3, :3] = np.column_stack([t, flip * n, -flip * b])  # the turn is its spin
    else:
        start[:3, :3] = np.column_stack([t, -b, -n])  # stylus along −n̂: both arms turn it
    tool_frame = np.eye(4)
    tool_frame[:3, :3] = start[:3, :3].T @ C[:3, :3]  # C's axes seen from the tool
    two_arms = holder == "part_arm"
    track: dict[str, Any] = {
        "name": "track",
        "task_frame": {"attached_to": "tool", "pose": _pose(tool_frame)},
        "require_contact": True,
        "max_duration_s": 300.0,
        "directions": {"x": {"velocity_mm_s": speed_mm_s}, "z": {"force_n": -force_n}},
        "tracking": {
            "mode": "velocity",
            "axes": ["ry"],  # y = b̂, the axis the contour turns about
            "gain_per_s": 4.0 if two_arms else 8.0,
            "chord_mm": 3.0 if two_arms else 1.5,
            "curvature_model": True,
        },
        "stop": {"closed_loop": True},
    }
    if contour == "open":
        assert end is not None
        track["stop"], track["max_duration_s"] = _open_stop(end, C, part_axis_wp, speed_mm_s)
    if two_arms:
        track["limits"] = {"max_angular_speed_deg_s": 30.0}
    approach_s = (standoff_m * 1000.0 + 10.0) / APPROACH_SPEED_MM_S
    data: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "name": name,
        "description": description
        or (
            f"Contour round {workpiece} ({holder}), taught by a click"
            if contour == "closed"
            else f"Open contour along {workpiece} ({holder}) to {_END_WORDS[end.kind]}, "  # type: ignore[union-attr]
            "taught by a click"
        ),
        "cell": {
            "workpiece": workpiece,
            "workpiece_params": dict(workpiece_params or {}),
            "mesh_unit": mesh_unit,
            **(
                {}  # a built-in part has its own seam
                if not workpiece.lower().endswith(MESH_SUFFIXES)
                else {"seam_plane": {"point_mm": _pose(C)["xyz_mm"], "normal": b.tolist()}}
            ),
            "holder": holder,
            "tool": tool,
            **({} if workpiece_in_holder is None else {"workpiece_pose": _pose(T_holder_wp)}),
        },
        "start": {"tool_in_workpiece": _pose(start)},
        "redundancy": {"mode": "single"},
        "moves": [
            {
                "name": "approach",
                "task_frame": {"attached_to": "workpiece", "pose": _pose(C)},
                "directions": {"z": {"velocity_mm_s": -APPROACH_SPEED_MM_S}},
                "stop": {"force_above_n": CONTACT_FORCE_N},
                "max_duration_s": round(approach_s + 1.0, 3),
            },
            track,
            {
                "name": "retract",
                "task_frame": {"attached_to": "tool", "pose": _pose(tool_frame)},
                "directions": {"z": {"velocity_mm_s": 20.0}},
                "stop": {"distance_mm": RETRACT_MM},
                "max_duration_s": 5.0,
            },
        ],
    }
    if two_arms:
        data["start"]["part_arm_deg"] = part_arm_start_deg(T_holder_wp[:3, :3] @ n)
        data["redundancy"] = {
            "mode": "relative",
            "min_manipulability": 0.02,
            "objectives": {
                "joint_limits": 1.0,
                "posture": 1.0,
                "wrist": 0.2,
                "elbow": 0.2,
                "shoulder": 0.2,
            },
        }
    return Proposal(validate(data, source="proposed task"), C)
