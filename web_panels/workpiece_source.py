"""The workpiece a preset names, as trimesh data for drawing and picking: the session's own rule
(`scenes.resolve`), which is MuJoCo-free."""

from __future__ import annotations

from pathlib import Path

from scenes.mesh_import import MAX_FILE_BYTES, SUPPORTED_SUFFIXES
from scenes.resolve import mesh_path, resolve_cell_workpiece
from scenes.workpiece import Workpiece
from scenes.workpieces import WORKPIECES, WorkpieceError
from task_library.schema import Preset

__all__ = [
    "MAX_FILE_BYTES",
    "SUPPORTED_SUFFIXES",
    "WORKPIECES",
    "WorkpieceError",
    "mesh_path",
    "resolve",
]


def resolve(preset: Preset, base_dir: Path | None = None) -> Workpiece:
    """Raises WorkpieceError (MeshImportError for files) with the reason."""
    return resolve_cell_workpiece(preset.cell, base_dir)
