"""Base calibration routine: where does the part arm's base stand in the tool arm's base frame?

The part arm presents a calibration sphere at several poses. At each pose the tool arm touches
the sphere from a few directions with guarded force-controlled moves (the `TaskController`:
approach along the stylus until a force threshold, hold a small force, back off), run through
the one control loop of every run (`Session.step` in `loop.py`: tick, move sequencing, collision
stop, controlled stop); the joint-space moves between touches are the routine's own. Only what a
real cell measures is used: joint angles and the F/T reading give each touch's ball centre in
the tool-arm base frame (rigid kinematics + the compliance deflection (m g − F)/K_c); a sphere
fit gives the sphere's centre. The same centre in the part-arm base frame comes from the part
arm's forward kinematics, so the pairs of centres give the base transform (`base_calibration`).

Each pose's prediction uses what is known so far (the prior model, then the fitted transform),
so a first touch 20 mm off still hits and later touches are short.

The cell is the realistic one: arms, stem and holder collide, and an unplanned contact stops the
routine (`CalibrationError` naming both bodies). So the moves between touches are planned round
the artifact: out along the stylus to a safe clearance, round the sphere at it (by the central
touch's direction, away from the holder and the wrist's singular direction), then in along the
next touch's line; to and from the park pose through an approach point further out. The
touches' gravity compensation uses the payload identified and accepted for the cell and tool
(`duet identify`), else the tool's catalogue data — never the plant's.

Python API for a UI (events are immutable; the routine runs on the caller's thread):

    routine = CalibrationRoutine(spec)
    for event in routine.events():        # TouchEvent, PoseEvent, then ResultEvent
        show(event)                       # routine.cell.body_poses() for the arms, live
    result = routine.result               # CalibrationResult
    result.accept()  /  result.reject()   # accept: saved for this cell, used by later runs

A failure (unreachable pose, a touch without contact, degenerate points) raises
`CalibrationError` from `events()` with a message naming the pose and touch; nothing is saved.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from scenes.arms import TOOLS, CellLayout
from scenes.calibration_artifact import calibration_sphere
from scenes.cell_mjcf import CellOptions
from scenes.rotations import matrix_to_rpy
from server.cell.mujoco_cell import CellConfig, MujocoCell
from server.cell.robot_cell import RobotCell
from server.control.base_calibration import (
    CalibrationError,
    DegenerateCalibrationError,
    RigidFit,
    check_correspondences,
    fit_sphere_centre,
    kabsch,
    pose_error,
    spread_off_line_m,
)
from server.control.ik import solve_point_axis_ik
from server.control.kinematics import DualArmModel
from server.control.task_controller import CompiledMove, TaskController
from server.control.wrench import GRAVITY_WORLD
from server.session.calibration_fit import TouchFit, fit_points, fit_touches
from server.session.calibration_store import StoredCalibration, cell_key, save_calibration
from server.session.identification import catalogue_payload, stored_payload
from server.session.installation import controller_layout, true_layout
from server.session.loop import Session
from server.session.plant_config import (
    plant_compliance_n_m,
    plant_tool_extra_mass,
    pose_from_spec,
    servo_options,
)
from server.session.routine import CellRoutine
from server.session.setup import PreparedRun
from task_library.calibration import CalibrationSpec
from task_library.schema import (
    DirectionsSpec,
    GainsSpec,
    MoveSpec,
    RedundancySpec,
    StopSpec,
    TranslationDirection,
)

__all__ = [
    "CalibrationError",
    "CalibrationResult",
    "CalibrationRoutine",
    "PoseEvent",
    "ResultEvent",
    "TouchEvent",
    "TouchMissedError",
    "run_calibration",
]


class TouchMissedError(CalibrationError):
    """A guarded approach travelled its whole range without contact."""


# Joint-space moves between touches: quintic profiles within these limits.
_JOINT_TOL_RAD = 3e-4
_JOINT_ACCEL_RAD_S2 = 3.0
_APPROACH_ATTEMPTS = 3
_STEADY_FRACTION = 0.5  # a hold measuring less than this of its force had no real contact
_SETTLE_S = 0.06  # let the compliance and the servo come to rest before taring / measuring
_TARE_S = 0.04
# Moves between touches stay clear of the artifact: out along the stylus to this clearance between
# the ball and the sphere, round the sphere at it, then in along the next touch's direction; from
# and to the park pose through an approach point this much further out.
_SAFE_CLEARANCE_M = 0.015
_APPROACH_EXTRA_M = 0.03
_WAYPOINT_M = 0.002  # spacing of the straight and round waypoints
_WAYPOINT_RAD = math.radians(2.0)
_MAX_WAYPOINT_STEP_RAD = 0.3  # a larger joint step between waypoints is a change of posture
# |sin A5| below this is close to the wrist singularity (the controller damps below ~3°)
_MIN_SIN_A5 = math.sin(math.radians(5.0))
# The coarse search (`_search`): a probe's line stays this far on the sphere's side of the largest
# ζ the centre may have (the holder's face is 20 mm behind the centre, the ball 5 mm in radius:
# 5 mm to spare, less the turn of the probe's direction from the prior's rotation error)
_PROBE_SAFE_M = 0.006
_ARM_TRAVEL_SLACK_M = 0.003  # an approach's arm may travel this much past its distance stop
# the probes beside a hit may come this near (1 mm to spare in the worst case: the rows leave a
# hit's line at most 6 mm above the largest ζ; an edge hit needs a line below it)
_PROBE_SAFE_NEAR_M = 0.010
_PROBE_HIT_MARGIN_M = 0.002  # a line within ρ − this of the centre surely touches
_PROBE_ETA_HALF_M = 0.015  # probes of a row are twice this apart across
_PROBE_OVERRUN_M = 0.005  # probes run this far past the bound
_PROBE_BODY_CLEARANCE_M = 0.010  # ... unless the tool body would come nearer the sphere
_PROBE_STEP_M = 0.010  # the second and third hits beside the first (then half that)
_PROBE_NEIGHBOURS = ((1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 0), (-1, 1), (-1, -1))
_MIN_HIT_SPREAD_M = 0.002  # three hits' points this far off their line
# the stylus points forward and 20° down at the park pose: level, the wrist would be near A5 = 0
_PARK_DIRECTION = np.array([math.cos(math.radians(20.0)), 0.0, -math.sin(math.radians(20.0))])


@dataclass(frozen=True)
class TouchEvent:
    pose_index: int
    touch_index: int
    direction_tool_base: np.ndarray  # (3,) unit approach direction
    contact: bool
    ball_centre_tool_base_m: np.ndarray | None  # (3,) measured, None without contact
    contact_force_n: float  # mean magnitude over the measuring window
    sim_time_s: float
    search: bool = False  # a probe of the coarse search (locates the sphere; not in the fit)
    kind: Literal["touch"] = "touch"


@dataclass(frozen=True)
class TouchRecord:
    """What the joint fit keeps of a touch: the hold's mean joint angles and contact force."""

    pose_index: int
    q_rad: np.ndarray  # (holds, 12) measured (encoders), mean of each hold's window
    force_world_n: np.ndarray  # (holds, 3) the tool's force on the sphere, world frame
    search: bool
    tare_raw: np.ndarray  # (6,) the raw F/T reading in free air before the approach
    tare_R_world_sensor: np.ndarray  # (3, 3) the sensor's orientation then


@dataclass(frozen=True)
class PoseEvent:
    pose_index: int
    centre_tool_base_m: np.ndarray  # (3,) fitted sphere centre (measured)
    centre_part_base_m: np.ndarray  # (3,) from the part arm's kinematics
    sphere_fit_rms_mm: float
    touches: int
    kind: Literal["pose"] = "pose"


@dataclass(frozen=True)
class CalibrationPoint:
    pose_index: int
    centre_tool_base_m: np.ndarray
    centre_part_base_m: np.ndarray
    sphere_fit_rms_mm: float
    residual_mm: float


@dataclass
class CalibrationResult:
    """A solved calibration, pending the operator's decision."""

    cell_key: str
    fit: RigidFit
    points: list[CalibrationPoint]
    max_residual_rms_mm: float
    T_true: np.ndarray | None = None  # simulation only: the true base pose, for the report
    T_seen: np.ndarray | None = None  # simulation only: the truth through the A1 zeros
    touch_fit: TouchFit | None = None  # compliance, payload, the error sources and the bound
    tolerance: tuple[float, float] = (1.0, 0.1)  # a two-arm task's [mm], [deg]
    status: Literal["pending", "accepted", "rejected"] = "pending"
    stored: StoredCalibration | None = field(default=None, repr=False)
    _task_effect: list[dict[str, Any]] | None = field(default=None, repr=False)

    @property
    def T_toolbase_partbase(self) -> np.ndarray:
        return self.fit.T

    @property
    def residual_rms_mm(self) -> float:
        return self.fit.residual_rms_m * 1000.0

    @property
    def acceptable(self) -> bool:
        return self.residual_rms_mm <= self.max_residual_rms_mm

    @property
    def bound_95(self) -> tuple[float, float]:
        """(translation [mm], rotation [deg]): the base pose's error lies within these with 95 %
        probability (the fit's scatter and the sources it does not estimate)."""
        if self.touch_fit is None:
            u = self.fit.uncertainty
            return (
                2.8 * float(np.linalg.norm(u.translation_std_m)) * 1000.0,
                math.degrees(2.8 * float(np.linalg.norm(u.rotation_std_rad))),
            )
        return self.touch_fit.bound_translation_mm, self.touch_fit.bound_rotation_deg

    def task_effect(self) -> list[dict[str, Any]]:
        """The bound carried into each shipped two-arm preset's task frame and force
        (`calibration_effect`), computed once."""
        if self._task_effect is None:
            from server.session.calibration_effect import task_effects

            bt, br = self.bound_95
            at = self.touch_fit.translation_bound_at if self.touch_fit is not None else None
            self._task_effect = [e.as_dict() for e in task_effects(bt, br, at)]
        return self._task_effect

    @property
    def beyond_tolerance(self) -> str | None:
        """Why the bound exceeds a two-arm task's tolerance, None when it does not."""
        bt, br = self.bound_95
        tt, tr = self.tolerance
        where = "the part arm's base"
        effects = self.task_effect() if self.touch_fit is not None else []
        if effects:  # where the tasks are: the fit's covariance at each two-arm task's frame
            worst = max(effects, key=lambda e: e["frame_translation_mm"])
            bt, where = worst["frame_translation_mm"], f"the task frame of {worst['preset']}"
        if bt <= tt and br <= tr:
            return None
        return (
            f"the 95 % bound at {where}, {bt:.2f} mm / {br:.3f}°, exceeds the two-arm tolerance "
            f"{tt:g} mm / {tr:g}° (uncertainty.tolerance_mm / tolerance_deg): a two-arm task "
            "may miss it"
        )

    @property
    def error_vs_truth(self) -> tuple[float, float] | None:
        """(translation [mm], rotation [deg]) against the simulated truth, None on a real cell."""
        if self.T_true is None:
            return None
        dt, dr = pose_error(self.fit.T, self.T_true)
        return dt * 1000.0, math.degrees(dr)

    def accept(self) -> StoredCalibration:
        """Save as this cell's calibration: every later run's controller uses it."""
        if self.status != "pending":
            raise CalibrationError(f"this calibration was already {self.status}")
        if not self.acceptable:
            raise CalibrationError(
                f"residual RMS {self.residual_rms_mm:.3f} mm exceeds "
                f"{self.max_residual_rms_mm} mm: not accepted, the previous calibration is kept"
            )
        self.stored = save_calibration(self.cell_key, self.fit.T, self.summary())
        self.status = "accepted"
        return self.stored

    def reject(self) -> None:
        if self.status != "pending":
            raise CalibrationError(f"this calibration was already {self.status}")
        self.status = "rejected"

    def summary(self) -> dict[str, Any]:
        u = self.fit.uncertainty
        out: dict[str, Any] = {
            "cell": self.cell_key,
            "T_toolbase_partbase": self.fit.T.tolist(),
            "xyz_mm": (self.fit.p * 1000.0).tolist(),
            "rpy_deg": np.rad2deg(matrix_to_rpy(self.fit.R)).tolist(),
            "residual_rms_mm": self.residual_rms_mm,
            "residual_max_mm": float(self.fit.residuals_m.max() * 1000.0),
            "uncertainty": {
                "point_noise_mm": u.point_noise_m * 1000.0,
                "translation_std_mm": (u.translation_std_m * 1000.0).tolist(),
                "rotation_std_deg": np.rad2deg(u.rotation_std_rad).tolist(),
                "jackknife_translation_std_mm": _nan_to_none(u.jackknife_translation_std_m * 1e3),
                "jackknife_rotation_std_deg": _nan_to_none(
                    np.rad2deg(u.jackknife_rotation_std_rad)
                ),
            },
            "points": [
                {
                    "pose_index": p.pose_index,
                    "centre_tool_base_mm": (p.centre_tool_base_m * 1000.0).tolist(),
                    "centre_part_base_mm": (p.centre_part_base_m * 1000.0).tolist(),
                    "sphere_fit_rms_mm": p.sphere_fit_rms_mm,
                    "residual_mm": p.residual_mm,
                }
                for p in self.points
            ],
            "acceptable": self.acceptable,
            "status": self.status,
        }
        bt, br = self.bound_95
        out["bound_95"] = {"translation_mm": bt, "rotation_deg": br}
        out["tolerance"] = {"translation_mm": self.tolerance[0], "rotation_deg": self.tolerance[1]}
        out["beyond_tolerance"] = self.beyond_tolerance
        if self.touch_fit is not None:
            out.update({k: v for k, v in self.touch_fit.summary().items() if k != "bound_95"})
            out["task_effect"] = self.task_effect()
        if self.T_seen is not None:
            dt, dr = pose_error(self.fit.T, self.T_seen)
            out["error_vs_truth_seen"] = {"translation_mm": dt * 1000.0,
                                          "rotation_deg": math.degrees(dr)}  # fmt: skip
        err = self.error_vs_truth
        if err is not None:
            out["translation_error_mm"], out["rotation_error_deg"] = err
            out["true_xyz_mm"] = (self.T_true[:3, 3] * 1000.0).tolist()
            out["true_rpy_deg"] = np.rad2deg(matrix_to_rpy(self.T_true[:3, :3])).tolist()
        return out


def _nan_to_none(v: np.ndarray) -> list[float | None]:
    return [None if not math.isfinite(x) else float(x) for x in v]


@dataclass(frozen=True)
class ResultEvent:
    result: CalibrationResult
    kind: Literal["result"] = "result"


Event = TouchEvent | PoseEvent | ResultEvent


def _quintic(tau: float) -> float:
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)


def touch_directions(d0: np.ndarray, n: int, cone_rad: float) -> list[np.ndarray]:
    """The central direction d0 and n − 1 more at `cone_rad` around it, the first from above
    (the tool arm reaches down onto a sphere more easily than up under it)."""
    up = np.array([0.0, 0.0, 1.0])
    side = np.cross(d0, up)
    side /= np.linalg.norm(side)
    down = np.cross(d0, side)  # ⟂ d0, pointing down for a horizontal d0
    m = n - 1
    # evenly round the cone; two would be opposite, in one plane with d0: then from above-left
    # and above-right instead
    azimuths = (
        [math.pi / 2 + 2 * math.pi * k / m for k in range(m)]
        if m != 2
        else [math.radians(30.0), math.radians(150.0)]
    )
    out = [d0]
    for az in azimuths:
        lateral = math.cos(az) * side + math.sin(az) * down
        out.append(math.cos(cone_rad) * d0 + math.sin(cone_rad) * lateral)
    return out


def _rot_z(angle: float) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(angle), math.sin(angle)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _spread_m(hits) -> float:
    """The smallest height of the triangle of the first three hits' points (0: on a line)."""
    pts = np.array([h[2] for h in hits])
    best = 0.0
    for a, b, c in ((0, 1, 2),) if len(pts) == 3 else _triples(len(pts)):
        ab, ac, bc = pts[b] - pts[a], pts[c] - pts[a], pts[c] - pts[b]
        area2 = float(np.linalg.norm(np.cross(ab, ac)))
        longest = max(float(np.linalg.norm(v)) for v in (ab, ac, bc))
        best = max(best, area2 / max(longest, 1e-12))
    return best


def _triples(n: int):
    return [(a, b, c) for a in range(n) for b in range(a + 1, n) for c in range(b + 1, n)]


def _sphere_candidates(x: np.ndarray, rho: float) -> list[np.ndarray]:
    """Centres of spheres of radius `rho` through the points (least squares from both mirror
    solutions of the best-spread three): one or two."""
    best = max(_triples(len(x)), key=lambda t: _spread_m([(0, 0, x[i]) for i in t]))
    a, b, c = x[list(best)]
    ab, ac = b - a, c - a
    n = np.cross(ab, ac)
    nn = float(n @ n)
    m = a + (np.cross(n, ab) * float(ac @ ac) + np.cross(ac, n) * float(ab @ ab)) / (2.0 * nn)
    h = math.sqrt(max(rho**2 - float((m - a) @ (m - a)), 0.0))
    n = n / math.sqrt(nn)
    out = []
    for c0 in (m + h * n, m - h * n):
        c = c0.copy()
        for _ in range(20):  # Gauss-Newton on all the points
            d = x - c
            dist = np.linalg.norm(d, axis=1)
            J = -d / dist[:, None]
            step = np.linalg.lstsq(J, -(dist - rho), rcond=None)[0]
            c += step
            if np.linalg.norm(step) < 1e-10:
                break
        if not any(np.linalg.norm(c - o) < 1e-4 for o in out):
            out.append(c)
    return out


def calibration_cell(spec: CalibrationSpec) -> MujocoCell:
    """The simulated cell of a calibration: the preset's realistic arms, sensor and servo, the
    sphere (within its radius tolerance) in the part arm's gripper, the bases where they truly
    stand (`cell.part_arm_base_offset`)."""
    c = spec.cell
    radius_m = spec.sphere_radius_mm / 1000.0
    tol = 0.0 if c.ideal else spec.sphere_radius_tolerance_mm / 1000.0
    true_radius_m = radius_m + tol * np.random.default_rng([c.seed, 25]).uniform(-1.0, 1.0)
    opts = CellOptions(
        tool=c.tool,
        layout=true_layout(c),
        holder="part_arm",
        workpiece_in_holder=pose_from_spec(c.workpiece_pose),
        compliance_n_m=plant_compliance_n_m(c),  # the real spring; the routine's _k_c is the model
        friction=c.friction,
        **plant_tool_extra_mass(c),  # the same tool as the runs': heavier than its catalogue
    )
    servo = servo_options(c)  # the realistic sensor, servo and encoder errors
    return MujocoCell(CellConfig(calibration_sphere(true_radius_m), opts, servo))


class CalibrationRoutine(CellRoutine):
    """One calibration run on the simulated cell, or on a cell of the caller's (see the module
    docstring)."""

    collision_error = CalibrationError

    def __init__(
        self,
        spec: CalibrationSpec,
        *,
        on_tick: Callable[[], None] | None = None,
        cell: RobotCell | None = None,
    ) -> None:
        """`cell`: the cell to touch the sphere with (a robot's driver: any `RobotCell`, the
        sphere in the part arm's gripper); by default the simulated one (`calibration_cell`)."""
        self.spec = spec
        c = spec.cell
        self.tool = TOOLS[c.tool]
        self.radius_m = spec.sphere_radius_mm / 1000.0  # nominal: what the fit assumes
        self.artifact = calibration_sphere(self.radius_m)  # the controller's model of it
        in_holder = pose_from_spec(c.workpiece_pose)
        self._true_layout = true_layout(c)
        simulated = cell is None
        super().__init__(calibration_cell(spec) if simulated else cell, on_tick)
        self._simulated = simulated
        # the payload the controller compensates and the deflection model uses: the accepted
        # identification of this cell and tool, else the tool's catalogue data (never the plant's)
        self.payload, self.payload_source = stored_payload(c) or (
            catalogue_payload(c),
            "tool catalogue (no identification)",
        )
        # what the controller knows: the nominal base, or the calibration accepted before
        self.prior_layout, self.prior_note = controller_layout(c)
        self.kin = DualArmModel(
            layout=self.prior_layout, tool=self.tool, holder="part_arm",
            workpiece_in_holder=in_holder,
        )  # fmt: skip
        self.cell_key = cell_key(c)
        self.result: CalibrationResult | None = None
        self.points: list[CalibrationPoint] = []
        self.touch_records: list[TouchRecord] = []
        self._A = self.kin.arms["tool_arm"].cols
        self._B = self.kin.arms["part_arm"].cols
        T_w_tb = self.prior_layout.tool_arm_base.matrix()
        self._T_tb_w = np.linalg.inv(T_w_tb)
        self._T_w_tb = T_w_tb
        self._k_c = c.compliance_n_mm * 1000.0
        self._miss = ""
        self._last_centre_tb: np.ndarray | None = None  # the sphere touched last

    # --- frames ----------------------------------------------------------------------------
    def _part_base_T(self, layout: CellLayout) -> np.ndarray:
        return self._T_tb_w @ layout.part_arm_base.matrix()

    def _sphere_in_part_base(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(centre, holder z axis) in the part-arm base frame, from the part arm's joints only."""
        T_w_sphere = self.kin.forward(q, "workpiece")
        T_pb_w = np.linalg.inv(self.prior_layout.part_arm_base.matrix())
        T = T_pb_w @ T_w_sphere
        return T[:3, 3].copy(), T[:3, 2].copy()

    # --- low-level motion (this routine is the single writer of its cell: `CellRoutine`) ---
    def _controller(self) -> TaskController:
        """A controller for one touch (its own tare), compensating `self.payload`."""
        return TaskController(
            self.kin, self.tool, RedundancySpec(mode="single"), self.dt, payload=self.payload
        )

    def _joint_move(self, q_goal: np.ndarray, what: str, rate_fraction: float = 0.5) -> None:
        """Synchronous quintic from rest to rest, each joint within `rate_fraction` of its speed
        limit: the servo integrates the commanded velocities, so the reference lands on the goal
        without a feedback tail."""
        self._joint_path([q_goal], what, rate_fraction)

    def _joint_path(
        self, waypoints: list[np.ndarray], what: str, rate_fraction: float = 0.5
    ) -> None:
        """From rest to rest through `waypoints` (joint space, straight between them) on one
        quintic time scaling of the path: with waypoints a few mm apart on a Cartesian path the
        tool follows that path, not the joints' shortest way."""
        self.doing = what
        pts = np.array([self.cell.read().q_rad, *waypoints])
        seg = np.abs(np.diff(pts, axis=0))  # (n, 12)
        travel = seg.sum(axis=0)  # each joint's path length
        if float(travel.max()) < _JOINT_TOL_RAD:
            return
        vmax = rate_fraction * self.kin.velocity_limit
        amax = _JOINT_ACCEL_RAD_S2 * self.kin.velocity_limit / self.kin.velocity_limit.min()
        T = max(
            float(np.max(1.875 * travel / vmax)),  # peak velocity of a quintic: 1.875 Δ/T
            float(np.max(np.sqrt(5.7735 * travel / amax))),  # peak accel: 5.77 Δ/T²
            4 * self.dt,
        )
        # path parameter: each segment's length in the slowest joint's time at full rate
        length = np.concatenate([[0.0], np.cumsum((seg / vmax).max(axis=1))])
        length /= length[-1]
        n = math.ceil(T / self.dt)

        def at(u: float) -> np.ndarray:
            k = min(int(np.searchsorted(length, u, side="right")) - 1, len(pts) - 2)
            w = (u - length[k]) / max(length[k + 1] - length[k], 1e-15)
            return pts[k] + w * (pts[k + 1] - pts[k])

        prev = pts[0]
        for i in range(n):
            # the mean rate over the period [t_i, t_i+1] integrates exactly to the path
            nxt = pts[-1] if i == n - 1 else at(_quintic((i + 1) / n))
            self._step((nxt - prev) / self.dt)
            prev = nxt
        self._hold(4 * self.dt)
        err = float(np.abs(self.cell.read().q_rad - pts[-1]).max())
        if err > 20 * _JOINT_TOL_RAD:
            raise CalibrationError(f"{what}: the joint move ended {err:.4f} rad off its goal")

    # --- moves clear of the artifact -----------------------------------------------------------
    def _stylus_tb(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ball centre, stylus direction) in the tool-base frame, rigid model."""
        T = self._T_tb_w @ self.kin.forward(q, "tool_arm/tool_point")
        return T[:3, 3].copy(), T[:3, 2].copy()

    def _waypoints(
        self, points: list[np.ndarray], dirs: list[np.ndarray], q_seed: np.ndarray, what: str
    ) -> list[np.ndarray]:
        """Tool-arm joints along a Cartesian path (tool-base frame), each IK seeded with the
        last so that the posture is kept; the part arm stays where it is."""
        qs, q = [], q_seed.copy()
        for p_tb, d_tb in zip(points, dirs, strict=True):
            p_w = (self._T_w_tb @ np.append(p_tb, 1.0))[:3]
            res = solve_point_axis_ik(
                self.kin, "tool_arm/tool_point", p_w, self._T_w_tb[:3, :3] @ d_tb, q,
                margin_fraction=0.03,
            )  # fmt: skip
            step = float(np.abs(res.q - q)[self._A].max())
            near_singular = abs(math.sin(res.q[self._A][4])) < _MIN_SIN_A5
            if not res.converged or step > _MAX_WAYPOINT_STEP_RAD or near_singular:
                raise CalibrationError(
                    f"{what}: the tool arm cannot follow the path round the sphere (waypoint "
                    f"{len(qs) + 1}/{len(points)}: converged {res.converged}, joint step "
                    f"{step:.3f} rad, A5 {math.degrees(res.q[self._A][4]):.1f}°)"
                )
            q = res.q.copy()
            q[self._B] = q_seed[self._B]
            qs.append(q)
        return qs

    @staticmethod
    def _line(a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / _WAYPOINT_M))
        return [a + (b - a) * (k / n) for k in range(1, n + 1)]

    @staticmethod
    def _slerp(a: np.ndarray, b: np.ndarray, n: int) -> list[np.ndarray]:
        angle = math.acos(max(-1.0, min(1.0, float(a @ b))))
        if angle < 1e-9:
            return [b.copy() for _ in range(n)]
        return [
            (math.sin((1 - t) * angle) * a + math.sin(t * angle) * b) / math.sin(angle)
            for t in (k / n for k in range(1, n + 1))
        ]

    def _retreat_path(
        self, centre_tb: np.ndarray, radius_m: float, q: np.ndarray
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Back along the stylus until the ball is `radius_m` from the sphere's centre."""
        p, d = self._stylus_tb(q)
        along = float((centre_tb - p) @ d)  # the centre's distance ahead along the stylus
        lateral = float(np.linalg.norm(centre_tb - p - along * d))
        back = math.sqrt(max(radius_m**2 - lateral**2, 0.0)) - along
        if back <= 0.0:
            return [], []
        pts = self._line(p, p - back * d)
        return pts, [d] * len(pts)

    def _transfer(
        self, centre_tb: np.ndarray, d: np.ndarray, start_tb: np.ndarray, via: np.ndarray, what: str
    ) -> None:
        """To the start of the touch along `d`, clear of the sphere: from near it out along the
        stylus, round it at a safe radius by the central direction `via`, in along `d`; from further away (the park pose)
        by a joint move to an approach point on the touch's line, then in along it."""
        q_now = self.cell.read().q_rad
        r_start = float(np.linalg.norm(centre_tb - start_tb))
        r_safe = max(r_start, self.radius_m + self.tool.tip_radius_m + _SAFE_CLEARANCE_M)
        p, _ = self._stylus_tb(q_now)
        if float(np.linalg.norm(p - centre_tb)) > r_safe + _APPROACH_EXTRA_M:
            far = centre_tb - d * (r_safe + _APPROACH_EXTRA_M)
            q_far = self._tool_ik(far, d, q_now, f"{what}: approach")
            q_far[self._B] = q_now[self._B]
            self._joint_move(q_far, f"{what}: approach")
            pts = self._line(far, start_tb)
            self._joint_path(self._waypoints(pts, [d] * len(pts), q_far, what), f"{what}: approach")
            return
        pts, dirs = self._retreat_path(centre_tb, r_safe, q_now)
        p_out, d_out = (pts[-1], dirs[-1]) if pts else self._stylus_tb(q_now)
        u = (centre_tb - p_out) / np.linalg.norm(centre_tb - p_out)
        for target in (via, d):  # by the central direction: a direct arc between two oblique
            # touches can pass the wrist's singular direction (A5 = 0, seen: 1.3°)
            angle = math.acos(max(-1.0, min(1.0, float(u @ target))))
            n = max(1, math.ceil(angle / _WAYPOINT_RAD))
            for uu, dd in zip(
                self._slerp(u, target, n), self._slerp(d_out, target, n), strict=True
            ):
                pts.append(centre_tb - r_safe * uu)
                dirs.append(dd / np.linalg.norm(dd))
            u, d_out = target, target
        line = self._line(pts[-1], start_tb)
        pts += line
        dirs += [d] * len(line)
        self._joint_path(self._waypoints(pts, dirs, q_now, what), f"{what}: round the sphere")

    def _controller_moves(
        self,
        ctl: TaskController,
        moves: list[MoveSpec],
        watch: Callable[[Session], str | None] | None = None,
    ) -> Session:
        """Force-controlled moves through the control loop (`Session.step`, as every run): the
        controller's tick, move sequencing, the cell's step and collision stop, and the
        controlled stop at the end (rest for `STOP_SETTLE_S`). `watch(session)` after each
        period may end the moves (`abort`, its reason). Returns the finished session; any end
        but `completed` or a watched abort raises."""
        run = PreparedRun(
            preset=None,  # type: ignore[arg-type]  # the loop reads the cell, controller, moves
            workpiece=self.artifact, cell=self.cell, kin=self.kin, controller=ctl,
            moves=[CompiledMove.from_spec(m) for m in moves], q_start=self.cell.read().q_rad,
            reachable=True,
        )  # fmt: skip
        session = Session(run)
        session.begin_here()
        watched = False
        while not session.state.done:
            session.step()
            if watch is not None and not watched and session.state.outcome is None:
                reason = watch(session)
                if reason is not None:
                    session.abort(reason)
                    watched = True
            if self.on_tick is not None:
                self.on_tick()
        outcome = session.state.outcome
        if outcome != "completed" and not (watched and outcome == "aborted"):
            move = session.state.moves[-1].name if session.state.moves else moves[0].name
            raise CalibrationError(
                f"{self.doing}: {move} stopped with {outcome} ({session.state.reason})"
            )
        return session

    # --- one touch -------------------------------------------------------------------------
    def _tool_ik(self, point_tb: np.ndarray, d_tb: np.ndarray, q_seed: np.ndarray, what: str):
        """Tool-arm joints with the stylus centre at `point`, pointing along `d` (tool-base
        frame). The stylus is round: its turn about its own axis is left free (least motion)."""
        p_w = (self._T_w_tb @ np.append(point_tb, 1.0))[:3]
        d_w = self._T_w_tb[:3, :3] @ d_tb
        seeds = [q_seed]
        for a2, a3, a5 in ((-40.0, 30.0, 30.0), (-20.0, 50.0, -30.0), (-30.0, 40.0, 30.0)):
            s = q_seed.copy()
            s[self._A] = np.deg2rad([0.0, a2, a3, 0.0, a5, 0.0])
            s[self._A.start] = math.atan2(p_w[1], p_w[0])
            seeds.append(s)
        for s in seeds:
            res = solve_point_axis_ik(
                self.kin, "tool_arm/tool_point", p_w, d_w, s, margin_fraction=0.03
            )
            if res.converged and abs(math.sin(res.q[self._A][4])) >= _MIN_SIN_A5:
                return res.q
        raise CalibrationError(f"{what}: the tool arm cannot reach the start of the touch")

    def _mean_wrench(self, seconds: float) -> tuple[np.ndarray, np.ndarray]:
        rs = self._hold(seconds)
        return np.mean([r.wrench_sensor for r in rs], axis=0), rs[-1].q_rad

    def _touch(
        self, pose_index: int, touch_index: int, centre_pred_tb: np.ndarray, d: np.ndarray,
        standoff_m: float, d0: np.ndarray,
    ) -> TouchEvent:  # fmt: skip
        t = self.spec.touches
        what = f"pose {pose_index + 1}, touch {touch_index + 1}"
        self.doing = what
        r_contact = self.radius_m + self.tool.tip_radius_m
        start_tb = centre_pred_tb - d * (r_contact + standoff_m)
        self._transfer(centre_pred_tb, d, start_tb, d0, what)
        travel_mm = (standoff_m * 1000.0) + t.max_travel_mm
        miss = (
            f"{what}: no contact within {travel_mm:.0f} mm of travel: the sphere is not "
            "where the model predicts (check the artifact, the pose, or the nominal base "
            "pose)"
        )
        return self._guarded_touch(pose_index, touch_index, d, travel_mm, what, miss)

    def _guarded_touch(
        self, pose_index: int, touch_index: int, d: np.ndarray, travel_mm: float, what: str,
        miss: str, *, search: bool = False,
    ) -> TouchEvent:  # fmt: skip
        """From where the stylus stands (pointing along `d`): tare in free air, approach along
        the stylus until contact or `travel_mm`, hold the contact force, measure, back off."""
        t = self.spec.touches
        self._hold(_SETTLE_S)
        ctl = self._controller()
        raw, q = self._mean_wrench(_TARE_S)  # free air: averaged, so the bias carries no noise
        ctl.tare(raw, q)
        gains = GainsSpec(compliance_n_mm=self.spec.cell.compliance_n_mm, force_gain_per_s=10.0)
        # a probe only finds the sphere (its point is not fitted): faster
        speed = self.spec.search.probe_speed_mm_s if search else t.approach_speed_mm_s
        approach = MoveSpec(
            name="approach",
            directions=DirectionsSpec(z=TranslationDirection(velocity_mm_s=speed)),
            stop=StopSpec(force_above_n=t.contact_force_n, distance_mm=travel_mm),
            gains=gains,
            max_duration_s=3.0 * travel_mm / speed + 1.0,
        )
        hold = MoveSpec(
            name="hold",
            directions=DirectionsSpec(z=TranslationDirection(force_n=t.hold_force_n)),
            stop=StopSpec(time_s=t.hold_s),
            gains=gains,
            max_duration_s=t.hold_s + 1.0,
        )
        holds = [hold]
        if t.second_hold_force_n is not None and not search:
            holds.append(
                hold.model_copy(
                    update={
                        "name": "hold_2",
                        "directions": DirectionsSpec(
                            z=TranslationDirection(force_n=t.second_hold_force_n)
                        ),
                    }
                )
            )
        back = MoveSpec(
            name="back_off",
            directions=DirectionsSpec(z=TranslationDirection(velocity_mm_s=-t.approach_speed_mm_s)),
            stop=StopSpec(distance_mm=t.back_off_mm),
            gains=gains,
            max_duration_s=5.0,
        )
        n = max(1, round(t.measure_s / self.dt))
        n_holds = len(holds)
        # the approach's own distance stop counts the measured tool point, which a contact that
        # only grazes the sphere holds back while the arm runs on: the arm's own travel (rigid
        # kinematics of the measured joints) ends it too, as a miss
        p0, _ = self._stylus_tb(self.cell.read().q_rad)
        max_travel_m = travel_mm / 1000.0 + _ARM_TRAVEL_SLACK_M
        force = 0.0
        for _attempt in range(_APPROACH_ATTEMPTS):
            # each hold's (q, raw wrench) per period; the approach's last period in the first
            samples: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in holds]
            checked: list[bool] = []  # the first hold's contact was checked

            def watch(session: Session, samples=samples, checked=checked) -> str | None:
                ended = len(session.state.moves)  # 1..n_holds: in a hold, then backing off
                if ended == 0:
                    p_arm, _ = self._stylus_tb(self.cell.read().q_rad)
                    if float((p_arm - p0) @ d) > max_travel_m:
                        return "no contact"
                    return None
                if ended == 1 and not samples[0]:  # the approach has just ended: on contact?
                    end = ctl.last_report
                    if not end.contact or end.force_n < t.contact_force_n:
                        return "no contact"
                if ended == 2 and not checked:  # the first hold has just ended: in contact?
                    checked.append(True)
                    held = self._mean_contact(ctl, samples[0][-n:])[1]
                    if held < _STEADY_FRACTION * t.hold_force_n:
                        return "no steady contact"
                if 1 <= ended <= n_holds:
                    r = self.cell.read()
                    samples[ended - 1].append((r.q_rad, r.wrench_sensor))
                return None

            session = self._controller_moves(ctl, [approach, *holds, back], watch)
            if session.state.reason == "no contact":
                self._miss = miss
                return TouchEvent(
                    pose_index, touch_index, d, False, None, 0.0, self.cell.read().time_s,
                    search=search,
                )  # fmt: skip
            # the first sample is the approach's last period: the hold's are the rest
            windows = [samples[0][1:][-n:], *(w[-n:] for w in samples[1:])]
            centre, force = self._mean_contact(ctl, windows[0])
            if session.state.outcome == "completed":
                self._record_touch(ctl, windows, pose_index, search, raw, q)
                return TouchEvent(
                    pose_index, touch_index, d, True, centre, force, self.cell.read().time_s,
                    search=search,
                )  # fmt: skip
            # the approach stopped on a spike of sensor noise in free air (seen at 0.5 N RMS:
            # 3.1 N against a 3 N threshold): not a contact to measure; approach on from here
        raise CalibrationError(
            f"{what}: no steady contact force after {_APPROACH_ATTEMPTS} approaches "
            f"(the hold measured {force:.2f} N of {t.hold_force_n} N)"
        )

    def _record_touch(
        self, ctl: TaskController, windows: list[list[tuple[np.ndarray, np.ndarray]]],
        pose: int, search: bool, tare_raw: np.ndarray, tare_q: np.ndarray,
    ) -> None:  # fmt: skip
        """Keep what the fit needs of a touch: each hold's mean joint angles and mean contact
        force (world frame), and the free-air reading it was tared with, from what a real cell
        measures."""
        qs, fs = [], []
        for window in windows:
            qw, fw = [], []
            for q_s, w_s in window:
                self.kin.update(q_s)
                R_w_s = self.kin.rotation("tool_arm/ft_site")
                fw.append(R_w_s @ ctl.estimator.contact_wrench(w_s, R_w_s)[:3])
                qw.append(q_s)
            qs.append(np.mean(qw, axis=0))
            fs.append(np.mean(fw, axis=0))
        self.kin.update(tare_q)
        R_tare = self.kin.rotation("tool_arm/ft_site").copy()
        self.touch_records.append(
            TouchRecord(pose, np.array(qs), np.array(fs), search, np.asarray(tare_raw), R_tare)
        )

    def _mean_contact(
        self, ctl: TaskController, samples: list[tuple[np.ndarray, np.ndarray]]
    ) -> tuple[np.ndarray, float]:
        """(ball centre in the tool-base frame, |contact force|) averaged over the samples
        (joint angles, raw F/T reading), from what a real cell measures."""
        m_g = self.payload[0] * GRAVITY_WORLD
        centres, forces = [], []
        for q_s, w_s in samples:
            self.kin.update(q_s)
            R_w_s = self.kin.rotation("tool_arm/ft_site")
            f_contact_w = R_w_s @ ctl.estimator.contact_wrench(w_s, R_w_s)[:3]
            # the compliance gives way to gravity and to the contact: d = (m g − F_contact)/K_c
            p = self.kin.position("tool_arm/tool_point") + (m_g - f_contact_w) / self._k_c
            centres.append((self._T_tb_w @ np.append(p, 1.0))[:3])
            forces.append(float(np.linalg.norm(f_contact_w)))
        return np.mean(centres, axis=0), float(np.mean(forces))

    def _central_direction(self, z_holder_tb: np.ndarray) -> np.ndarray:
        """Towards the sphere's face (−z of the holder, levelled), pitched down: a level stylus
        would put the tool arm's wrist at A5 ≈ 0, where small turns of the stylus need large
        turns of A4."""
        h = -z_holder_tb.copy()
        h[2] = 0.0
        h /= np.linalg.norm(h)
        pitch = math.radians(self.spec.touches.approach_pitch_deg)
        return math.cos(pitch) * h - math.sin(pitch) * np.array([0.0, 0.0, 1.0])

    def _park_point(self) -> np.ndarray:
        return np.array(self.spec.park_tool_point_mm) / 1000.0

    def _park(self, what: str) -> None:
        """Tool arm to the park pose, clear of wherever the part arm takes the sphere: first
        out along the stylus, away from the sphere it touched last."""
        q_now = self.cell.read().q_rad
        if self._last_centre_tb is not None:
            r_out = self.radius_m + self.tool.tip_radius_m + _SAFE_CLEARANCE_M + _APPROACH_EXTRA_M
            pts, dirs = self._retreat_path(self._last_centre_tb, r_out, q_now)
            if pts:
                self._joint_path(self._waypoints(pts, dirs, q_now, what), f"{what}: retreat")
                q_now = self.cell.read().q_rad
        q_park = self._tool_ik(self._park_point(), _PARK_DIRECTION, q_now, f"{what}: the park pose")
        q_park[self._B] = q_now[self._B]
        self._joint_move(q_park, f"{what}: parking the tool arm")

    # --- the routine -----------------------------------------------------------------------
    def _estimate(self, a: list[np.ndarray], b: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Best transform so far: the prior's, shifted onto the first point, then Kabsch."""
        T = self._part_base_T(self.prior_layout)
        R, p = T[:3, :3], T[:3, 3]
        if len(a) >= 3 and spread_off_line_m(np.array(b)) > 0.02:
            return kabsch(np.array(a), np.array(b))
        if a:
            p = np.mean([ai - R @ bi for ai, bi in zip(a, b, strict=True)], axis=0)
        return R, p

    # --- the coarse search: where is the sphere, before the planned touches? ------------------
    def _prediction_bound_m(self, b_k: np.ndarray, b_known: list[np.ndarray]) -> float:
        """How far the sphere may be from its prediction (`_estimate`): the prior's bound
        (`search.prior_mm`, `search.prior_deg`) on the part arm's base, moved to the sphere;
        once one point is known, the prior's rotation bound on the way from the known points'
        mean; from three points on (Kabsch) only the margin."""
        s = self.spec.search
        chord = 2.0 * math.sin(math.radians(s.prior_deg) / 2.0)
        margin = s.margin_mm / 1000.0
        if not b_known:
            return s.prior_mm / 1000.0 + chord * float(np.linalg.norm(b_k)) + margin
        if len(b_known) >= 3 and spread_off_line_m(np.array(b_known)) > 0.02:
            return margin
        return chord * float(np.linalg.norm(b_k - np.mean(b_known, axis=0))) + margin

    def _probe_frame(
        self, z_holder_tb: np.ndarray, c_pred: np.ndarray, bound_m: float, what: str
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, e_zeta, e_eta): the probes run along p, square to the holder's axis e_zeta, so a
        probe that passes the sphere keeps its distance from the holder's face all the way;
        downwards if the tool arm reaches it, else sideways or upwards."""
        z = z_holder_tb / np.linalg.norm(z_holder_tb)
        down = np.array([0.0, 0.0, -1.0]) - z * (-z[2])
        down /= np.linalg.norm(down)
        side = np.cross(down, z)
        rho = self.radius_m + self.tool.tip_radius_m
        reach = bound_m + rho + _SAFE_CLEARANCE_M
        q = self.cell.read().q_rad
        for p in (down, side, -side, -down):
            try:
                for point in (c_pred - p * (reach + _APPROACH_EXTRA_M), c_pred + p * bound_m):
                    q = self._tool_ik(point, p, q, what)
            except CalibrationError:
                continue
            return p, z, np.cross(p, z)
        raise CalibrationError(
            f"{what}: the tool arm cannot reach the probes of the coarse search from above, "
            "the side or below: present the sphere nearer the tool arm (poses_deg)"
        )

    def _probe_path(self, start_tb: np.ndarray, p: np.ndarray, plane_tb: np.ndarray, what: str):
        """To the start of a probe along `p`: from near the sphere back along the stylus to the
        probes' start plane (through `plane_tb`, square to p), across it, then to the start;
        from further away by a joint move to a point on the probe's line further out."""
        q_now = self.cell.read().q_rad
        pos, d_now = self._stylus_tb(q_now)
        if float(d_now @ p) < math.cos(math.radians(5.0)):  # not from a probe: from afar
            far = start_tb - p * _APPROACH_EXTRA_M
            q_far = self._tool_ik(far, p, q_now, f"{what}: approach")
            q_far[self._B] = q_now[self._B]
            self._joint_move(q_far, f"{what}: approach")
            pts = self._line(far, start_tb)
            self._joint_path(self._waypoints(pts, [p] * len(pts), q_far, what), f"{what}: approach")
            return
        up = pos - p * float((pos - plane_tb) @ p)  # on the start plane, above the ball
        pts = []
        if float((pos - plane_tb) @ p) > 1e-4:
            pts += self._line(pos, up)
        pts += self._line(up, start_tb)
        self._joint_path(self._waypoints(pts, [p] * len(pts), q_now, what), f"{what}: probe")

    def _search(
        self, k: int, c_pred: np.ndarray, z_holder_tb: np.ndarray, bound_m: float
    ) -> Iterator[TouchEvent]:
        """Find the sphere within `bound_m` of `c_pred` (tool-base frame) with probes that
        widen until they hit; returns the centre from three hits (`return` of the generator).

        The probes run along p, square to the holder's axis ζ (pointing from the holder to the
        sphere). A probe at (ζ, η) from the prediction, over the whole depth of the bound,
        touches the sphere if its line passes within ρ of the centre; its ball never comes
        nearer the holder's face than `_HOLDER_CLEARANCE_M` while its ζ is at least the
        largest ζ the centre may have minus `_PROBE_SAFE_M`. So rows of probes start at that
        ζ, spread across η; a row that misses everywhere moves the centre's largest ζ down,
        and the next row follows it."""
        what = f"pose {k + 1}"
        self.doing = f"{what}: coarse search"
        p, e_z, e_e = self._probe_frame(z_holder_tb, c_pred, bound_m, f"{what}, coarse search")
        rho = self.radius_m + self.tool.tip_radius_m
        rho_hit = rho - _PROBE_HIT_MARGIN_M  # a line this near the centre surely touches
        spacing = 2.0 * _PROBE_ETA_HALF_M
        w = math.sqrt(rho_hit**2 - _PROBE_ETA_HALF_M**2)  # half-width of a row's sure band
        n_eta = math.ceil(max(0.0, bound_m - _PROBE_ETA_HALF_M) / spacing)
        etas = [0.0] + [s * i * spacing for i in range(1, n_eta + 1) for s in (1.0, -1.0)]
        depth_start = -(bound_m + rho + _SAFE_CLEARANCE_M)
        plane = c_pred + p * depth_start
        # the probe ends at most this far past the prediction: beyond the bound (a line near
        # the edge of a sphere that deep touches late), but with the tool body behind the ball
        # (the compliance carrier, 40 mm round, `tool_length_m` back) still clear of the top of
        # a sphere as high as the bound allows
        depth_end = min(
            bound_m + _PROBE_OVERRUN_M,
            self.tool.tool_length_m - bound_m - self.radius_m - _PROBE_BODY_CLEARANCE_M,
        )
        travel_mm = (depth_end - depth_start) * 1000.0
        zeta_hi = bound_m  # the largest ζ the centre may have (relative to the prediction)
        hits: list[tuple[float, float, np.ndarray]] = []
        j = 0

        def probe(zeta: float, eta: float):
            nonlocal j
            start = plane + zeta * e_z + eta * e_e
            tag = f"{what}, probe {j + 1}"
            self.doing = tag
            self._probe_path(start, p, plane, tag)
            miss = (
                f"{tag}: no contact within {travel_mm:.0f} mm of travel"  # not raised: searched on
            )
            ev = self._guarded_touch(k, j, p, travel_mm, tag, miss, search=True)
            j += 1
            return ev

        while not hits:
            zeta = zeta_hi - _PROBE_SAFE_M
            if zeta < -bound_m - rho_hit:
                break
            for eta in etas:
                ev = yield from self._yield_probe(probe, zeta, eta)
                if ev.contact:
                    hits.append((zeta, eta, ev.ball_centre_tool_base_m))
                    break
            else:
                zeta_hi = zeta - w
        if not hits:
            raise TouchMissedError(
                f"{what}: the coarse search found no sphere within {bound_m * 1000:.0f} mm of "
                f"where the model predicts it ({j} probes): check that the sphere is in the part "
                "arm's gripper and that the part arm's base stands within search.prior_mm / "
                "search.prior_deg of its nominal pose (raise them if not)"
            )
        # more hits beside the nearest one (the earliest contact along p), on the safe side,
        # until three whose points are not on one line
        tried = {(round(h[0], 6), round(h[1], 6)) for h in hits}
        for step in (_PROBE_STEP_M / 2.0, _PROBE_STEP_M / 4.0):
            for dz, de in _PROBE_NEIGHBOURS:
                if len(hits) >= 3 and _spread_m(hits) > _MIN_HIT_SPREAD_M:
                    break
                best = min(hits, key=lambda h: float(h[2] @ p))
                # no nearer the holder than is sure to be safe
                zeta = max(best[0] + dz * step, zeta_hi - _PROBE_SAFE_NEAR_M)
                eta = best[1] + de * step
                key = (round(zeta, 6), round(eta, 6))
                if key in tried:
                    continue
                tried.add(key)
                ev = yield from self._yield_probe(probe, zeta, eta)
                if ev.contact:
                    hits.append((zeta, eta, ev.ball_centre_tool_base_m))
        if len(hits) < 3 or _spread_m(hits) <= _MIN_HIT_SPREAD_M:
            raise TouchMissedError(
                f"{what}: the coarse search touched the sphere {len(hits)} time(s) in {j} probes, "
                "3 not on one line are needed for a first fit: check the sphere's radius "
                "(sphere_radius_mm) and that nothing else is in the gripper"
            )
        pts = np.array([h[2] for h in hits])
        # the centre lies beyond the contacts along p, and no higher in ζ than the rows allow
        cands = [
            c
            for c in _sphere_candidates(pts, rho)
            if np.all((c - pts) @ p > -0.3 * rho)  # a hit at the edge slides a little past it
            and float((c - c_pred) @ e_z) <= zeta_hi + _PROBE_HIT_MARGIN_M
        ]
        if not cands:
            raise TouchMissedError(
                f"{what}: the coarse search's hits fit no sphere of radius {rho * 1000:.1f} mm "
                "(ball and sphere): check sphere_radius_mm and the tool's tip"
            )
        if len(cands) == 2:  # mirror images: one more probe through the upper one decides
            upper = max(cands, key=lambda c: float((c - c_pred) @ e_z))
            zeta = float((upper - c_pred) @ e_z)
            eta = float((upper - c_pred) @ e_e)
            if zeta >= zeta_hi - _PROBE_SAFE_NEAR_M:
                ev = yield from self._yield_probe(probe, zeta, eta)
                if ev.contact:
                    pts = np.vstack([pts, ev.ball_centre_tool_base_m])
            cands.sort(key=lambda c: float(np.sum((np.linalg.norm(pts - c, axis=1) - rho) ** 2)))
        centre = cands[0]
        self._last_centre_tb = centre
        return centre

    @staticmethod
    def _yield_probe(probe, zeta: float, eta: float):
        ev = probe(zeta, eta)
        yield ev
        return ev

    def _truth_seen(self) -> np.ndarray:
        """Simulation only: the true base pose as the encoders' A1 zeros let any calibration see
        it. Each arm's A1 turns about its base's z axis, so an A1 zero error δ turns everything
        that arm measures by δ about that axis: the touches find Rz(δ_tool) T Rz(−δ_part),
        whatever the poses, and every later run sees the cell through the same zeros."""
        offsets = np.asarray(self.spec_servo_offsets(), dtype=float)
        T = self._part_base_T(self._true_layout)
        if offsets.size != 12:
            return T
        d_tool, d_part = offsets[self._A.start], offsets[self._B.start]
        return _rot_z(d_tool) @ T @ _rot_z(-d_part)

    def spec_servo_offsets(self) -> tuple[float, ...]:
        return servo_options(self.spec.cell).joint_offset_rad

    def events(self) -> Iterator[Event]:
        spec = self.spec
        poses = [np.deg2rad(p) for p in spec.poses_deg]
        q = self.kin.home()
        # the sphere's centres in the part-arm base frame are known before anything moves:
        # degenerate pose sets fail here, without touching
        b_pred = []
        for qp in poses:
            q[self._B] = qp
            b_pred.append(self._sphere_in_part_base(q)[0])
        check_correspondences(np.array(b_pred), np.array(b_pred))
        q[self._B] = poses[0]
        q[self._A] = self._tool_ik(self._park_point(), _PARK_DIRECTION, q, "start: park pose")[
            self._A
        ]
        self.cell.reset(q)
        a_pts: list[np.ndarray] = []
        b_pts: list[np.ndarray] = []
        cone = math.radians(spec.touches.cone_deg)
        rho = self.radius_m + self.tool.tip_radius_m
        for k, qp in enumerate(poses):
            R, p = self._estimate(a_pts, b_pts)
            if k > 0:  # back away, then let the part arm present the next pose
                self._park(f"pose {k}")
                q_goal = self.cell.read().q_rad.copy()
                q_goal[self._B] = qp
                self._joint_move(q_goal, f"pose {k + 1}: the part arm", rate_fraction=0.3)
            self._hold(_SETTLE_S)
            q_meas = self.cell.read().q_rad
            b_k, z_k = self._sphere_in_part_base(q_meas)  # measured joints, not the commanded
            c_pred, d0 = R @ b_k + p, self._central_direction(R @ z_k)
            bound = self._prediction_bound_m(b_k, b_pts)
            searched = bound > spec.search.direct_below_mm / 1000.0
            if searched:
                c_pred = yield from self._search(k, c_pred, R @ z_k, bound)
            standoff = (
                spec.touches.standoff_mm if searched or k > 0 else spec.touches.first_standoff_mm
            ) / 1000.0
            touched: list[np.ndarray] = []
            for j, d in enumerate(touch_directions(d0, spec.touches.per_pose, cone)):
                ev = self._touch(k, j, c_pred, d, standoff, d0)
                yield ev
                if not ev.contact:
                    raise TouchMissedError(self._miss)
                touched.append(ev.ball_centre_tool_base_m)
                if j == 0 and k == 0:
                    # the central touch fixes the depth: aim the others at the corrected centre
                    c_pred = ev.ball_centre_tool_base_m + d0 * rho
            fit = fit_sphere_centre(np.array(touched), rho, c_pred)
            a_pts.append(fit.centre_m)
            self._last_centre_tb = fit.centre_m
            b_pts.append(b_k)
            self.points.append(CalibrationPoint(k, fit.centre_m, b_k, fit.rms_m * 1000.0, 0.0))
            yield PoseEvent(k, fit.centre_m, b_k, fit.rms_m * 1000.0, len(touched))
        self._park("finish")
        check_correspondences(np.array(a_pts), np.array(b_pts))
        u = spec.uncertainty
        tf = fit_touches(
            self.kin, self._T_tb_w, np.linalg.inv(self.prior_layout.part_arm_base.matrix()),
            self.touch_records, rho=rho, compliance_n_m=self._k_c, payload=self.payload,
            encoder_zero_rad=math.radians(u.encoder_zero_deg),
            radius_tol_m=u.sphere_radius_mm / 1000.0,
        )  # fmt: skip
        fit = tf.fit
        self.points = [
            CalibrationPoint(
                p.pose_index, a, b, rms, float(r * 1000.0),
            )
            for p, a, b, rms, r in zip(
                self.points, tf.centres_tb_m, tf.centres_pb_m, tf.sphere_rms_mm, fit.residuals_m,
                strict=True,
            )
        ]  # fmt: skip
        self.result = CalibrationResult(
            self.cell_key, fit, self.points, spec.max_residual_rms_mm,
            T_true=self._part_base_T(self._true_layout) if self._simulated else None,
            T_seen=self._truth_seen() if self._simulated else None,
            touch_fit=tf, tolerance=(u.tolerance_mm, u.tolerance_deg),
        )  # fmt: skip
        yield ResultEvent(self.result)

    def run(self, on_event: Callable[[Event], None] | None = None) -> CalibrationResult:
        for ev in self.events():
            if on_event is not None:
                on_event(ev)
        assert self.result is not None
        return self.result


def calibrate_from_points(spec: CalibrationSpec, q_deg: np.ndarray) -> CalibrationResult:
    """The manual path: marks jogged to by each arm's tip (rows of 12 joint angles [deg]: tool
    arm A1..A6 and part arm A1..A6 at the same mark) give the same fit, bound, Accept and Reject
    as the touches (`calibration_fit.fit_points`: refusals for fewer than 3 marks, collinear
    marks, a residual beyond `uncertainty.tip_tolerance_mm`). The part arm's tip is its
    workpiece point (`cell.workpiece_pose` in the gripper)."""
    c = spec.cell
    prior, _ = controller_layout(c)
    kin = DualArmModel(
        layout=prior, tool=TOOLS[c.tool], holder="part_arm",
        workpiece_in_holder=pose_from_spec(c.workpiece_pose),
    )  # fmt: skip
    u = spec.uncertainty
    T_tb_w = np.linalg.inv(prior.tool_arm_base.matrix())
    tf = fit_points(
        kin, T_tb_w, np.linalg.inv(prior.part_arm_base.matrix()), q_deg,
        tip_tolerance_m=u.tip_tolerance_mm / 1000.0,
        encoder_zero_rad=math.radians(u.encoder_zero_deg),
    )  # fmt: skip
    fit = tf.fit
    points = [
        CalibrationPoint(i, a, b, 0.0, float(r * 1000.0))
        for i, (a, b, r) in enumerate(
            zip(tf.centres_tb_m, tf.centres_pb_m, fit.residuals_m, strict=True)
        )
    ]
    T_true = T_tb_w @ true_layout(c).part_arm_base.matrix()
    return CalibrationResult(
        cell_key(c), fit, points, max(spec.max_residual_rms_mm, u.tip_tolerance_mm),
        T_true=T_true, touch_fit=tf, tolerance=(u.tolerance_mm, u.tolerance_deg),
    )  # fmt: skip


def run_calibration(
    spec: CalibrationSpec,
    on_event: Callable[[Event], None] | None = None,
    *,
    cell: RobotCell | None = None,
) -> CalibrationResult:
    return CalibrationRoutine(spec, cell=cell).run(on_event)


__all__ += ["DegenerateCalibrationError"]
