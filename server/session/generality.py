"""The generality suite: one preset per seeded part of `scenes.families`, run like any other.

The presets copy the shipped ones (`disc_single` for parts on the table, `ring_3d_dual` for the
part held by the part arm) with the same gains, limits and moves; only the part, the start pose
and the end of the tracking move change. The start is 15 mm off the seam along its normal at the
family's usual side (the normal nearest −x on the table, nearest +y on the part arm, within 45°
of θ = 180° / 90°; the wall's first seam point),
with the stylus turned so that its approach axis points along −normal. The seam is used to place
the start (as an operator teaching the part would) and for the metrics; the controller never
sees it.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from scenes.families import FAMILIES, min_radius_m
from scenes.generator_kit import SEAM_SPACING_M
from scenes.rotations import matrix_to_rpy_deg, rot_z, rpy_to_matrix
from scenes.workpieces import build_workpiece
from server.session.metrics import ball_centre_arc_m, stretch_figures
from server.session.runner import run_preset
from task_library.migration import migrate
from task_library.proposal import OpenEnd, propose_contour_task, taught_frame
from task_library.schema import Preset

START_STANDOFF_M = 0.015
# disc_single's stylus at θ = 180° (normal −x) and ring_3d_dual's at θ = 90° (normal +y)
_R_TABLE_AT_MINUS_X = rpy_to_matrix(np.deg2rad([180.0, 0.0, 90.0]))
_R_RING_AT_PLUS_Y = rpy_to_matrix(np.deg2rad([-90.0, 0.0, 180.0]))
_RING_PART_ARM_DEG = [0.0, 0.0, 10.0, 0.0, 75.0, 180.0]


class Case(NamedTuple):
    family: str
    seed: int
    speed_mm_s: float


def _start_index(family: str, seam) -> int:
    pts = seam.points_m
    if family == "wall":
        return 0
    # near the usual side, where the normal faces the arm as the shipped preset's does
    want = math.pi / 2 if family == "profiled_ring" else math.pi
    ang = np.arctan2(pts[:, 1], pts[:, 0])
    near = np.abs(np.angle(np.exp(1j * (ang - want)))) < math.radians(45.0)
    facing = seam.normals[:, :2] @ np.array([math.cos(want), math.sin(want)])
    return int(np.argmax(np.where(near, facing, -np.inf)))


def generality_preset(
    case: Case, *, curvature_model: bool = True, **part_params: float
) -> dict[str, Any]:
    """The preset (as TOML-shaped data) for one case, the part built with `part_params` on top
    of the seed; validate with `Preset.model_validate`."""
    if case.family not in FAMILIES:
        raise ValueError(f"unknown family {case.family!r}; valid: {', '.join(FAMILIES)}")
    wp = build_workpiece(case.family, seed=case.seed, **part_params)
    seam = wp.seam
    k = _start_index(case.family, seam)
    p, n = seam.points_m[k], seam.normals[k]
    heading = math.atan2(float(n[1]), float(n[0]))
    on_arm = case.family == "profiled_ring"
    if on_arm:
        R = rot_z(heading - math.pi / 2) @ _R_RING_AT_PLUS_Y
    else:
        R = rot_z(heading - math.pi) @ _R_TABLE_AT_MINUS_X
    start = (p + START_STANDOFF_M * n) * 1000.0
    v = float(case.speed_mm_s)
    length_mm = seam.length_m * 1000.0
    # time for the contour at a quarter of the speed (the override slows tight stretches down)
    track_time_s = round(4.0 * length_mm / v + 10.0, 1)
    if seam.closed:
        stop: dict[str, Any] = {"closed_loop": True}
    else:  # open: the operator taught its length (no further: beyond the seam's end there is
        # no normal to judge the frame by)
        stop = {"distance_mm": round(length_mm, 3)}
    track: dict[str, Any] = {
        "name": "track",
        "require_contact": True,
        "max_duration_s": track_time_s,
        "directions": {"x": {"velocity_mm_s": v}, "y": {"force_n": 20.0}},
        "tracking": {"mode": "velocity", "gain_per_s": 8.0, "curvature_model": curvature_model},
        "stop": stop,
    }
    approach: dict[str, Any] = {
        "name": "approach",
        "directions": {"y": {"velocity_mm_s": 10.0}},
        "stop": {"force_above_n": 5.0},
        "max_duration_s": 5.0,
    }
    retract: dict[str, Any] = {
        "name": "retract",
        "directions": {"y": {"velocity_mm_s": -20.0}},
        "stop": {"distance_mm": 20.0},
        "max_duration_s": 5.0,
    }
    preset: dict[str, Any] = {
        "schema_version": 1,
        "name": f"gen_{case.family}_{case.seed}_{int(v)}",
        "description": f"generality suite: {wp.description} at {v:g} mm/s",
        "cell": {
            "workpiece": case.family,
            "workpiece_params": {"seed": case.seed, **part_params},
            "holder": "part_arm" if on_arm else "table",
            "tool": "stylus",
            "compliance_n_mm": 5.0,
            "friction": 0.1,
        },
        "start": {
            "tool_in_workpiece": {
                "xyz_mm": start.round(6).tolist(),
                "rpy_deg": matrix_to_rpy_deg(R),
            }
        },
        "redundancy": {"mode": "single"},
        "moves": [approach, track, retract],
    }
    if on_arm:  # ring_3d_dual: relative mode, the ring's gains and the lean on the collar
        preset["start"]["part_arm_deg"] = _RING_PART_ARM_DEG
        preset["redundancy"] = {
            "mode": "relative",
            "min_manipulability": 0.02,
            "tool_arm_weight": 1.0,
            "part_arm_weight": 1.0,
            "objectives": {"joint_limits": 1.0, "posture": 1.0, "wrist": 0.2, "elbow": 0.2,
                           "shoulder": 0.2},
        }  # fmt: skip
        frame = {"attached_to": "tool", "pose": {"rpy_deg": [90.0, 0.0, 0.0]}}
        approach["task_frame"] = frame
        track["directions"]["z"] = {"force_n": 5.0}
        track["tracking"] = {"mode": "velocity", "axes": ["rz"], "gain_per_s": 4.0, "chord_mm": 3.0,
                             "curvature_model": curvature_model}  # fmt: skip
        track["limits"] = {"max_angular_speed_deg_s": 30.0}
    # written as the version-1 presets it copies (a tool frame's pose chains from move to move);
    # migrated like any version-1 file, so its frames run as they were written
    return migrate(preset).data


def run_case(case: Case, curvature_model: bool = True, **part_params: float) -> dict[str, Any]:
    """Run one case headless (the part built with `part_params` on top of the seed); the
    figures the suite prints (fractions and degrees), and the part's collision-model error."""
    preset = Preset.model_validate(
        generality_preset(case, curvature_model=curvature_model, **part_params)
    )
    metrics, session = run_preset(preset)
    tr = metrics.get("tracking", {})
    f_set = tr.get("force_setpoint_n") or 1.0
    seam = session.run.workpiece.seam
    return {
        "family": case.family,
        "seed": case.seed,
        "speed_mm_s": case.speed_mm_s,
        "min_radius_mm": min_radius_m(seam) * 1000.0,
        "collision_error_max_mm": session.run.workpiece.collision_error_max_m * 1000.0,
        "outcome": metrics["outcome"],
        "reason": metrics["reason"],
        "coverage": tr.get("coverage", 0.0),
        "force_error_rms": tr.get("force_error_rms_n", math.nan) / f_set,
        "force_error_max": tr.get("force_error_max_n", math.nan) / f_set,
        "orientation_error_rms_deg": tr.get("orientation_error_rms_deg", math.nan),
        "orientation_error_max_deg": tr.get("orientation_error_max_deg", math.nan),
        "speed_override_min": tr.get("speed_override_min", math.nan),
        "speed_mean_mm_s": tr.get("speed_mean_m_s", math.nan) * 1000.0,
        "wall_time_s": metrics.get("wall_time_s", math.nan),
    }


# The suite's verdict on shapes whose smallest radius is at least this (issue 14's figures).
JUDGED_MIN_RADIUS_MM = 25.0


def meets_figures(row: dict[str, Any]) -> bool:
    return (
        row["outcome"] == "completed"
        and row["coverage"] >= 0.99
        and row["force_error_rms"] <= 0.05
        and row["orientation_error_rms_deg"] <= 2.0
        and row["orientation_error_max_deg"] <= 6.0
    )


# --- open walls taught by a click (issue 27, item 1) ---------------------------------------

TIP_RADIUS_M = 0.005  # the stylus ball
STRETCH_MM = 200.0  # the taught stretch of a `distance` or `point` case
# the open walls (`scenes.families.OPEN_WALLS`): a straight wall, a curved one (convex to the
# tool), the sinusoidal benchmark wall (slopes to 57.5°) and that wall steepened to 60°
OPEN_WALL_SHAPES: dict[str, tuple[str, dict[str, float]]] = {
    "straight": ("sine_wall", {"amplitude_m": 0.0, "length_m": 0.4}),
    "curved": ("arc_wall", {"radius_m": 0.3, "length_m": 0.4}),
    "sinusoidal": ("sine_wall", {}),
    # the same wall steepened to slopes of 60°: A = tan 60° · L / (2π · periods), r_min 36.7 mm
    "sinusoidal60": ("sine_wall", {"amplitude_m": 0.1103}),
}
OPEN_WALL_ENDS = ("point", "distance", "contour_end")


class OpenWallCase(NamedTuple):
    shape: str  # a key of OPEN_WALL_SHAPES
    seed: int  # draws the click point and the direction
    speed_mm_s: float


def _offset_arc_mm(seam, tip_radius_m: float) -> np.ndarray:
    """Cumulative length [mm] along the ball centre's path (the seam offset by the ball's radius
    along its normal): what the move's travel measures."""
    return ball_centre_arc_m(seam, np.arange(len(seam.points_m)), tip_radius_m) * 1e3


def open_wall_click(case: OpenWallCase, end: str) -> tuple[int, int, int]:
    """(the clicked seam index, the stretch's last index, the direction ±1) for a seeded case.

    The seed draws the direction and the click: on the sinusoidal wall at the start of a slope
    (one of its crests or troughs, ±5 mm: where the wall begins to climb to 57.5°), elsewhere
    anywhere the stretch fits. A `contour_end` case is clicked 40–80 mm before the seam's end
    in the direction of travel (the seam stops 20 mm before the wall's end) and runs to it;
    the others end `STRETCH_MM` further along the ball centre's path."""
    name, params = OPEN_WALL_SHAPES[case.shape]
    seam = build_workpiece(name, **params).seam
    rng = np.random.default_rng([27, 1, case.seed])
    direction = int(rng.choice([1, -1]))
    # the taught frame's x is â × n̂ = −(the seam's tangent): direction +1 runs down the seam
    step = -direction
    s = _offset_arc_mm(seam, TIP_RADIUS_M)
    n = len(s)
    if end == "contour_end":
        k0 = int(np.searchsorted(s, rng.uniform(40.0, 80.0)))
        k0 = k0 if step < 0 else n - 1 - k0
        return k0, (0 if step < 0 else n - 1), direction
    along = (lambda k: s[k]) if step > 0 else (lambda k: s[-1] - s[k])
    fits = np.array([s[-1] - along(k) for k in range(n)]) >= STRETCH_MM + 1.0  # room ahead
    if case.shape.startswith("sinusoidal"):
        t = seam.tangents
        slope = np.abs(t[:, 0])
        extreme = (slope < np.roll(slope, 1)) & (slope <= np.roll(slope, -1)) & (slope < 0.05)
        extreme[[0, -1]] = False
        starts = np.flatnonzero(extreme & fits)
        k0 = int(rng.choice(starts))
        k0 = int(np.clip(k0 + round(rng.uniform(-5.0, 5.0) / (SEAM_SPACING_M * 1e3)), 0, n - 1))
    else:
        k0 = int(rng.choice(np.flatnonzero(fits)))
    target = along(k0) + STRETCH_MM
    k1 = int(np.argmin(np.abs(np.array([along(k) for k in range(n)]) - target)))
    return k0, k1, direction


def open_wall_case_preset(case: OpenWallCase | tuple, end: str) -> tuple[dict[str, Any], int, int]:
    """The task proposed by a click on the open wall (`open_wall_click`), as TOML-shaped data,
    with the stretch's seam indices (first, last)."""
    case = OpenWallCase(*case)
    if end not in OPEN_WALL_ENDS:
        raise ValueError(f"unknown end {end!r}; valid: {', '.join(OPEN_WALL_ENDS)}")
    name, params = OPEN_WALL_SHAPES[case.shape]
    seam = build_workpiece(name, **params).seam
    k0, k1, direction = open_wall_click(case, end)
    P, N = seam.points_m, seam.normals
    if end == "point":
        stop = OpenEnd("point", point_wp_m=tuple(P[k1]), normal_wp=tuple(N[k1]))
    elif end == "distance":
        stop = OpenEnd("distance", distance_mm=STRETCH_MM)
    else:
        stop = OpenEnd("contour_end")
    proposal = propose_contour_task(
        name=f"open_{case.shape}_{case.seed}_{int(case.speed_mm_s)}_{end}", workpiece=name,
        workpiece_params=params, holder="table", tip_radius_m=TIP_RADIUS_M,
        T_wp_taught=taught_frame(P[k0], N[k0]), speed_mm_s=case.speed_mm_s, contour="open",
        direction=direction, end=stop,  # type: ignore[arg-type]
    )  # fmt: skip
    return proposal.preset.model_dump(mode="json", exclude_none=True), k0, k1


def open_wall_stretch_figures(session, k0: int, k1: int) -> dict[str, float]:
    """The figures of the stretch k0 … k1 (seam indices, either order) in the benchmark's row
    keys, by the metrics' own `stretch_figures` (which metrics.json's `tracking.stretch` uses
    for the stretch the task says)."""
    lo, hi = sorted((k0, k1))
    f = stretch_figures(session, np.arange(lo, hi + 1))
    return {
        "stretch_coverage": f["coverage"],
        "force_error_rms": f["force_error_rms_fraction"],
        "orientation_error_rms_deg": f["orientation_error_rms_deg"],
        "orientation_error_max_deg": f["orientation_error_max_deg"],
    }


def run_open_wall_case(case: OpenWallCase | tuple, end: str) -> dict[str, Any]:
    """Run one open-wall case headless on the realistic cell (the default): the figures the suite
    prints, the stretch's (`open_wall_stretch_figures`) and the run's."""
    case = OpenWallCase(*case)
    data, k0, k1 = open_wall_case_preset(case, end)
    metrics, session = run_preset(Preset.model_validate(data))
    tr = metrics.get("tracking", {})
    seam = session.run.workpiece.seam
    t = seam.tangents[k0]
    row: dict[str, Any] = {
        **case._asdict(),
        "end": end,
        "click_mm": (seam.points_m[k0] * 1e3).round(1).tolist(),
        "slope_at_click_deg": math.degrees(math.atan2(abs(t[0]), abs(t[1]))),
        "outcome": metrics["outcome"],
        "track_reason": metrics["moves"][1]["reason"] if len(metrics["moves"]) > 1 else "",
        "run_orientation_error_max_deg": tr.get("orientation_error_max_deg", math.nan),
        "speed_mean_mm_s": tr.get("speed_mean_m_s", math.nan) * 1000.0,
        "sim_time_s": metrics["sim_time_s"],
    }
    if tel_n := session.telemetry.n:
        row.update(open_wall_stretch_figures(session, k0, k1))
    else:
        row.update(stretch_coverage=0.0, force_error_rms=math.nan,
                   orientation_error_rms_deg=math.nan, orientation_error_max_deg=math.nan)  # fmt: skip
    row["ticks"] = tel_n
    return row


def meets_open_wall_figures(row: dict[str, Any]) -> bool:
    return (
        row["outcome"] == "completed"
        and row["stretch_coverage"] >= 0.99
        and row["force_error_rms"] <= 0.05
        and row["orientation_error_rms_deg"] <= 2.0
        and row["orientation_error_max_deg"] <= 6.0
    )


# --- parts on their side taught by a click (issue 27, item 2) -------------------------------

# the parts lying on their side (`scenes.families.ON_SIDE`, axis +y) and who holds them: a disc
# and a seeded ellipse on the table, the seeded profiled ring and ring with a hole in the part arm
ON_SIDE_SHAPES: dict[str, tuple[str, str]] = {
    "disc": ("disc_on_side", "table"),
    "ellipse": ("ellipse_on_side", "table"),
    "ring": ("ring_on_side", "part_arm"),
    "holed_ring": ("holed_ring_on_side", "part_arm"),  # a ring with a hole (issue 27 item 7)
}
# on the table the part is turned so that the clicked side faces the tool arm (at −x of it)
_TABLE_FACING_TOOL_ARM = np.array([-1.0, 0.0, 0.0])
# the seed the suite was built and checked on (the only one run before the table); the rest are
# reported apart
ON_SIDE_TUNED_SEEDS = (0,)


class OnSideCase(NamedTuple):
    shape: str  # a key of ON_SIDE_SHAPES
    seed: int  # draws the part (ellipse, ring) and the click point on its seam
    speed_mm_s: float


def on_side_case_preset(case: OnSideCase | tuple) -> tuple[dict[str, Any], dict[str, Any]]:
    """The task the workbench proposes for a click on a part lying on its side: the axis from
    the part (`scenes.axis.propose_axis`), the part placed upright in its holder
    (`upright_in_holder`), the closed contour round that axis. Returns the preset (TOML-shaped
    data) and what was proposed (click, axis, its source)."""
    from scenes.axis import propose_axis
    from task_library.proposal import upright_in_holder

    case = OnSideCase(*case)
    name, holder = ON_SIDE_SHAPES[case.shape]
    params = {} if case.shape == "disc" else {"seed": case.seed}
    wp = build_workpiece(name, **params)
    seam = wp.seam
    rng = np.random.default_rng([27, 2, case.seed])
    k = int(rng.integers(len(seam.points_m)))
    p, n = seam.points_m[k], seam.normals[k]
    axis, source = propose_axis(wp, p, n)
    C = taught_frame(p, n, axis)
    placement = upright_in_holder(
        axis, wp.mesh.vertices, normal_wp=C[:3, 2],
        facing_holder=_TABLE_FACING_TOOL_ARM if holder == "table" else None,
    )  # fmt: skip
    proposal = propose_contour_task(
        name=f"side_{case.shape}_{case.seed}_{int(case.speed_mm_s)}", workpiece=name,
        workpiece_params=params, holder=holder, tip_radius_m=TIP_RADIUS_M,  # type: ignore[arg-type]
        T_wp_taught=C, speed_mm_s=case.speed_mm_s, part_axis_wp=tuple(axis),
        workpiece_in_holder=placement,
    )  # fmt: skip
    info = {"click_mm": (p * 1e3).round(1).tolist(), "axis": axis.tolist(), "axis_source": source}
    return proposal.preset.model_dump(mode="json", exclude_none=True), info


def run_on_side_case(case: OnSideCase | tuple) -> dict[str, Any]:
    """Run one on-its-side case headless on the realistic cell (the default); the figures the
    suite prints (as `run_case`), plus the axis proposed and the taught frame's y in the world as
    the controller ran it, against the part's axis there."""
    case = OnSideCase(*case)
    data, info = on_side_case_preset(case)
    metrics, session = run_preset(Preset.model_validate(data))
    tr = metrics.get("tracking", {})
    row: dict[str, Any] = {
        **case._asdict(),
        **info,
        "holder": data["cell"]["holder"],
        "min_radius_mm": min_radius_m(session.run.workpiece.seam) * 1000.0,
        "outcome": metrics["outcome"],
        "reason": metrics["reason"],
        "coverage": tr.get("coverage", 0.0),
        "force_error_rms": tr.get("force_error_rms_n", math.nan) / 20.0,
        "orientation_error_rms_deg": tr.get("orientation_error_rms_deg", math.nan),
        "orientation_error_max_deg": tr.get("orientation_error_max_deg", math.nan),
        "speed_mean_mm_s": tr.get("speed_mean_m_s", math.nan) * 1000.0,
        "sim_time_s": metrics["sim_time_s"],
    }
    tel = session.telemetry
    if tel.n:  # the approach runs the taught frame C: its y is the part's axis in the world
        first = tel["move_index"].astype(int) == 0
        R_task = tel["task_R_world"][first][0].reshape(3, 3)
        R_wp = tel["T_world_workpiece_true"][first][0][:9].reshape(3, 3)
        y_dev = float(R_task[:, 1] @ (R_wp @ np.asarray(info["axis"])))
        row["taught_y_axis_deg"] = math.degrees(math.acos(min(1.0, abs(y_dev))))
    return row


def lying_case_preset(where: str, speed_mm_s: float) -> dict[str, Any]:
    """The way not taken for a part on its side on the table (docs/generality.md): the disc left
    lying, the stylus along −n̂ and the frame turning about the horizontal axis, one arm (the
    table holder's gains: K_tr 8 /s, 1.5 mm chord); clicked where its rim faces the tool arm
    (`facing`) or at its top (`top`)."""
    wp = build_workpiece("disc_on_side")
    seam = wp.seam
    k = (
        int(np.argmin(seam.normals[:, 0]))
        if where == "facing"
        else int(np.argmax(seam.normals[:, 2]))
    )
    axis = (0.0, 1.0, 0.0)
    C = taught_frame(seam.points_m[k], seam.normals[k], axis)
    # the part arm's start (stylus along −n̂), then the table's cell and one arm
    proposal = propose_contour_task(
        name=f"lying_disc_{where}_{int(speed_mm_s)}", workpiece="disc_on_side",
        holder="part_arm", tip_radius_m=TIP_RADIUS_M, T_wp_taught=C, speed_mm_s=speed_mm_s,
        part_axis_wp=axis, workpiece_in_holder=np.eye(4),
    )  # fmt: skip
    data = proposal.preset.model_dump(mode="json", exclude_none=True)
    data["cell"]["holder"] = "table"
    data["cell"].pop("workpiece_pose", None)
    data["start"].pop("part_arm_deg", None)
    data["redundancy"] = {"mode": "single"}
    track = data["moves"][1]
    track.pop("limits", None)
    track["tracking"].update(gain_per_s=8.0, chord_mm=1.5)
    return data


def run_lying_case(where: str, speed_mm_s: float) -> dict[str, Any]:
    metrics, _ = run_preset(Preset.model_validate(lying_case_preset(where, speed_mm_s)))
    tr = metrics.get("tracking", {})
    return {
        "where": where,
        "speed_mm_s": speed_mm_s,
        "outcome": metrics["outcome"],
        "reason": metrics["reason"],
        "coverage": tr.get("coverage", 0.0),
    }
