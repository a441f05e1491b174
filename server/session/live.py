"""The live session: the one control loop on its own thread, paced to real time.

The loop thread is the single writer of the cell, the controller and the session. Everyone else
(viser callbacks on viser's thread pool, API handlers) talks to it only by `submit(command)` —
immutable command objects put on a queue the loop drains between ticks — and reads the latest
immutable `Snapshot`. A failing command is reported in the snapshot's `last_error`; it never
stops the loop.

On a robot's cell (any `RobotCell` that is not `simulated`, e.g. `Ros2Cell`) the same loop runs
unpaced — the cell's `step` waits for the robot's cycle — and nothing moves the arms but a Run or
a Move to start the operator asked for: loading a preset never resets the robot, Run is refused
while the cell reports a problem (`RobotCell.problems`: the link) or the robot stands away from
the task's start, and Move to start brings it there at a safe speed (`joint_move.JointMove`).
The arms are drawn by a model of the cell posed at the measured joints.

A finished run's results (metrics, telemetry CSV, report: 1-4 s) are written on a worker
thread, so the loop keeps publishing snapshots meanwhile: `state` is "done" at once and
`writing_results` says the files are on their way. The worker only reads the finished
`Session`, which nobody steps again (a new run builds a new one); the loop thread picks the
worker's answer up and is still the only one to set the session's fields.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from server.cell.clearance import arm_clearances
from server.cell.geometry import GeomInfo
from server.cell.joint_move import SAFE_SPEED_RAD_S, JointMove, farthest_joint
from server.cell.mujoco_cell import MujocoCell
from server.cell.robot_cell import RobotCell
from server.session import live_figures
from server.session.jog import jog, loaded_tool_in_workpiece
from server.session.loop import Session
from server.session.metrics import compute_metrics
from server.session.pacing import Pacer
from server.session.precheck import TaskCheck, check_prepared, check_preset
from server.session.runner import write_results
from server.session.setup import cell_config, check_taught_path, prepare
from server.session.views import BurrView, Snapshot, State
from task_library.schema import Preset
from task_library.storage import live_results_dir

log = logging.getLogger("duet.live")

SNAPSHOT_HZ = 30.0  # snapshots for viewers; the loop itself ticks every control period
TRACE_POINTS = 2000  # recent tool-path points kept for drawing
SHARE_RECENT_TAU_S = 0.5  # time constant of the recent motion share (shows a weight change)
# a robot within this of the task's start (every joint) is there: Run starts without a move
START_TOLERANCE_RAD = float(np.deg2rad(0.5))
BURR_HZ = 2.0  # the burr map changes slowly (mm/s feed): viewers get a fresh copy this often


def _place(found: TaskCheck) -> tuple[float, float, float] | None:
    p = found.place_wp_m
    return None if p is None else (float(p[0]), float(p[1]), float(p[2]))


# --- commands (immutable) ------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    """Start the loaded preset from its start pose (or resume when paused)."""


@dataclass(frozen=True)
class Pause:
    pass


@dataclass(frozen=True)
class Stop:
    """Controlled stop: the current move ends with outcome `aborted`."""


@dataclass(frozen=True)
class Reset:
    """Back to the start pose, idle, same preset."""


@dataclass(frozen=True)
class StepOnce:
    ticks: int = 1


@dataclass(frozen=True)
class SetWeights:
    tool_arm_weight: float
    part_arm_weight: float


@dataclass(frozen=True)
class LoadPreset:
    preset: Preset
    base_dir: Path | None = None


@dataclass(frozen=True)
class Jog:
    """Step the loaded tool point while idle (server.session.jog)."""

    translation_m: tuple[float, float, float]
    rotation_rad: tuple[float, float, float]
    frame: Literal["tool", "world"]


@dataclass(frozen=True)
class MoveToStart:
    """A robot's cell: move the arms to the loaded task's start at a safe speed (the operator's
    confirmation of the move that the check before Run asks for)."""


Command = Run | Pause | Stop | Reset | StepOnce | SetWeights | LoadPreset | Jog | MoveToStart


@dataclass
class _Loaded:
    preset: Preset
    base_dir: Path | None
    session: Session
    geometry: list[GeomInfo] = field(default_factory=list)


class LiveSession:
    def __init__(self, preset: Preset, *, base_dir: Path | None = None, out_root: Path | None = None,
                 speed: float = 1.0, cell: RobotCell | None = None) -> None:  # fmt: skip
        """`cell`: a robot's cell that every preset loaded runs on (None: each preset's own
        simulated cell)."""
        self.out_root = Path(out_root) if out_root else live_results_dir()
        self.speed = speed
        self._robot = cell if cell is not None and not cell.simulated else None
        self._given_cell = cell
        self._view: MujocoCell | None = None  # a robot's: the model that draws it
        self._joint_move: tuple[JointMove, float] | None = None  # (move, its start time [s])
        self._queue: queue.Queue[Command] = queue.Queue(maxsize=256)
        self._stop_thread = threading.Event()
        self._thread: threading.Thread | None = None
        self._seq = 0
        self._geometry_version = 0
        self._state: State = "idle"
        self._pending_steps = 0
        self._last_error: str | None = None
        self._metrics: dict | None = None
        self._report: str | None = None
        self._rtf = 0.0
        self._run_id = 0  # which run a result being written belongs to
        self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="duet-results")
        self._writing: tuple[int, Future] | None = None
        # the check before Run of a preset not loaded yet (the editor's): its own thread, since
        # the start IK takes ~0.1 s and must not hold up the loop; the result is an immutable
        # (preset, problems) pair, replaced whole
        self._checker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="duet-check")
        self._checked: tuple[Preset, tuple[str, ...]] | None = None
        self._checked_place: tuple[Preset, tuple[float, float, float] | None] | None = None
        self._check_wanted: Preset | None = None  # the latest preset `check()` was asked for
        self._fixes: tuple[Preset, tuple] | None = None  # (task, the fixes offered for it)
        self._load(preset, base_dir)
        self._snapshot = self._make_snapshot()
        self._lock = threading.Lock()

    # --- public, thread-safe -----------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="duet-control-loop", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop_thread.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._writer.shutdown(wait=True)  # a run's files are not left half-written
        self._checker.shutdown(wait=False, cancel_futures=True)

    def check(self, preset: Preset, base_dir: Path | None = None) -> None:
        """Check `preset` before Run without loading it (result in `Snapshot.checked`). A
        check that a newer one has replaced while it waited (the operator edited on) is
        skipped, and so are its fixes once a newer check is asked for."""
        self._check_wanted = preset

        def work() -> None:
            if self._check_wanted is not preset:
                return
            try:
                found = check_preset(preset, base_dir)  # with the dry run along the part
            except Exception as e:  # the check must never take the workbench down
                log.exception("checking a preset failed")
                found = TaskCheck((f"the check failed: {e}",))
            self._checked_place = (preset, _place(found))
            self._checked = (preset, found.problems)
            self._offer_fixes(preset, base_dir, found, lambda: self._check_wanted is not preset)

        self._checker.submit(work)

    def _offer_fixes(
        self, preset: Preset, base_dir: Path | None, found: TaskCheck, stale=lambda: False
    ) -> None:
        """On the checker's thread: the fixes for a task the dry run fails (each one the whole
        check again, ~0.1-0.3 s: after the problems are out); no more once `stale()` or a run
        is live (the search shares the interpreter with the loop)."""
        from server.session.fixes import offer_fixes

        first = None if found.dry_run is None else found.dry_run.first
        fixes: tuple = ()
        if first is not None:
            try:
                offered = offer_fixes(preset, first, base_dir, stop=lambda: stale() or self._live())
                fixes = tuple((f.label, f.overrides) for f in offered)
            except Exception:  # an offer is a help; it must never take the workbench down
                log.exception("offering fixes failed")
        self._fixes = (preset, fixes)

    def _live(self) -> bool:
        return self._state in ("running", "paused")

    def submit(self, command: Command) -> None:
        """Enqueue a command for the loop (never blocks the caller for long)."""
        self._queue.put(command, timeout=1.0)

    def snapshot(self) -> Snapshot:
        return self._snapshot

    def geometry(self) -> tuple[int, list[GeomInfo]]:
        """(version, geoms) of the current cell; the version changes when a preset is loaded."""
        return self._geometry_version, self._loaded.geometry

    @property
    def preset(self) -> Preset:
        return self._loaded.preset

    # --- the loop thread -------------------------------------------------------------------
    def _load(self, preset: Preset, base_dir: Path | None) -> None:
        run = prepare(preset, base_dir=base_dir, cell=self._given_cell)
        found = check_prepared(run)  # the dry run along the part too (~0.1 s, while idle)
        self._problems = found.problems
        self._problem_place = _place(found)
        fixes = self._fixes
        offered = fixes is not None and fixes[0] == preset  # (a reset reloads the same task)
        if found.place_wp_m is not None and not offered:  # its fixes: on the checker's thread
            self._checker.submit(self._offer_fixes, preset, base_dir, found)
        session = Session(run)
        if self._robot is None:
            if run.reachable:
                run.cell.reset(run.q_start)
            view = run.cell
        else:  # a robot is never moved by loading a task: a model of the cell draws it
            self._view = view = MujocoCell(cell_config(preset, run.workpiece))
            self._joint_move = None
        self._loaded = _Loaded(preset, base_dir, session, view.geometry())
        self._geometry_version += 1
        self._run_id += 1
        self._state = "idle"
        self._metrics = None
        self._report = None
        self._share = np.zeros(2)
        self._share_recent = np.zeros(2)
        self._trace: list[np.ndarray] = []
        self._trace_err: list[float] = []
        self._burr = _burr_view(run.cell)
        self._burr_at = 0.0

    def _apply(self, cmd: Command) -> None:
        s = self._loaded.session
        if isinstance(cmd, Run):
            if self._state in ("idle", "done"):
                if self._problems:
                    raise ValueError("not started — " + "; ".join(self._problems))
                if self._state == "done":
                    self._load(self._loaded.preset, self._loaded.base_dir)
                    s = self._loaded.session
                if self._robot is not None:
                    self._check_robot_ready(s)
                check_taught_path(self._loaded.preset, s.run.workpiece)  # before anything moves
                s.begin()
                self._state = "done" if s.state.done else "running"
                if s.state.done:
                    self._finish()
            elif self._state == "paused":
                self._state = "running"
        elif isinstance(cmd, Pause):
            if self._state == "running":
                self._state = "paused"
        elif isinstance(cmd, Stop):
            if self._state in ("running", "paused") and not s.state.done:
                s.abort("stopped by the operator")
                self._state = "running"  # let the controlled stop play out
        elif isinstance(cmd, Reset):
            self._load(self._loaded.preset, self._loaded.base_dir)
        elif isinstance(cmd, MoveToStart):
            if self._robot is None:
                raise ValueError("Move to start is for a robot's cell: the simulated cell is there")
            if self._state not in ("idle", "done"):
                raise ValueError("move to start only while idle: Stop the run first")
            if not s.run.reachable:
                raise ValueError(f"the task's start cannot be reached: {s.run.unreachable_reason}")
            problems = self._robot.problems()
            if problems:
                raise ValueError("the robot cannot move — " + "; ".join(problems))
            if self._state == "done":
                self._load(self._loaded.preset, self._loaded.base_dir)
                s = self._loaded.session
            q = self._robot.read().q_rad
            self._joint_move = (JointMove(q, s.run.q_start), self._robot.read().time_s)
        elif isinstance(cmd, StepOnce):
            if self._state == "idle":
                s.begin()
            if not s.state.done:
                self._state = "paused"
                self._pending_steps += max(1, int(cmd.ticks))
        elif isinstance(cmd, SetWeights):
            if not (cmd.tool_arm_weight > 0 and cmd.part_arm_weight > 0):
                raise ValueError("weights must be > 0")
            s.run.controller.set_weights(cmd.tool_arm_weight, cmd.part_arm_weight)
        elif isinstance(cmd, LoadPreset):
            self._load(cmd.preset, cmd.base_dir)
        elif isinstance(cmd, Jog):
            if self._robot is not None:
                raise ValueError("jog the robot with its own pendant: Duet jogs the simulated cell")
            if self._state != "idle":
                raise ValueError("jog only while idle: Reset the run first")
            run = s.run
            q = jog(run, run.cell.read().q_rad, translation_m=cmd.translation_m,
                    rotation_rad=cmd.rotation_rad, frame=cmd.frame)  # fmt: skip
            run.cell.reset(q)
        else:  # pragma: no cover
            raise TypeError(f"unknown command {cmd!r}")

    def _check_robot_ready(self, s: Session) -> None:
        """Run on a robot only when its link is sound and it stands at the task's start."""
        assert self._robot is not None
        problems = self._robot.problems()
        if problems:
            raise ValueError("not started — " + "; ".join(problems))
        q = self._robot.read().q_rad
        name, off = farthest_joint(q, s.run.q_start, self._robot.joint_names)
        if off > START_TOLERANCE_RAD:
            raise ValueError(
                f"not started — the robot stands {np.rad2deg(off):.1f}° from the task's start "
                f"at {name} (at most {np.rad2deg(START_TOLERANCE_RAD):.1f}°): Move to start "
                f"brings it there at {np.rad2deg(SAFE_SPEED_RAD_S):.0f}°/s"
            )

    def _robot_idle(self) -> None:
        """A robot's cell between runs: the joint move the operator asked for, one period at a
        time, else only reading (its joint states stream; nothing is commanded)."""
        assert self._robot is not None
        if self._joint_move is None:
            return
        move, t0 = self._joint_move
        reading = self._robot.read()
        t = reading.time_s - t0
        try:
            if move.arrived(t, reading.q_rad):
                self._joint_move = None
                self._robot.stop()
                return
            self._robot.cycle(move.velocity(t, reading.q_rad))
        except Exception as e:  # a lost link ends the move; the loop goes on
            self._joint_move = None
            log.exception("move to start failed")
            self._last_error = f"MoveToStart: {e}"
            self._robot.stop()

    def _drain(self) -> None:
        while True:
            try:
                cmd = self._queue.get_nowait()
            except queue.Empty:
                return
            try:
                self._apply(cmd)
                self._last_error = None
            except ValueError as e:  # refused input (e.g. the check before Run): no trace
                log.warning("command %s refused: %s", type(cmd).__name__, e)
                self._last_error = f"{type(cmd).__name__}: {e}"
            except Exception as e:  # a bad command must never kill the loop
                log.exception("command %r failed", cmd)
                self._last_error = f"{type(cmd).__name__}: {e}"

    def _tick(self) -> None:
        s = self._loaded.session
        try:
            s.step()
        except Exception as e:  # a failing tick ends the run; it must not end the loop thread
            log.exception("control tick failed")
            self._last_error = f"control tick: {type(e).__name__}: {e}"
            s.state.outcome, s.state.reason, s.state.done = (
                "error",
                f"{type(e).__name__}: {e}",
                True,
            )
            self._finish()
            return
        tel = s.telemetry
        if tel.n:
            self._share += tel.cols["arm_twist_along_relative"][tel.n - 1]
            alpha = min(1.0, s.run.cell.control_period_s / SHARE_RECENT_TAU_S)
            self._share_recent += alpha * (
                tel.cols["arm_twist_along_relative"][tel.n - 1] - self._share_recent
            )
            if s.has_truth:
                self._trace.append(tel.cols["tool_point_true_world_m"][tel.n - 1].copy())
            else:  # the model's tool point at the measured joints
                q = tel.cols["q_rad"][tel.n - 1]
                self._trace.append(s.run.kin.forward(q, "tool_arm/tool_point")[:3, 3].copy())
            i = tel.n - 1
            mask = tel.cols["force_mask"][i, :3] > 0.5
            err = 0.0
            if mask.any():
                err = float(
                    np.max(
                        np.abs(tel.cols["setpoint"][i, :3] - tel.cols["wrench_task"][i, :3]) * mask
                    )
                )
            self._trace_err.append(err)
            if len(self._trace) > TRACE_POINTS:
                del self._trace[: len(self._trace) - TRACE_POINTS]
                del self._trace_err[: len(self._trace_err) - TRACE_POINTS]
        if s.state.done:
            self._finish()

    def _finish(self) -> None:
        """The run is over: say so now, write its results on the worker thread."""
        self._state = "done"
        name = self._loaded.preset.name
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out = self.out_root / f"{name}-{stamp}"
        k = 1
        while True:  # two runs of one preset in the same second get their own folders
            try:
                out.mkdir(parents=True)
                break
            except FileExistsError:
                k += 1
                out = self.out_root / f"{name}-{stamp}-{k}"
        job = self._writer.submit(_write_results, self._loaded.session, name, out)
        self._writing = (self._run_id, job)

    def _collect_results(self) -> None:
        """Take a finished write's metrics and report (only if that run is still the one shown)."""
        if self._writing is None or not self._writing[1].done():
            return
        run_id, job = self._writing
        self._writing = None
        try:
            m, report = job.result()
        except Exception as e:
            log.error("writing the run's results failed", exc_info=e)
            self._last_error = f"results: {e}"
            return
        if run_id == self._run_id:
            self._metrics, self._report = m, report

    def _run(self) -> None:
        last_snap = 0.0
        pacer = Pacer(self.speed)
        rtf_wall, rtf_sim = time.perf_counter(), 0.0
        running_since: float | None = None  # wall time of the last iteration that ran the task
        while not self._stop_thread.is_set():
            self._drain()
            self._collect_results()
            s = self._loaded.session
            now = time.perf_counter()
            if self._state == "running" and not s.state.done:
                # the run's wall time: time spent running, pauses excluded (metrics' RTF)
                if running_since is not None:
                    s.wall_time_s += now - running_since
                running_since = now
                pacer.speed = self.speed
                if self._robot is not None or not pacer.wait(s.run.cell.read().time_s):
                    self._tick()  # (a robot's cell paces itself: its step waits for the cycle)
            elif self._pending_steps > 0 and not s.state.done:
                running_since = None
                self._tick()
                s.wall_time_s += time.perf_counter() - now
                self._pending_steps -= 1
                pacer.restart()
            elif self._robot is not None and self._joint_move is not None:
                running_since = None
                self._robot_idle()
            else:
                running_since = None
                pacer.restart()
                time.sleep(0.005)
            if now - rtf_wall >= 1.0:
                sim = s.run.cell.read().time_s
                self._rtf = (
                    max(0.0, (sim - rtf_sim) / (now - rtf_wall))
                    if self._state == "running"
                    else 0.0
                )
                rtf_wall, rtf_sim = now, sim
            if self._burr is not None and now - self._burr_at >= 1.0 / BURR_HZ:
                self._burr = _burr_view(s.run.cell, self._burr)
                self._burr_at = now
            if now - last_snap >= 1.0 / SNAPSHOT_HZ:
                self._snapshot = self._make_snapshot()
                last_snap = now
        self._collect_results()  # close() waits for the writer after this; a late one is on disk
        self._snapshot = self._make_snapshot()

    def _make_snapshot(self) -> Snapshot:
        s = self._loaded.session
        run = s.run
        ctl = run.controller
        tel = s.telemetry
        i = tel.n - 1
        idx = min(s.state.move_index, len(run.moves) - 1)
        move = run.moves[idx]
        q = run.cell.read().q_rad
        view = run.cell if self._view is None or self._robot is None else self._view
        if view is not run.cell:
            view.pose_arms(q)  # a robot drawn at its measured joints
        margins = np.minimum(q - run.kin.lower, run.kin.upper - q) / (run.kin.upper - run.kin.lower)
        cond = ctl.last_report.conditions if ctl.last_report else ctl.arm_conditions(q)
        total = float(self._share.sum())
        recent = float(self._share_recent.sum())
        self._seq += 1
        T = np.eye(4)
        if i >= 0:
            T[:3, :3] = tel.cols["task_R_world"][i].reshape(3, 3)
            T[:3, 3] = tel.cols["task_origin_world_m"][i]
        else:
            T = run.kin.forward(q, "tool_arm/tool_point")
        snap = Snapshot(
            seq=self._seq,
            preset_name=self._loaded.preset.name,
            state=self._state,
            sim_time_s=float(tel.cols["time_s"][i, 0]) if i >= 0 else 0.0,
            move_index=idx,
            move_name=move.name,
            outcome=s.state.outcome,
            reason=s.state.reason,
            body_names=tuple(view.body_names()),
            body_poses=view.body_poses(),
            T_world_task=T,
            force_mask=move.force_mask.copy(),
            wrench_task=tel.cols["wrench_task"][i].copy() if i >= 0 else np.zeros(6),
            setpoint=move.setpoint.copy(),
            twist_cmd_task=tel.cols["twist_cmd_task"][i].copy() if i >= 0 else np.zeros(6),
            tangential_speed_m_s=float(np.linalg.norm(tel.cols["twist_meas_task"][i, :3]))
            if i >= 0
            else 0.0,
            tracking_error_deg=float(np.rad2deg(tel.cols["tracking_angle_error_rad"][i, 0]))
            if i >= 0
            else 0.0,
            joint_margins=margins,
            manipulability=np.array([cond.tool_arm.manipulability, cond.part_arm.manipulability]),
            motion_share=self._share / total if total > 0 else np.array([1.0, 0.0]),
            trace_world_m=np.array(self._trace) if self._trace else np.zeros((0, 3)),
            trace_force_error_n=np.array(self._trace_err),
            realtime_factor=self._rtf,
            geometry_version=self._geometry_version,
            metrics=self._metrics,
            report_path=self._report,
            last_error=self._last_error,
            weights=ctl.redundancy.weights,
            motion_share_recent=(
                tuple(float(v) for v in self._share_recent / recent) if recent > 0 else (1.0, 0.0)
            ),
            writing_results=self._writing is not None and self._writing[0] == self._run_id,
            burr=self._burr,
            problems=self._problems,
            checked=self._checked,
            problem_place_wp_m=self._problem_place,
            checked_place=self._checked_place,
            fixes=self._fixes,
            **_clearance_fields(run.cell.clearance),
            T_workpiece_tool=loaded_tool_in_workpiece(run, q) if self._state == "idle" else None,
            payload_mass_kg=ctl.estimator.mass_kg,
            payload_com_mm=tuple(float(v) * 1e3 for v in ctl.estimator.com_m),
            payload_source=run.payload_source,
            robot="" if self._robot is None else robot_label(self._robot),
            robot_problems=() if self._robot is None else tuple(self._robot.problems()),
            robot_moving=self._joint_move is not None,
            **self._live_figures(tel, i, move),
        )
        for a in (snap.body_poses, snap.T_world_task, snap.joint_margins, snap.trace_world_m):
            a.setflags(write=False)
        return snap

    def _live_figures(self, tel: Any, i: int, move: Any) -> dict[str, float | None]:
        if self._state not in ("running", "paused"):
            return {}
        s = self._loaded.session
        try:
            return {
                "orientation_error_deg": live_figures.orientation_error_deg(
                    s.run, tel, i, move, s.has_truth
                ),
                "cutting_force_error_n": live_figures.cutting_force_error_n(tel, i, move),
            }
        except Exception:  # a figure for display must never stop the snapshots
            log.exception("live figures failed")
            return {}


def robot_label(cell: RobotCell) -> str:
    """How the workbench names a robot's cell (its `label`, else its type)."""
    return str(getattr(cell, "label", "") or type(cell).__name__)


def _clearance_fields(clearance: Any) -> dict[str, Any]:
    """The snapshot's clearance fields from the cell's monitor; NaN on a cell without one."""
    if clearance is None:
        nan2 = (float("nan"), float("nan"))
        return {"clearance_now_mm": nan2, "clearance_min_mm": nan2, "clearance_margin_mm": 0.0}
    return {
        "clearance_now_mm": arm_clearances(clearance.now_m * 1e3),
        "clearance_min_mm": arm_clearances(clearance.min_m * 1e3),
        "clearance_margin_mm": clearance.margin_m * 1e3,
    }


def _write_results(session: Session, preset_name: str, out: Path) -> tuple[dict[str, Any], str]:
    """metrics.json, telemetry.csv and the report of a finished run (worker thread; reads only)."""
    m = compute_metrics(session, preset_name=preset_name)
    return m, str(write_results(session, m, out))


def _burr_view(cell: Any, last: BurrView | None = None) -> BurrView | None:
    """The cell's burr map as a `BurrView` (None without a cutting process); the static arrays
    of `last` are shared, only the heights are copied (loop thread)."""
    process = getattr(cell, "process", None)
    if process is None:
        return None
    burr = process.burr
    h = np.array(burr.height_m)
    h.setflags(write=False)
    if last is not None:
        if np.array_equal(h, last.height_m):
            return last
        return BurrView(last.points_m, last.normals, last.initial_m, h)
    arrays = [np.array(a) for a in (burr.points_m, burr.normals, burr.initial_m)]
    for a in arrays:
        a.setflags(write=False)
    return BurrView(*arrays, h)
