"""The workpiece a preset names, as trimesh data for drawing and picking.

Mirrors how the session resolves `cell.workpiece` (built-in name, or a mesh path relative to the
preset's folder) without importing the session, which pulls in MuJoCo.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from scenes.mesh_import import MAX_FILE_BYTES, SUPPORTED_SUFFIXES, load_mesh_workpiece
from scenes.mesh_seam import with_section_seam
from scenes.workpiece import Workpiece
from scenes.workpieces import WORKPIECES, WorkpieceError, build_workpiece
from task_library.schema import Preset

__all__ = ["MAX_FILE_BYTES", "SUPPORTED_SUFFIXES", "WORKPIECES", "WorkpieceError", "resolve"]


def mesh_path(name: str, base_dir: Path | None) -> Path:
    p = Path(name)
    return p if p.is_absolute() or base_dir is None else base_dir / p


@functools.lru_cache(maxsize=8)
def _mesh(path: Path, mtime: float, scale: float) -> Workpiece:
    del mtime  # part of the cache key: a re-uploaded file is read again
    return load_mesh_workpiece(path, scale=scale)


def resolve(preset: Preset, base_dir: Path | None = None) -> Workpiece:
    """Raises WorkpieceError (MeshImportError for files) with the reason."""
    name = preset.cell.workpiece
    if name in WORKPIECES:
        return build_workpiece(name, **preset.cell.workpiece_params)
    path = mesh_path(name, base_dir)
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise WorkpieceError(f"cell.workpiece: unknown workpiece {name!r}")
    wp = _mesh(path, path.stat().st_mtime if path.exists() else 0.0, preset.cell.mesh_scale)
    plane = preset.cell.seam_plane
    if plane is None:
        return wp
    return with_section_seam(wp, np.array(plane.point_mm) / 1000.0, np.array(plane.normal))
