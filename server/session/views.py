"""What viewers read from the loops: immutable snapshots and views, as plain data.

The live session (`live.py`) and the calibration runner (`calibration_runner.py`) publish these;
the browser panels (`web_panels`) import them from here, a module that pulls in no MuJoCo, so the
panels get the real types without the simulation behind them (`tests/test_architecture.py`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from task_library.schema import Preset

__all__ = [
    "BurrView",
    "CalibrationState",
    "CalibrationView",
    "IdentificationView",
    "Snapshot",
    "State",
]

State = Literal["idle", "running", "paused", "done"]


@dataclass(frozen=True)
class Snapshot:
    """What a viewer may read. Arrays are copies owned by the snapshot (read-only)."""

    seq: int
    preset_name: str
    state: State
    sim_time_s: float
    move_index: int
    move_name: str
    outcome: str | None
    reason: str
    body_names: tuple[str, ...]
    body_poses: np.ndarray  # (nbody, 7) xyz + wxyz, world
    T_world_task: np.ndarray  # (4, 4)
    force_mask: np.ndarray  # (6,) bool
    wrench_task: np.ndarray  # (6,) measured, tool on workpiece, task frame
    setpoint: np.ndarray  # (6,) current move's setpoints (SI)
    twist_cmd_task: np.ndarray  # (6,)
    tangential_speed_m_s: float
    tracking_error_deg: float
    joint_margins: np.ndarray  # (12,) distance to the nearer limit, fraction of range
    manipulability: np.ndarray  # (2,) tool_arm, part_arm
    motion_share: np.ndarray  # (2,) cumulative over the run
    trace_world_m: np.ndarray  # (n, 3) recent tool points (sim truth)
    trace_force_error_n: np.ndarray  # (n,)
    realtime_factor: float
    geometry_version: int
    metrics: dict[str, Any] | None = None
    report_path: str | None = None
    last_error: str | None = None
    weights: tuple[float, float] = (1.0, 1.0)
    motion_share_recent: tuple[float, float] = (1.0, 0.0)  # like motion_share, last ~TAU only
    writing_results: bool = False  # the run is done; its metrics and report are being written
    burr: BurrView | None = None  # deburring cells: the burr along the edge
    problems: tuple[str, ...] = ()  # the check before Run (server.session.precheck); Run refuses
    checked: tuple[Preset, tuple[str, ...]] | None = None  # the last `check()`: preset, problems
    # where the check's dry run along the part first fails, workpiece frame [m] (None: nowhere):
    # of the loaded task, and of the last `check()` (preset, place)
    problem_place_wp_m: tuple[float, float, float] | None = None
    checked_place: tuple[Preset, tuple[float, float, float] | None] | None = None
    # the fixes the check offers for a task its dry run fails (`server.session.fixes`): the
    # task, and per fix (what it changes in words, its `key=value` overrides)
    fixes: tuple[Preset, tuple[tuple[str, tuple[str, ...]], ...]] | None = None
    # the loaded tool point in the workpiece frame now (what "set start here" writes), (4, 4)
    T_workpiece_tool: np.ndarray | None = None
    # (tool_arm, part_arm) clearance to the other arm, the part and the table [mm], now and the
    # run's minimum; measured up to `clearance_margin_mm` (a value equal to it means "at least")
    clearance_now_mm: tuple[float, float] = (0.0, 0.0)
    clearance_min_mm: tuple[float, float] = (0.0, 0.0)
    clearance_margin_mm: float = 0.0
    # the payload the controller compensates (its estimator's), and where it came from
    payload_mass_kg: float = 0.0
    payload_com_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    payload_source: str = ""
    # a robot's cell (empty: the simulated cell): what it is, and what stops a run on it now
    robot: str = ""
    robot_problems: tuple[str, ...] = ()
    robot_moving: bool = False  # the joint move to the task's start the operator asked for
    # live figures of the latest period (server.session.live_figures; None: not applicable now)
    orientation_error_deg: float | None = None  # task normal vs the seam's, tracking in contact
    cutting_force_error_n: float | None = None  # force resisting the feed − its setpoint


@dataclass(frozen=True)
class BurrView:
    """The plant's burr map as plain arrays, in the workpiece frame (read-only copies).

    `points_m` and `normals` (outward, away from the material) stay the same for a loaded cell;
    `height_m` is refreshed at BURR_HZ while a run cuts."""

    points_m: np.ndarray  # (n, 3)
    normals: np.ndarray  # (n, 3)
    initial_m: np.ndarray  # (n,)
    height_m: np.ndarray  # (n,)


RoutineState = Literal["idle", "running", "pending", "accepted", "rejected", "failed"]
CalibrationState = RoutineState


@dataclass(frozen=True)
class CalibrationView:
    """What a viewer may read about the current calibration. Arrays are read-only copies."""

    seq: int
    state: CalibrationState
    message: str  # progress, the failure, or what happened to the result
    geometry_version: int  # changes with each new routine (its own cell)
    body_names: tuple[str, ...] = ()
    body_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))  # xyz + wxyz, world
    contacts_world_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    centres_world_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    poses_done: int = 0
    poses_total: int = 0
    summary: dict[str, Any] | None = None  # CalibrationResult.summary() once solved


@dataclass(frozen=True)
class IdentificationView:
    """What a viewer may read about the current payload identification (read-only arrays)."""

    seq: int
    state: RoutineState
    message: str
    geometry_version: int  # changes with each new routine (its own cell)
    body_names: tuple[str, ...] = ()
    body_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))  # xyz + wxyz, world
    poses_deg: tuple[tuple[float, float, float], ...] = ()  # the static poses measured so far
    wrenches: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))  # raw, per pose
    poses_total: int = 0
    summary: dict[str, Any] | None = None  # IdentificationResult.summary() once fitted

    @property
    def poses_done(self) -> int:
        return len(self.poses_deg)
