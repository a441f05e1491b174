"""The one rule from a cell's `workpiece` field to a `Workpiece`, for the session and the panels.

`cell.workpiece` is a built-in generator's name (its `workpiece_params` are the generator's) or a
mesh file (STL/OBJ/GLB), relative to the preset's folder unless absolute, whose coordinates are
multiplied by `mesh_scale` into metres; a mesh's seam may come from a section plane. MuJoCo-free,
so the browser panels draw and pick exactly the part the controller runs on. Errors are
`WorkpieceError`s whose message names the field at fault and what is allowed.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from scenes.mesh_import import SUPPORTED_SUFFIXES, MeshImportError, load_mesh_workpiece
from scenes.workpiece import Workpiece
from scenes.workpieces import (
    WORKPIECES,
    UnknownWorkpieceError,
    WorkpieceError,
    _copy_workpiece,
    build_workpiece,
)

# A mesh file's parameters: `decomposition_budget_s` bounds a non-extrusion's convex decomposition
# (past it, the convex hull stands in, with its measured error).
MESH_PARAMS = ("decomposition_budget_s",)
DEFAULT_DECOMPOSITION_BUDGET_S = 10.0
MAX_DECOMPOSITION_BUDGET_S = 600.0


def mesh_path(name: str, base_dir: Path | None) -> Path:
    p = Path(name)
    return p if p.is_absolute() or base_dir is None else base_dir / p


def is_mesh_name(name: str) -> bool:
    return Path(name).suffix.lower() in SUPPORTED_SUFFIXES


@functools.lru_cache(maxsize=8)
def _mesh(path: Path, mtime: float, scale: float, budget_s: float) -> Workpiece:
    del mtime  # part of the cache key: a re-uploaded file is read again
    return load_mesh_workpiece(path, scale=scale, time_budget_s=budget_s)


def _budget_s(params: Mapping[str, Any]) -> float:
    unknown = sorted(set(params) - set(MESH_PARAMS))
    if unknown:
        raise WorkpieceError(
            f"cell.workpiece_params: {', '.join(unknown)} not accepted for a mesh file; "
            f"accepted: {', '.join(MESH_PARAMS)}"
        )
    budget = float(params.get("decomposition_budget_s", DEFAULT_DECOMPOSITION_BUDGET_S))
    if not 0.0 < budget <= MAX_DECOMPOSITION_BUDGET_S:
        raise WorkpieceError(
            "cell.workpiece_params.decomposition_budget_s must be in "
            f"(0, {MAX_DECOMPOSITION_BUDGET_S:g}] s, got {budget}"
        )
    return budget


def resolve_workpiece(
    name: str,
    params: Mapping[str, Any],
    *,
    mesh_scale: float = 1.0,
    seam_plane: tuple[Any, Any] | None = None,
    base_dir: Path | None = None,
) -> Workpiece:
    """The part `cell.workpiece = name` names. seam_plane: (point [m], normal) of the plane whose
    section of a mesh is its seam (metrics only), or None."""
    if name in WORKPIECES:
        try:
            return build_workpiece(name, **params)
        except (TypeError, WorkpieceError) as e:
            raise WorkpieceError(f"cell.workpiece_params: {e} (workpiece {name!r})") from None
    if not is_mesh_name(name):
        try:
            build_workpiece(name)  # raises, naming the built-in workpieces
        except UnknownWorkpieceError as e:
            raise WorkpieceError(f"cell.workpiece: {e}") from None
        raise WorkpieceError(f"cell.workpiece: unknown workpiece {name!r}")  # pragma: no cover
    budget = _budget_s(params)
    path = mesh_path(name, base_dir)
    try:
        mtime = path.stat().st_mtime if path.exists() else 0.0
        wp = _copy_workpiece(_mesh(path, mtime, mesh_scale, budget))  # callers may edit theirs
    except MeshImportError as e:
        raise WorkpieceError(f"cell.workpiece: {e}") from None
    if seam_plane is None:
        return wp
    from scenes.mesh_seam import with_section_seam

    point_m, normal = seam_plane
    try:
        return with_section_seam(wp, np.asarray(point_m, float), np.asarray(normal, float))
    except WorkpieceError as e:
        raise WorkpieceError(f"cell.seam_plane: {e}") from None


def resolve_cell_workpiece(cell: Any, base_dir: Path | None = None) -> Workpiece:
    """The part of a preset's `cell` (its `workpiece`, `workpiece_params`, `mesh_scale` and
    `seam_plane` with `point_mm` and `normal`)."""
    plane = cell.seam_plane
    return resolve_workpiece(
        cell.workpiece,
        cell.workpiece_params,
        mesh_scale=cell.mesh_scale,
        seam_plane=None if plane is None else (np.array(plane.point_mm) / 1000.0, plane.normal),
        base_dir=base_dir,
    )
