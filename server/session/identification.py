"""`duet identify`: the tool arm takes static poses in free air, the payload is fitted from them.

The routine drives the tool arm's wrist (A4–A6) through `POSES_DEG` with joint-velocity commands,
lets each pose settle, averages the raw F/T reading and fits mass, centre of mass and sensor
offset by least squares (`server/control/payload.py`). The rotation of the sensor comes from the
controller's own kinematics on the measured joint angles, as on a real cell. An accepted result is
stored per cell and tool (`payload_identification.json` next to the base calibration) and from
then on every run of that cell uses it for gravity compensation and tare.

A simulated cell with no accepted identification is identified before its first run, and that
result is stored too (`payload_before_runs.json`, beside it), per cell and tool *and* everything
the identification's outcome depends on (`run_payload_key`: the cell's settings, the workpiece's
geometry, the controller's layout, the sources of the routine and the plant, the MuJoCo and
pinocchio versions), so that a later `duet run` of the same cell reuses it instead of repeating
the routine: the routine is deterministic per seed, so the reused payload is bit for bit the one
a fresh identification would give, and so are the run's figures. `duet run --identify` redoes it.

`plant_payload` reads the plant's payload from the MuJoCo model, for tests and the report only;
on a cell that is no simulator (a robot) the result has no truth to compare with.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import mujoco
import numpy as np

from scenes.arms import TOOLS
from scenes.errors import DuetError
from scenes.workpiece import Workpiece
from server.cell.mujoco_cell import MujocoCell
from server.cell.robot_cell import RobotCell
from server.control.kinematics import DualArmModel
from server.control.payload import PayloadEstimate, identify_payload
from server.session.calibration_store import cell_key
from server.session.json_store import config_dir, read_cells, write_cell
from server.session.routine import CellRoutine
from task_library.schema import CellSpec, Preset

# tool-arm wrist offsets from home (A4, A5, A6) [deg]: gravity turned about all three sensor axes
POSES_DEG = (
    (0.0, 0.0, 0.0),
    (0.0, -45.0, 0.0),
    (0.0, -45.0, 90.0),
    (60.0, -30.0, -90.0),
    (-60.0, 30.0, 45.0),
    (90.0, -60.0, 0.0),
)
_MOVE_GAIN_PER_S = 12.0  # joint-space P gain of the moves between poses (servo ~150 rad/s)
_MOVE_VMAX_RAD_S = 2.0
_SETTLE_S = 0.25  # the compliance rings at ~15 Hz with ζ = 0.7: settled well within this
_AVERAGE_S = 0.2
FILE_NAME = "payload_identification.json"
RUN_FILE_NAME = "payload_before_runs.json"  # the identifications made before runs, reused
RUN_STORE_KEEP = 64  # cells whose identification is kept (a sweep of the cell adds one each)


class IdentificationError(DuetError, RuntimeError):
    """The routine could not finish (collision, unreachable pose, ill-conditioned fit)."""


# an identification this uncertain (1σ) cannot be accepted: the bounds `duet identify` is held to
MAX_MASS_SIGMA_FRACTION = 0.02
MAX_COM_SIGMA_M = 0.002


@dataclass
class IdentificationResult:
    """A fitted payload, pending the operator's decision (`accept` stores it for `key`)."""

    estimate: PayloadEstimate
    poses_deg: tuple[tuple[float, float, float], ...]
    truth_mass_kg: float | None  # the plant's payload; None on a cell without truth (a robot)
    truth_com_in_sensor_m: np.ndarray | None
    key: str = ""  # the store's key: cell and tool
    catalogue: tuple[float, np.ndarray] | None = None  # what the controller knows without it
    status: Literal["pending", "accepted", "rejected"] = "pending"

    @property
    def acceptable(self) -> bool:
        e = self.estimate
        return (
            e.mass_sigma_kg <= MAX_MASS_SIGMA_FRACTION * e.mass_kg
            and float(np.max(e.com_sigma_m)) <= MAX_COM_SIGMA_M
        )

    def accept(self) -> None:
        """Store as this cell's payload: every later run's controller uses it."""
        if self.status != "pending":
            raise IdentificationError(f"this identification was already {self.status}")
        if not self.acceptable:
            raise IdentificationError(
                "the fit is too uncertain to accept (1σ above 2 % of the mass or 2 mm of the "
                "centre of mass): the previous identification is kept"
            )
        save_identification(self.key, self)
        self.status = "accepted"

    def reject(self) -> None:
        if self.status != "pending":
            raise IdentificationError(f"this identification was already {self.status}")
        self.status = "rejected"

    def summary(self) -> dict[str, Any]:
        """`to_json` plus the decision, for a viewer."""
        out = self.to_json()
        out.update(cell=self.key, acceptable=self.acceptable, status=self.status)
        if self.catalogue is not None:
            out["catalogue"] = {
                "mass_kg": self.catalogue[0],
                "com_in_sensor_mm": (np.asarray(self.catalogue[1]) * 1e3).tolist(),
            }
        return out

    def to_json(self) -> dict[str, Any]:
        e = self.estimate
        return {
            "mass_kg": e.mass_kg,
            "mass_sigma_kg": e.mass_sigma_kg,
            "com_in_sensor_mm": (e.com_in_sensor_m * 1e3).tolist(),
            "com_sigma_mm": (e.com_sigma_m * 1e3).tolist(),
            "sensor_offset": e.bias_wrench.tolist(),
            "sensor_offset_sigma": e.bias_sigma.tolist(),
            "residual_rms_n": e.residual_rms_n,
            "residual_rms_nm": e.residual_rms_nm,
            "residuals_per_pose": e.residuals.tolist(),
            "condition": e.condition,
            "poses_deg": [list(p) for p in self.poses_deg],
            "truth": None
            if self.truth_mass_kg is None or self.truth_com_in_sensor_m is None
            else {
                "mass_kg": self.truth_mass_kg,
                "com_in_sensor_mm": (self.truth_com_in_sensor_m * 1e3).tolist(),
                "mass_error_fraction": (e.mass_kg - self.truth_mass_kg) / self.truth_mass_kg,
                "com_error_mm": float(
                    np.linalg.norm(e.com_in_sensor_m - self.truth_com_in_sensor_m) * 1e3
                ),
            },
        }


@dataclass(frozen=True)
class StaticPoseEvent:
    """One static pose measured: the wrist offsets and the averaged raw F/T reading."""

    pose_index: int
    pose_deg: tuple[float, float, float]
    wrench_sensor: np.ndarray  # (6,) [N, N·m], raw (offset and weight included)
    sim_time_s: float
    kind: Literal["pose"] = "pose"


@dataclass(frozen=True)
class IdentificationResultEvent:
    result: IdentificationResult
    kind: Literal["result"] = "result"


def plant_payload(cell: MujocoCell) -> tuple[float, np.ndarray]:
    """Simulation truth: mass beyond the measuring plane and its centre of mass in the sensor
    frame at zero compliance deflection."""
    m = cell.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.qpos[cell._compliance_qadr] = 0.0
    mujoco.mj_forward(m, d)
    b = m.body("tool_arm/compliance").id
    site = m.site("tool_arm/ft_site").id
    R = d.site_xmat[site].reshape(3, 3)
    com = R.T @ (d.subtree_com[b] - d.site_xpos[site])
    return float(m.body_subtreemass[b]), com


class IdentificationRoutine(CellRoutine):
    """One identification on a cell built from the preset's `cell` settings (its own MuJoCo
    cell), or on the caller's `cell` (a robot's driver: any `RobotCell`). `workpiece`: the one
    already resolved for the run; otherwise resolved as `duet run` does, a mesh path against
    `base_dir` (the preset's folder).

        routine = IdentificationRoutine(preset)
        for event in routine.events():    # StaticPoseEvent per pose, then the result event
            ...
        routine.result.accept()           # stored for this cell and tool
    """

    collision_error = IdentificationError

    def __init__(
        self,
        preset: Preset,
        *,
        base_dir: Path | None = None,
        workpiece: Workpiece | None = None,
        poses_deg=POSES_DEG,
        on_tick: Callable[[], None] | None = None,
        cell: RobotCell | None = None,
    ) -> None:
        from server.session.plant_config import cell_config, controller_model, resolve_workpiece

        if workpiece is None:
            workpiece = resolve_workpiece(preset, base_dir)
        config = cell_config(preset, workpiece)
        super().__init__(MujocoCell(config) if cell is None else cell, on_tick)
        self.preset = preset
        self.poses_deg = tuple(tuple(float(x) for x in p) for p in poses_deg)
        self.kin: DualArmModel = controller_model(preset, config)
        self.q_home = self.kin.home()
        self.cell.reset(self.q_home)
        self.result: IdentificationResult | None = None

    def events(self) -> Iterator[StaticPoseEvent | IdentificationResultEvent]:
        rotations, wrenches = [], []
        n = len(self.poses_deg)
        for k, pose in enumerate(self.poses_deg):
            self.doing = f"pose {k + 1}/{n} {pose}"
            target = self.q_home.copy()
            target[3:6] += np.deg2rad(pose)
            self._move_to(target)
            readings = self._hold(_AVERAGE_S)
            self.kin.update(np.mean([r.q_rad for r in readings], axis=0))
            rotations.append(self.kin.rotation("tool_arm/ft_site").copy())  # a pinocchio view
            wrenches.append(np.mean([r.wrench_sensor for r in readings], axis=0))
            yield StaticPoseEvent(k, pose, wrenches[-1], readings[-1].time_s)
        self.doing = "the fit"
        est = identify_payload(rotations, wrenches)
        m_true, c_true = (
            plant_payload(self.cell) if isinstance(self.cell, MujocoCell) else (None, None)
        )
        self.result = IdentificationResult(
            est, self.poses_deg, m_true, c_true, store_key(self.preset),
            catalogue_payload(self.preset),
        )  # fmt: skip
        yield IdentificationResultEvent(self.result)

    def run(self) -> IdentificationResult:
        for _ in self.events():
            pass
        assert self.result is not None
        return self.result

    def _move_to(self, target: np.ndarray) -> None:
        for _ in range(round(6.0 / self.dt)):
            err = target - self.cell.read().q_rad
            if np.max(np.abs(err)) < 2e-3:
                break
            self._step(np.clip(_MOVE_GAIN_PER_S * err, -_MOVE_VMAX_RAD_S, _MOVE_VMAX_RAD_S))
        self._hold(_SETTLE_S)


def identify(
    preset: Preset,
    *,
    base_dir: Path | None = None,
    workpiece: Workpiece | None = None,
    poses_deg=POSES_DEG,
    cell: RobotCell | None = None,
) -> IdentificationResult:
    """The routine run to its end on the caller's thread (`duet identify`, before a run)."""
    return IdentificationRoutine(
        preset, base_dir=base_dir, workpiece=workpiece, poses_deg=poses_deg, cell=cell
    ).run()


# --- the store ---------------------------------------------------------------------------------
def store_key(preset: Preset | CellSpec) -> str:
    """A payload belongs to a cell's installation and its tool (not to its workpiece: the base
    calibration's sphere cell shares it with the runs of that cell)."""
    cell = preset.cell if isinstance(preset, Preset) else preset
    return f"{cell_key(cell)}/{cell.tool}"


def store_path() -> Path:
    return config_dir() / FILE_NAME


def load_identification(key: str, path: Path | None = None) -> dict[str, Any] | None:
    """The accepted identification of `key` (cell and tool), or None when there is none."""
    path = path or store_path()
    entry = read_cells(path, IdentificationError, "identification")["cells"].get(key)
    if entry is None:
        return None
    try:
        float(entry["mass_kg"])
        if len(entry["com_in_sensor_mm"]) != 3:
            raise ValueError("com_in_sensor_mm must hold 3 numbers")
        str(entry["accepted_at"])
        return entry
    except (ValueError, KeyError, TypeError) as e:
        raise IdentificationError(f"{path}: identification of {key!r} is invalid ({e})") from None


def save_identification(key: str, result: IdentificationResult, path: Path | None = None) -> None:
    """Store (replace) the identification of `key`; other entries are kept."""
    entry = result.to_json()
    entry["accepted_at"] = datetime.now(UTC).isoformat(timespec="seconds")
    write_cell(path or store_path(), key, entry, IdentificationError, "identification")


def catalogue_payload(preset: Preset | CellSpec) -> tuple[float, np.ndarray]:
    """The tool's catalogue data (what the controller knows without identification)."""
    cell = preset.cell if isinstance(preset, Preset) else preset
    tool = TOOLS[cell.tool]
    return tool.payload_mass_kg, tool.payload_com_in_sensor_m


def stored_payload(cell: CellSpec) -> tuple[tuple[float, np.ndarray], str] | None:
    """(mass, centre of mass in the sensor frame) of the accepted identification of this cell
    and tool, and where it comes from; None when none was accepted."""
    stored = load_identification(store_key(cell))
    if stored is None:
        return None
    com = np.array(stored["com_in_sensor_mm"], dtype=float) / 1000.0
    return (float(stored["mass_kg"]), com), f"identification accepted {stored['accepted_at']}"


# --- the identifications made before runs (simulated cells), reused by later runs ----------------
_SOURCES_FINGERPRINT: str | None = None


def _sources_fingerprint() -> str:
    """A hash of the sources the routine's outcome depends on: this module and every project
    module it imports, transitively (the plant, the scene, the fit, the controller's model)."""
    global _SOURCES_FINGERPRINT
    if _SOURCES_FINGERPRINT is None:
        from server.kernel_cache import project_imports, project_modules

        root = Path(__file__).resolve().parents[2]
        modules = project_modules(root)
        todo, seen = [Path(__file__).resolve()], set()
        while todo:
            path = todo.pop()
            if path not in seen:
                seen.add(path)
                todo += sorted(project_imports(root, path, modules) - seen)
        h = hashlib.sha1()
        for path in sorted(seen):
            h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
        _SOURCES_FINGERPRINT = h.hexdigest()[:16]
    return _SOURCES_FINGERPRINT


def _workpiece_fingerprint(workpiece: Workpiece) -> str:
    """The part's geometry as the plant collides with it (and its name and parameters)."""
    h = hashlib.sha1(workpiece.name.encode())
    h.update(json.dumps(workpiece.params, sort_keys=True, default=str).encode())
    for piece in workpiece.collision_pieces:
        h.update(np.ascontiguousarray(piece.vertices, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(piece.faces, dtype=np.int64).tobytes())
    return h.hexdigest()[:16]


def run_payload_key(preset: Preset, workpiece: Workpiece) -> str:
    """The key of a payload identified before a run: the cell and tool (`store_key`), then a
    hash of all that the routine's result depends on — the preset's whole `cell` settings
    (seed, model errors, sensor, servo), the workpiece's geometry, the controller's layout (a
    stored base calibration), the routine's and the plant's sources and the MuJoCo and
    pinocchio versions. Any change to one of them is a different key: identified afresh."""
    import pinocchio

    from server.session.installation import controller_layout

    layout, _ = controller_layout(preset.cell)
    h = hashlib.sha1(json.dumps(preset.cell.model_dump(mode="json"), sort_keys=True).encode())
    h.update(_workpiece_fingerprint(workpiece).encode())
    for base in (layout.tool_arm_base, layout.part_arm_base):
        h.update(np.ascontiguousarray(base.matrix(), dtype=np.float64).tobytes())
    h.update(f"{_sources_fingerprint()} mujoco {mujoco.__version__}".encode())
    h.update(f" pinocchio {pinocchio.__version__}".encode())
    return f"{store_key(preset)}#{h.hexdigest()[:16]}"


def run_store_path() -> Path:
    return config_dir() / RUN_FILE_NAME


def load_run_payload(
    key: str, path: Path | None = None
) -> tuple[tuple[float, np.ndarray], str] | None:
    """(mass, centre of mass in the sensor frame) identified before an earlier run under `key`
    (`run_payload_key`), exactly as it was identified, and when; None when there is none.
    Raises IdentificationError when the file or the entry cannot be read."""
    path = path or run_store_path()
    entry = read_cells(path, IdentificationError, "identification")["cells"].get(key)
    if entry is None:
        return None
    try:
        com = np.array([float(x) for x in entry["com_in_sensor_m"]], dtype=np.float64)
        if com.shape != (3,):
            raise ValueError("com_in_sensor_m must hold 3 numbers")
        return (float(entry["mass_kg"]), com), str(entry["identified_at"])
    except (ValueError, KeyError, TypeError) as e:
        raise IdentificationError(f"{path}: identification of {key!r} is invalid ({e})") from None


def save_run_payload(key: str, result: IdentificationResult, path: Path | None = None) -> None:
    """Store (replace) the payload identified before a run under `key`: mass and centre of
    mass at full precision (JSON floats round-trip exactly), plus the fit for people."""
    e = result.estimate
    entry = {
        "mass_kg": float(e.mass_kg),
        "com_in_sensor_m": [float(x) for x in e.com_in_sensor_m],
        "identified_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "fit": result.to_json(),
    }
    write_cell(
        path or run_store_path(), key, entry, IdentificationError, "identification",
        keep=RUN_STORE_KEEP,
    )  # fmt: skip
