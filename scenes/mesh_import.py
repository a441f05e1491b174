"""Import a user's mesh (STL / OBJ / GLB) as a workpiece, with convex collision pieces.

MuJoCo collides with the convex hull of every mesh geom, so a concave part must be split into
convex pieces first. An extrusion of a 2-D outline (constant cross-section along x, y or z: walls,
plates, profiles) is split exactly, into convex prisms over a partition of its outline
(`scenes.extrusion`). Any other concave mesh goes to V-HACD (vhacdx), in a child process that can be killed when it
overruns its time budget. Decompositions are cached on disk by content hash, so a part that was
loaded once loads again in well under a second.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import math
import os
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
import trimesh

from scenes.extrusion import find_extrusion, prism_pieces
from scenes.workpiece import Seam, Workpiece
from scenes.workpieces import WorkpieceError, _seam, convex_piece, measure_collision_error

log = logging.getLogger(__name__)

SUPPORTED_SUFFIXES = (".stl", ".obj", ".glb")
MAX_FILE_BYTES = 20 * 1024 * 1024
MAX_FACES = 200_000
# Larger than anything one ~1.4 m-reach arm can hold up to another; a part loaded from a file in
# millimetres without scale=1e-3 lands far beyond it, which is what this catches.
MAX_EXTENT_M = 2.0
MIN_EXTENT_M = 5e-3  # a 5 mm ball stylus cannot trace anything smaller
# volume ≥ (1 − this) × hull volume ⇒ treat as convex: one piece, no decomposition.
CONVEX_VOLUME_TOLERANCE = 1e-3

# V-HACD settings, measured on a 2-core machine (max error, time): on a wavy disc (r = 40 mm, ±6 mm
# waves) 64 hulls at 200k voxels give ~1.2 mm in ~1.3 s; 32 hulls give 1.2-2.1 mm depending on
# vertex order, 400k voxels double the time for nothing. findBestPlane takes an L-shaped bar from
# 20 pieces / 3.0 mm to 3 pieces / 1.3 mm.
VHACD_PARAMS: dict[str, int | float | bool | str] = {
    "maxConvexHulls": 64,
    "resolution": 200_000,
    "minimumVolumePercentErrorAllowed": 1.0,
    "maxNumVerticesPerCH": 64,
    "shrinkWrap": True,
    "findBestPlane": True,
}
# Bump when the cache layout or anything feeding the decomposition changes: old entries then miss.
_CACHE_FORMAT = 1

# Runs in a fresh interpreter that imports only numpy and vhacdx (fast start, nothing to inherit).
# vhacdx takes faces in VTK layout, [3, i, j, k, 3, ...]: given a plain (F, 3) array it silently
# reads a quarter of the triangles and returns hulls of a hollow shell.
_VHACD_CHILD = r"""
import json, sys
import numpy as np
import vhacdx

with np.load(sys.argv[1]) as data:
    vertices, faces = data["vertices"], data["faces"]
vtk = np.column_stack([np.full(len(faces), 3), faces]).ravel().astype(np.uint32)
hulls = vhacdx.compute_vhacd(vertices, vtk, **json.loads(sys.argv[3]))
np.savez(sys.argv[2], **{f"hull{k}": np.asarray(h[0], dtype=np.float64) for k, h in enumerate(hulls)})
"""


class MeshImportError(WorkpieceError):
    """The file cannot be used as a workpiece (unreadable, not closed, too big...)."""


class _DecompositionFailed(Exception):
    """V-HACD overran its budget or crashed; the caller falls back to the convex hull."""


def default_cache_dir() -> Path:
    return Path.home() / ".cache" / "duet" / "meshes"


def load_mesh_workpiece(
    path: str | os.PathLike[str],
    *,
    scale: float = 1.0,
    time_budget_s: float = 10.0,
    cache_dir: str | os.PathLike[str] | None = None,
) -> Workpiece:
    """Load a watertight STL / OBJ / GLB as a workpiece (no seam: it has no ground truth).

    scale:          multiplies the file's coordinates into metres (1e-3 for a file in mm)
    time_budget_s:  wall-clock limit for the convex decomposition
    cache_dir:      where decompositions are kept (default ~/.cache/duet/meshes)

    The part is moved into the workpiece frame: origin at the centre of its bounding box's lowest
    face, axes and +z kept from the file (so export it standing on its base).

    A convex mesh (volume within 0.1 % of its hull's) is one piece. An extrusion (see
    `scenes.extrusion.find_extrusion`) becomes exact convex prisms. Otherwise V-HACD splits it;
    when that overruns `time_budget_s` or crashes, the result falls back to the single convex hull,
    with its (large) error measured into `collision_error_max_m`, a warning logged, and the reason
    in `description`. A fallback is not cached, so a later load with more time retries.

    Raises MeshImportError for a file that is missing, of another type, over 20 MB or 200k faces,
    unparseable, empty, not watertight, or of implausible size for the cell.

    A seam for the metrics (never for the controller) may sit next to the file as
    `<stem>.seam.json`: {"points": [[x, y, z], …], "normals": [[…], …], "closed": bool}, points in
    the file's coordinates and units (multiplied by `scale` like the mesh), normals pointing out
    of the material.
    """
    path = Path(path)
    if not (math.isfinite(scale) and scale > 0.0):
        raise MeshImportError(f"scale must be a positive finite number, got {scale!r}")
    data = _read_checked(path)
    mesh = _parse(data, path)
    mesh.apply_scale(scale)
    _check_mesh(mesh, path.name)
    bounds = mesh.bounds
    shift = -np.array([*(0.5 * (bounds[0, :2] + bounds[1, :2])), bounds[0, 2]])
    mesh.apply_translation(shift)
    seam = _read_seam(path, scale, shift)

    hull = convex_piece(mesh.vertices)
    if hull is None:  # cannot happen for a watertight mesh with volume; guard anyway
        raise MeshImportError(f"{path.name}: the mesh is flat (no volume)")
    params = {"path": str(path), "scale": scale}
    if mesh.volume >= (1.0 - CONVEX_VOLUME_TOLERANCE) * hull.volume:
        err_max, err_median = measure_collision_error(mesh, (hull,))
        return _workpiece(path, mesh, (hull,), err_max, err_median, "convex: 1 piece", params, seam)

    ext = find_extrusion(mesh)
    if ext is not None:  # exact: prisms over a convex partition of the outline
        pieces = tuple(
            trimesh.Trimesh(p.vertices @ ext.R_mesh_ext.T, p.faces, process=False)
            for p in prism_pieces(ext.outline_xy_m, ext.z0_m, ext.z1_m, list(ext.holes_xy_m))
        )
        err_max, err_median = measure_collision_error(mesh, pieces)
        axis = "xyz"[int(np.argmax(np.abs(ext.R_mesh_ext[:, 2])))]
        holes = len(ext.holes_xy_m)
        with_holes = f" with {holes} hole{'s' if holes != 1 else ''}" if holes else ""
        note = f"extrusion along {axis}{with_holes}: {len(pieces)} exact convex prisms"
        return _workpiece(path, mesh, pieces, err_max, err_median, note, params, seam)

    key = hashlib.sha256(
        data + json.dumps([scale, _CACHE_FORMAT, VHACD_PARAMS], sort_keys=True).encode()
    ).hexdigest()
    cache_file = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / f"{key}.npz"
    cached = _cache_read(cache_file)
    if cached is not None:
        pieces, err_max, err_median = cached
        note = f"{len(pieces)} convex pieces (V-HACD, cached)"
        return _workpiece(path, mesh, pieces, err_max, err_median, note, params, seam)

    try:
        pieces = _decompose(mesh, time_budget_s)
    except _DecompositionFailed as exc:
        err_max, err_median = measure_collision_error(mesh, (hull,))
        note = f"convex hull fallback: {exc}; collision error up to {err_max * 1e3:.1f} mm"
        log.warning("%s: %s", path.name, note)
        return _workpiece(path, mesh, (hull,), err_max, err_median, note, params, seam)
    err_max, err_median = measure_collision_error(mesh, pieces)
    _cache_write(cache_file, pieces, err_max, err_median)
    note = f"{len(pieces)} convex pieces (V-HACD)"
    return _workpiece(path, mesh, pieces, err_max, err_median, note, params, seam)


def _workpiece(
    path: Path,
    mesh: trimesh.Trimesh,
    pieces: tuple[trimesh.Trimesh, ...],
    err_max: float,
    err_median: float,
    note: str,
    params: dict,
    seam: Seam | None = None,
) -> Workpiece:
    return Workpiece(
        name=path.stem,
        mesh=mesh,
        collision_pieces=pieces,
        collision_error_max_m=err_max,
        collision_error_median_m=err_median,
        seam=seam,
        description=f"imported from {path.name}: {note}",
        params=params,
    )


def seam_file(path: Path) -> Path:
    """Where an imported mesh's optional seam lives: `<stem>.seam.json` beside it."""
    return path.with_name(path.stem + ".seam.json")


def _read_seam(path: Path, scale: float, shift_m: np.ndarray) -> Seam | None:
    """The seam beside the mesh (see `load_mesh_workpiece`), moved like the mesh; or None."""
    f = seam_file(path)
    if not f.exists():
        return None
    try:
        data = json.loads(f.read_text(encoding="utf-8"))
        pts = np.asarray(data["points"], dtype=np.float64) * scale
        normals = np.asarray(data["normals"], dtype=np.float64)
        closed = bool(data.get("closed", False))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise MeshImportError(
            f"{f.name}: unreadable seam file ({type(exc).__name__}: {exc})"
        ) from None
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2 or normals.shape != pts.shape:
        raise MeshImportError(f"{f.name}: points and normals must be two (N ≥ 2, 3) lists")
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(normals))):
        raise MeshImportError(f"{f.name}: the seam has non-finite values")
    pts = pts + shift_m
    nxt = np.roll(pts, -1, axis=0) if closed else np.vstack([pts[1:], 2 * pts[-1] - pts[-2]])
    return _seam(pts, nxt - pts, normals, closed=closed)


def _read_checked(path: Path) -> bytes:
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise MeshImportError(
            f"{path.name}: unsupported file type {suffix or '(none)'!r}; "
            f"allowed: {', '.join(SUPPORTED_SUFFIXES)}"
        )
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise MeshImportError(f"{path}: cannot read file ({exc.strerror})") from exc
    if size > MAX_FILE_BYTES:
        raise MeshImportError(
            f"{path.name}: file is {size / 2**20:.1f} MB; the limit is {MAX_FILE_BYTES // 2**20} "
            "MB (decimate the mesh: collision only needs ~1 mm detail)"
        )
    return path.read_bytes()


def _parse(data: bytes, path: Path) -> trimesh.Trimesh:
    file_type = path.suffix.lower().lstrip(".")
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=file_type, force="mesh")
    except Exception as exc:  # trimesh's loaders raise anything from ValueError to struct.error
        raise MeshImportError(
            f"{path.name}: could not parse as {file_type.upper()} ({type(exc).__name__}: {exc})"
        ) from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshImportError(f"{path.name}: the file contains no triangles")
    return loaded


def _check_mesh(mesh: trimesh.Trimesh, label: str) -> None:
    """Raise MeshImportError unless `mesh` (already in metres) is a usable closed solid."""
    if len(mesh.faces) > MAX_FACES:
        raise MeshImportError(
            f"{label}: {len(mesh.faces)} faces; the limit is {MAX_FACES} "
            "(decimate the mesh: collision only needs ~1 mm detail)"
        )
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshImportError(f"{label}: vertex coordinates are not all finite")
    if not mesh.is_watertight:
        raise MeshImportError(
            f"{label}: the mesh is not watertight (it has open or non-manifold edges); convex "
            "decomposition and inside tests need one closed surface. Repair it (fill holes, merge "
            "shells) and export again"
        )
    if not mesh.is_winding_consistent:
        raise MeshImportError(f"{label}: face winding is inconsistent; fix the normals and export")
    if mesh.volume < 0.0:  # closed but inside-out: flipping is unambiguous
        mesh.invert()
    extent = float(mesh.extents.max())
    if extent > MAX_EXTENT_M:
        raise MeshImportError(
            f"{label}: the part is {extent:.3g} m across; the limit is {MAX_EXTENT_M} m "
            "(a file in millimetres needs scale=0.001)"
        )
    if extent < MIN_EXTENT_M:
        raise MeshImportError(
            f"{label}: the part is {extent * 1e3:.3g} mm across; the minimum is "
            f"{MIN_EXTENT_M * 1e3:.0f} mm (a file in metres must not be scaled down)"
        )


def _decompose(mesh: trimesh.Trimesh, time_budget_s: float) -> tuple[trimesh.Trimesh, ...]:
    """V-HACD in a child interpreter, killed after `time_budget_s` (a C++ call cannot be stopped
    from a Python thread, and a process is also immune to the library crashing)."""
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="duet-vhacd-") as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(src, vertices=np.asarray(mesh.vertices, float), faces=np.asarray(mesh.faces))
        try:
            proc = subprocess.run(
                [sys.executable, "-c", _VHACD_CHILD, str(src), str(dst), json.dumps(VHACD_PARAMS)],
                capture_output=True,
                text=True,
                timeout=max(0.0, time_budget_s - (time.monotonic() - started)),
                check=False,
            )
        except subprocess.TimeoutExpired:  # subprocess.run has already killed the child
            raise _DecompositionFailed(
                f"decomposition exceeded the {time_budget_s:g} s budget"
            ) from None
        if proc.returncode != 0 or not dst.exists():
            tail = (proc.stderr or "").strip().splitlines()[-1:] or ["no message"]
            raise _DecompositionFailed(f"decomposition failed (exit {proc.returncode}: {tail[0]})")
        with np.load(dst) as out:
            hulls = [out[name] for name in out.files]
    # V-HACD can emit flat slivers (and a mesh with no volume is no collision piece): drop them.
    pieces = tuple(p for p in (convex_piece(h) for h in hulls) if p is not None)
    if not pieces:
        raise _DecompositionFailed("decomposition returned no solid pieces")
    return pieces


def _cache_read(path: Path) -> tuple[tuple[trimesh.Trimesh, ...], float, float] | None:
    """(pieces, error max, error median), or None when missing or unreadable (then recompute)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            vertices, faces = data["vertices"], data["faces"]
            v_split, f_split = (
                data["vertex_counts"].cumsum()[:-1],
                data["face_counts"].cumsum()[:-1],
            )
            err = data["error_m"]
            pieces = tuple(
                trimesh.Trimesh(v, f, process=False)
                for v, f in zip(np.split(vertices, v_split), np.split(faces, f_split), strict=True)
            )
            return pieces, float(err[0]), float(err[1])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def _cache_write(
    path: Path, pieces: tuple[trimesh.Trimesh, ...], err_max: float, err_median: float
) -> None:
    """Best effort: a read-only or full disk costs only speed next time."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # Write then rename: a concurrent reader sees a whole file or none.
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(
                    f,
                    vertices=np.vstack([p.vertices for p in pieces]),
                    faces=np.vstack([p.faces for p in pieces]),
                    vertex_counts=np.array([len(p.vertices) for p in pieces]),
                    face_counts=np.array([len(p.faces) for p in pieces]),
                    error_m=np.array([err_max, err_median]),
                )
            os.replace(tmp, path)
        finally:
            Path(tmp).unlink(missing_ok=True)  # no-op after a successful rename
    except OSError as exc:
        log.warning("could not cache mesh decomposition in %s: %s", path.parent, exc)
