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

from scenes.mesh_import import (
    DEFAULT_HANG_GUARD_S,
    DEFAULT_WORK,
    MAX_HULLS_RANGE,
    RESOLUTION_RANGE,
    SUPPORTED_SUFFIXES,
    DecompositionWork,
    MeshImportError,
    load_mesh_workpiece,
)
from scenes.workpiece import Workpiece, copy_workpiece
from scenes.workpieces import WORKPIECES, UnknownWorkpieceError, WorkpieceError, build_workpiece

# A mesh file's parameters. A non-extrusion's convex decomposition is bounded by work:
# `decomposition_resolution` (voxels) and `decomposition_max_hulls` (1: the convex hull) fix its
# result, the same on any machine. `decomposition_budget_s` is only its wall-clock hang guard:
# past it the part fails to load with an error (it never changes the model).
MESH_PARAMS = ("decomposition_budget_s", "decomposition_max_hulls", "decomposition_resolution")
DEFAULT_DECOMPOSITION_BUDGET_S = DEFAULT_HANG_GUARD_S
MAX_DECOMPOSITION_BUDGET_S = 3600.0


def mesh_path(name: str, base_dir: Path | None) -> Path:
    p = Path(name)
    return p if p.is_absolute() or base_dir is None else base_dir / p


def is_mesh_name(name: str) -> bool:
    return Path(name).suffix.lower() in SUPPORTED_SUFFIXES


@functools.lru_cache(maxsize=8)
def _mesh(
    path: Path, mtime: float, scale: float, budget_s: float, work: DecompositionWork
) -> Workpiece:
    del mtime  # part of the cache key: a re-uploaded file is read again
    return load_mesh_workpiece(path, scale=scale, time_budget_s=budget_s, work=work)


def _mesh_params(params: Mapping[str, Any]) -> tuple[float, DecompositionWork]:
    """(hang guard [s], decomposition work) of a mesh file's `workpiece_params`."""
    unknown = sorted(set(params) - set(MESH_PARAMS))
    if unknown:
        raise WorkpieceError(
            f"cell.workpiece_params: {', '.join(unknown)} not accepted for a mesh file; "
            f"accepted: {', '.join(MESH_PARAMS)}"
        )
    budget = float(params.get("decomposition_budget_s", DEFAULT_DECOMPOSITION_BUDGET_S))
    if not 0.0 < budget <= MAX_DECOMPOSITION_BUDGET_S:
        raise WorkpieceError(
            "cell.workpiece_params.decomposition_budget_s (the decomposition's hang guard) must "
            f"be in (0, {MAX_DECOMPOSITION_BUDGET_S:g}] s, got {budget}"
        )
    ints = {}
    for key, (lo, hi), default in (
        ("decomposition_resolution", RESOLUTION_RANGE, DEFAULT_WORK.resolution),
        ("decomposition_max_hulls", MAX_HULLS_RANGE, DEFAULT_WORK.max_hulls),
    ):
        value = params.get(key, default)
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not float(value).is_integer()
            or not lo <= value <= hi
        ):
            raise WorkpieceError(
                f"cell.workpiece_params.{key} must be an integer in [{lo}, {hi}], got {value!r}"
            )
        ints[key] = int(value)
    work = DEFAULT_WORK._replace(
        resolution=ints["decomposition_resolution"], max_hulls=ints["decomposition_max_hulls"]
    )
    return budget, work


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
    budget, work = _mesh_params(params)
    path = mesh_path(name, base_dir)
    try:
        mtime = path.stat().st_mtime if path.exists() else 0.0
        wp = copy_workpiece(_mesh(path, mtime, mesh_scale, budget, work))  # callers may edit theirs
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
