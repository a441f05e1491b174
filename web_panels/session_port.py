"""What the workbench needs from the live session, as a protocol.

The live session's module imports MuJoCo and this layer must not; so the workbench is handed an
object with these methods (`server.serve` adapts `LiveSession` to it). What they return are the
plain data types of `server.session.views` and `server.cell.geometry`, which pull in no MuJoCo.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

from server.cell.geometry import GeomInfo
from server.session.views import CalibrationView, IdentificationView, Snapshot
from task_library.schema import Preset


class SessionPort(Protocol):
    @property
    def preset(self) -> Preset: ...

    @property
    def base_dir(self) -> Path | None: ...

    def snapshot(self) -> Snapshot: ...

    def geometry(self) -> tuple[int, Sequence[GeomInfo]]: ...

    def run(self) -> None: ...

    def pause(self) -> None: ...

    def stop(self) -> None: ...

    def reset(self) -> None: ...

    def step(self, ticks: int) -> None: ...

    def set_weights(self, tool_arm_weight: float, part_arm_weight: float) -> None: ...

    def load(self, preset: Preset, base_dir: Path | None) -> None: ...

    def jog(
        self,
        translation_m: tuple[float, float, float],
        rotation_rad: tuple[float, float, float],
        frame: str,
    ) -> None:
        """Step the loaded tool point in the tool frame or the world (idle only)."""
        ...

    def move_to_start(self) -> None:
        """A robot's cell: move the arms to the loaded task's start at a safe speed."""
        ...

    def check(self, preset: Preset, base_dir: Path | None) -> None:
        """Check `preset` before Run without loading it (the result arrives in a snapshot)."""
        ...


class CalibrationPort(Protocol):
    """A base calibration run beside the live session (`server.session.calibration_runner`).

    `start` returns at once (the routine runs on its own thread, on its own simulated cell);
    `view()` is an immutable `CalibrationView` (state, progress, body poses, touches, result
    summary); `geometry()` the routine's cell as plain geoms, versioned like the session's."""

    def start(
        self, settings: list[str], poses: int | None = None, touches_per_pose: int | None = None
    ) -> None: ...

    def view(self) -> CalibrationView: ...

    def geometry(self) -> tuple[int, Sequence[GeomInfo]]: ...

    def accept(self) -> str: ...

    def reject(self) -> None: ...

    def close(self) -> None: ...


class IdentificationPort(Protocol):
    """A payload identification beside the live session
    (`server.session.identification_runner`); like `CalibrationPort`. `start` identifies the
    cell of `preset` with `settings` (`key=value`) applied."""

    def start(self, preset: Preset, base_dir: Path | None, settings: list[str] = ...) -> None: ...

    def view(self) -> IdentificationView: ...

    def geometry(self) -> tuple[int, Sequence[GeomInfo]]: ...

    def accept(self) -> str: ...

    def reject(self) -> None: ...

    def close(self) -> None: ...
