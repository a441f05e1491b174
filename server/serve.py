"""`duet serve`: the live session, the browser workbench and (when present) the HTTP API.

The workbench (`web_panels`) must not import MuJoCo, so it talks to the session through
`web_panels.session_port.SessionPort`; `LiveSessionPort` here adapts `LiveSession` to it.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from server.bind import is_loopback
from server.cell.geometry import GeomInfo
from server.cell.robot_cell import RobotCell
from server.session.calibration_runner import CalibrationRunner
from server.session.identification_runner import IdentificationRunner
from server.session.live import (
    Jog,
    LiveSession,
    LoadPreset,
    MoveToStart,
    Pause,
    Reset,
    Run,
    SetWeights,
    Snapshot,
    StepOnce,
    Stop,
)
from server.sweep.cluster import cores
from server.sweep.port import WorkbenchSweeps
from server.sweep.service import SweepService
from task_library.schema import Preset
from task_library.storage import PresetError, base_dir_of, live_results_dir, load, locate

EXIT_OK, EXIT_INVALID = 0, 2
DEFAULT_PRESETS = ("ring_3d_dual", "disc_single")  # the first that exists


class LiveSessionPort:
    """`SessionPort` over a `LiveSession`: methods become immutable commands on its queue."""

    def __init__(self, live: LiveSession, base_dir: Path | None = None) -> None:
        self.live = live
        self._base_dir = base_dir
        self._lock = threading.Lock()

    @property
    def preset(self) -> Preset:
        return self.live.preset

    @property
    def base_dir(self) -> Path | None:
        return self._base_dir

    def snapshot(self) -> Snapshot:
        return self.live.snapshot()

    def geometry(self) -> tuple[int, Sequence[GeomInfo]]:
        return self.live.geometry()

    def run(self) -> None:
        self.live.submit(Run())

    def pause(self) -> None:
        self.live.submit(Pause())

    def stop(self) -> None:
        self.live.submit(Stop())

    def reset(self) -> None:
        self.live.submit(Reset())

    def step(self, ticks: int) -> None:
        self.live.submit(StepOnce(int(ticks)))

    def set_weights(self, tool_arm_weight: float, part_arm_weight: float) -> None:
        self.live.submit(SetWeights(float(tool_arm_weight), float(part_arm_weight)))

    def jog(self, translation_m, rotation_rad, frame: str) -> None:
        self.live.submit(Jog(tuple(translation_m), tuple(rotation_rad), frame))  # type: ignore[arg-type]

    def move_to_start(self) -> None:
        self.live.submit(MoveToStart())

    def check(self, preset: Preset, base_dir: Path | None) -> None:
        self.live.check(preset, base_dir)

    def load(self, preset: Preset, base_dir: Path | None) -> None:
        with self._lock:
            self._base_dir = base_dir
            self.live.submit(LoadPreset(preset, base_dir))


def default_preset_name() -> str:
    for name in DEFAULT_PRESETS:
        try:
            locate(name)
            return name
        except PresetError:
            continue
    return DEFAULT_PRESETS[-1]


def load_preset(name: str) -> tuple[Preset, Path | None]:
    """A preset and the folder its relative mesh paths resolve against (its own folder for a
    user preset or a file: a user preset names an uploaded mesh as `uploads/<file>`)."""
    path, source = locate(name)
    return load(name), base_dir_of(path, source)


def start_workbench(
    preset_name: str | None = None,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    speed: float = 1.0,
    out_root: Path | None = None,
    verbose: bool = False,
    token: str | None = None,
    cell: RobotCell | None = None,
) -> tuple[Any, LiveSession]:
    """Start a live session and its workbench; returns (workbench, session). Caller closes both
    (`workbench.close()` then `session.close()`). `cell`: a robot's cell every task runs on
    (None: each preset's simulated cell)."""
    from server.session.warmup import compile_hot_path
    from web_panels.workbench import Workbench

    preset, base = load_preset(preset_name or default_preset_name())
    compile_hot_path()  # the kernels loaded now, not in the live loop at the operator's first Run
    # under the user data folder, never the working directory (a checkout, under `make run`)
    out_root = Path(out_root) if out_root is not None else live_results_dir()
    live = LiveSession(preset, base_dir=base, out_root=out_root, speed=speed, cell=cell)
    live.start()
    try:
        wb = Workbench(
            LiveSessionPort(live, base),
            host=host,
            port=port,
            verbose=verbose,
            calibration=CalibrationRunner(speed=speed),  # paced like the live session
            identification=IdentificationRunner(speed=speed),
            token=token,
            # one core stays with the live session's loop
            sweeps=WorkbenchSweeps(
                SweepService(out_root / "sweeps", workers=max(1, cores() - 1), write_runs=True)
            ),
        )
    except BaseException:
        live.close()
        raise
    return wb, live


def _start_api(host: str, port: int, token: str | None, data_dir: Path | None) -> Any:
    from server.api.server import start_api_background

    try:
        handle = start_api_background(host, port, token, data_dir)
    except (OSError, RuntimeError, ValueError) as e:  # port in use, data folder busy, no token
        print(f"error: the HTTP API did not start ({e}); workbench only", file=sys.stderr)
        return None
    print(f"API:       {handle.url}  (docs {handle.url}/docs)")
    return handle


def serve(args: argparse.Namespace) -> int:
    from server.api.options import TokenError, resolve_token

    host, port = args.host, int(args.port)
    try:
        token = resolve_token(getattr(args, "token", None), getattr(args, "token_file", None))
    except TokenError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_INVALID
    if not is_loopback(host) and not token:
        print(
            f"error: refusing to listen on {host} (not loopback) without a token: anyone on the "
            "network could drive the robots. Pass --token-file FILE (or set $DUET_API_TOKEN), "
            "or use --host 127.0.0.1 and reach it through an SSH tunnel.",
            file=sys.stderr,
        )
        return EXIT_INVALID
    cell = None
    if getattr(args, "cell", "sim") == "ros2":
        try:
            cell = _robot_cell(getattr(args, "cell_file", None))
        except ValueError as e:  # a bad cell file, joints or wrench not as it says
            print(f"error: {e}", file=sys.stderr)
            return EXIT_INVALID
    print(
        "loading the compiled control kernels (compiled once per version of the code, ~1–2 min) …",
        flush=True,
    )
    try:
        wb, live = start_workbench(
            args.preset,
            host=host,
            port=port,
            speed=float(getattr(args, "speed", 1.0) or 1.0),
            token=token,
            cell=cell,
        )
    except PresetError as e:
        if cell is not None:
            cell.close()
        print(f"error: {e}", file=sys.stderr)
        return EXIT_INVALID
    except OSError as e:  # port in use, cannot bind
        print(f"error: cannot serve on {host}:{port}: {e}", file=sys.stderr)
        return EXIT_INVALID
    door = "; open it once as URL/?token=TOKEN" if token else ""
    print(f"workbench: {wb.url}  (preset {live.preset.name}{door}; Ctrl-C stops)")
    api = None
    try:
        api_port = getattr(args, "api_port", None)
        if api_port:
            api = _start_api(host, int(api_port), token, None)  # the `duet api` data folder
        threading.Event().wait()
    except KeyboardInterrupt:
        print("\nstopping")
    finally:
        if api is not None:
            api.stop()
        wb.close()
        live.close()
        if cell is not None:
            cell.close()  # zeros published: the robot's controller holds the last command
    return EXIT_OK


def _robot_cell(cell_file: str | None) -> RobotCell:
    """The ROS 2 cell of `duet serve --cell ros2` (the shipped file for Duet's own plant when
    no file is given), connected: its joints found and its wrench's frame checked."""
    from server.ros2.cell_file import load_cell_file
    from server.ros2.ros2_cell import Ros2Cell

    cfg = load_cell_file(cell_file)
    print(f"connecting to the cell over ROS 2 ({cell_file or 'Duet plant cell file'}) …")
    return Ros2Cell(cfg)
