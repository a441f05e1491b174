"""Checking a run request as `duet run` checks its arguments, before anything is queued."""

from __future__ import annotations

from pathlib import Path
from typing import Any

# Imported up front (trimesh, ~0.5 s) rather than at the first run request: under load that first
# import took 8 s, with 50 polling clients holding the GIL.
from scenes.workpieces import WORKPIECES, WorkpieceError, check_params
from server.api.models import RunRequest
from task_library.overrides import apply_overrides
from task_library.schema import Preset
from task_library.storage import (
    PresetError,
    check_name,
    locate,
    parse_toml,
    read_file,
    user_dir,
    validate,
)

MESH_SUFFIXES = (".stl", ".obj", ".glb")


def check_workpiece(preset: Preset) -> str | None:
    """Only built-in workpieces with parameters in range, or meshes inside the user preset folder:
    an API client must not make the server read arbitrary files or build a gigabyte part. The same
    rule for every door that stores or runs a preset (POST /runs, PUT /presets). Returns the base
    folder for mesh paths."""
    name = preset.cell.workpiece
    if name in WORKPIECES:
        try:
            check_params(name, dict(preset.cell.workpiece_params))
        except WorkpieceError as e:
            raise PresetError(f"cell.workpiece_params: {e} (workpiece {name!r})") from None
        return None
    path = Path(name)
    if path.suffix.lower() in MESH_SUFFIXES:
        base = user_dir().resolve()
        full = (base / path).resolve()
        if path.is_absolute() or not full.is_relative_to(base) or not full.is_file():
            raise PresetError(
                f"cell.workpiece: mesh {name!r} not found; over the API a mesh must be a path "
                "relative to the user preset folder, inside it"
            )
        return str(base)
    raise PresetError(
        f"cell.workpiece: unknown workpiece {name!r}; built-in: {', '.join(sorted(WORKPIECES))} "
        f"(or a {'/'.join(MESH_SUFFIXES)} mesh in the user preset folder)"
    )


def prepare_run(req: RunRequest) -> tuple[Preset, str, dict[str, Any]]:
    """Validate a run request as `duet run` would; returns (preset, source, spec as given)."""
    if (req.preset is None) == (req.spec is None):
        raise PresetError("give exactly one of 'preset' (a stored preset's name) or 'spec'")
    try:
        if req.preset is not None:
            path, _ = locate(check_name(req.preset))
            read_file(path)  # size limit and validation, with the file's own error messages
            source, spec = "preset", parse_toml(path.read_text(encoding="utf-8"))
        else:
            source, spec = "spec", req.spec or {}
        preset = validate(spec, source="spec")
        if req.overrides:
            preset = apply_overrides(preset, req.overrides)
    except PresetError:
        raise
    except (ValueError, TypeError, RecursionError) as e:  # e.g. an index with 5000 digits
        raise PresetError(f"overrides: {type(e).__name__}: {e}") from None
    return preset, source, spec
