"""Import a user's mesh (STL / OBJ / GLB) as a workpiece, with convex collision pieces.

MuJoCo collides with the convex hull of every mesh geom, so a concave part must be split into
convex pieces first. An extrusion of a 2-D outline (constant cross-section along x, y or z: walls,
plates, profiles, rings and frames with holes) is split exactly, into convex prisms over a
partition of its outline (`scenes.extrusion`). Any other concave mesh goes to V-HACD (vhacdx).

That decomposition is bounded by *work*, never by wall-clock time: every parameter that shapes its
result (voxel resolution, hull count, vertices per hull, recursion depth; `DecompositionWork`) is
fixed per call and V-HACD runs single-threaded, so the same file gives the same pieces — bit for
bit, measured under a CPU-hogging neighbour — on an idle and on a busy machine, hence the same
collision-error map and the same verdict on a run. It runs in a child process (a C++ call cannot
be stopped from a Python thread, and a crash stays there) under a generous wall-clock *hang
guard*: overrunning it is an error, never a coarser model. Decompositions are cached on disk by
content hash and work parameters, so a part that was loaded once loads again in well under a
second.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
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
from typing import NamedTuple

import numpy as np
import trimesh

from scenes.collision import convex_piece, measure_collision_error
from scenes.extrusion import find_extrusion, prism_pieces
from scenes.workpiece import Seam, Workpiece, WorkpieceError, seam_from_samples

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

# V-HACD's work, measured on a 2-core machine (max error, time): on a wavy disc (r = 40 mm, ±6 mm
# waves) 64 hulls at 200k voxels give ~1.2 mm in 3–5 s single-threaded on an idle machine, 8–20 s
# beside two CPU hogs (the same pieces, bit for bit); 32 hulls give 1.2-2.1 mm depending on
# vertex order, 400k voxels double the time for nothing. findBestPlane takes an L-shaped bar from 20 pieces / 3.0 mm
# to 3 pieces / 1.3 mm.


class DecompositionWork(NamedTuple):
    """The work V-HACD may do: every parameter of the decomposition that can change its result.

    Fixed per call (and part of the cache key), so the result is a function of the file and these
    numbers only. `max_hulls = 1` is the part's exact convex hull (no V-HACD)."""

    resolution: int = 200_000  # voxels the part is sampled into
    max_hulls: int = 64
    max_vertices_per_hull: int = 64
    max_recursion_depth: int = 10  # V-HACD's splitting depth (its default)

    def vhacd_params(self) -> dict[str, int | float | bool | str]:
        return {
            **_VHACD_FIXED,
            "resolution": int(self.resolution),
            "maxConvexHulls": int(self.max_hulls),
            "maxNumVerticesPerCH": int(self.max_vertices_per_hull),
            "maxRecursionDepth": int(self.max_recursion_depth),
        }


# The rest of V-HACD's parameters. asyncACD = False: V-HACD's asynchronous mode computes hulls on a
# thread pool; the synchronous one is single-threaded, so its result cannot depend on scheduling
# (measured: both gave identical hulls in 8 runs with and without two CPU hogs beside them).
_VHACD_FIXED: dict[str, int | float | bool | str] = {
    "minimumVolumePercentErrorAllowed": 1.0,
    "shrinkWrap": True,
    "findBestPlane": True,
    "fillMode": "flood",
    "minEdgeLength": 2,
    "asyncACD": False,
}
DEFAULT_WORK = DecompositionWork()
VHACD_PARAMS = DEFAULT_WORK.vhacd_params()
# Wall-clock hang guard for the decomposition [s]: ~10× the longest import measured (200k voxels,
# 64 hulls beside two CPU hogs on a 2-core machine already loaded by others: 34 s with the error
# measure). Only a guard: overrunning it is an error, the result never depends on it.
DEFAULT_HANG_GUARD_S = 300.0
# Bump when the cache layout or anything feeding the decomposition changes: old entries then miss.
_CACHE_FORMAT = 2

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


def default_cache_dir() -> Path:
    return Path.home() / ".cache" / "duet" / "meshes"


def load_mesh_workpiece(
    path: str | os.PathLike[str],
    *,
    scale: float = 1.0,
    work: DecompositionWork = DEFAULT_WORK,
    time_budget_s: float = DEFAULT_HANG_GUARD_S,
    cache_dir: str | os.PathLike[str] | None = None,
    progress: bool | None = None,
) -> Workpiece:
    """Load a watertight STL / OBJ / GLB as a workpiece (no seam: it has no ground truth).

    scale:          multiplies the file's coordinates into metres (1e-3 for a file in mm)
    work:           what the convex decomposition may do (resolution, hulls, …): its result
                    depends on the file and these only
    time_budget_s:  wall-clock hang guard for the decomposition: past it MeshImportError (never a
                    coarser model; the result does not depend on it)
    cache_dir:      where decompositions are kept (default ~/.cache/duet/meshes)
    progress:       a progress bar on stderr while V-HACD runs (None: only when stderr is a
                    terminal)

    The part is moved into the workpiece frame: origin at the centre of its bounding box's lowest
    face, axes and +z kept from the file (so export it standing on its base).

    A convex mesh (volume within 0.1 % of its hull's) is one piece. An extrusion, holes allowed
    (see `scenes.extrusion.find_extrusion`), becomes exact convex prisms. Otherwise V-HACD splits
    it with `work`, its (measured) error in `collision_error_max_m`; `work.max_hulls = 1` is the
    convex hull. A run on a part whose model is too far off where the tool goes is refused when it
    starts (`server.session.setup`); finer `work` or an extrusion is the fix.

    Raises MeshImportError for a file that is missing, of another type, over 20 MB or 200k faces,
    unparseable, empty, not watertight, or of implausible size for the cell; for `work` out of
    range; and when the decomposition crashes or overruns the hang guard.

    A seam for the metrics (never for the controller) may sit next to the file as
    `<stem>.seam.json`: {"points": [[x, y, z], …], "normals": [[…], …], "closed": bool}, points in
    the file's coordinates and units (multiplied by `scale` like the mesh), normals pointing out
    of the material.
    """
    path = Path(path)
    if not (math.isfinite(scale) and scale > 0.0):
        raise MeshImportError(f"scale must be a positive finite number, got {scale!r}")
    work = check_work(work)
    if not (math.isfinite(time_budget_s) and time_budget_s > 0.0):
        raise MeshImportError(f"time_budget_s must be a positive number, got {time_budget_s!r}")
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

    if work.max_hulls == 1:  # asked for one piece: the exact hull, no V-HACD needed
        err_max, err_median = measure_collision_error(mesh, (hull,))
        note = f"convex hull (max_hulls = 1); collision error up to {err_max * 1e3:.1f} mm"
        return _workpiece(path, mesh, (hull,), err_max, err_median, note, params, seam)

    cache_file = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / (
        cache_key(data, scale, work) + ".npz"
    )
    what = f"V-HACD, {work.resolution / 1e3:g}k voxels, ≤ {work.max_hulls} hulls"
    cached = _cache_read(cache_file)
    if cached is not None:
        pieces, err_max, err_median = cached
        note = f"{len(pieces)} convex pieces ({what}, cached)"
        return _workpiece(path, mesh, pieces, err_max, err_median, note, params, seam)

    pieces = _decompose(mesh, work, time_budget_s, label=path.name, progress=progress)
    err_max, err_median = measure_collision_error(mesh, pieces)
    _cache_write(cache_file, pieces, err_max, err_median)
    note = f"{len(pieces)} convex pieces ({what})"
    return _workpiece(path, mesh, pieces, err_max, err_median, note, params, seam)


# Accepted ranges of the work parameters (V-HACD's own: 10k–64M voxels, hulls ≥ 1).
RESOLUTION_RANGE = (10_000, 10_000_000)
MAX_HULLS_RANGE = (1, 1024)


def check_work(work: DecompositionWork) -> DecompositionWork:
    """`work` with integer fields in range, or MeshImportError naming the one that is not."""
    fields = {}
    for name, lo, hi in (
        ("resolution", *RESOLUTION_RANGE),
        ("max_hulls", *MAX_HULLS_RANGE),
        ("max_vertices_per_hull", 8, 1024),
        ("max_recursion_depth", 1, 64),
    ):
        value = getattr(work, name)
        if isinstance(value, bool) or not float(value).is_integer() or not lo <= value <= hi:
            raise MeshImportError(
                f"decomposition {name} must be an integer in [{lo}, {hi}], got {value!r}"
            )
        fields[name] = int(value)
    return DecompositionWork(**fields)


def cache_key(data: bytes, scale: float, work: DecompositionWork) -> str:
    """The decomposition's cache key: the file's bytes, the scale, every V-HACD parameter and the
    vhacdx version (a new V-HACD may split differently)."""
    try:
        version = importlib.metadata.version("vhacdx")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - it is a dependency
        version = "unknown"
    salt = json.dumps([scale, _CACHE_FORMAT, work.vhacd_params(), version], sort_keys=True)
    return hashlib.sha256(data + salt.encode()).hexdigest()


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
    return seam_from_samples(pts, nxt - pts, normals, closed=closed)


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


def _decompose(
    mesh: trimesh.Trimesh,
    work: DecompositionWork,
    hang_guard_s: float,
    *,
    label: str = "mesh",
    progress: bool | None = None,
) -> tuple[trimesh.Trimesh, ...]:
    """V-HACD with `work` in a child interpreter; MeshImportError when it crashes, returns nothing
    solid, or is still running after `hang_guard_s` (then it is killed)."""
    from tqdm import tqdm

    what = f"V-HACD, {work.resolution / 1e3:g}k voxels, ≤ {work.max_hulls} hulls"
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="duet-vhacd-") as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(src, vertices=np.asarray(mesh.vertices, float), faces=np.asarray(mesh.faces))
        args = [sys.executable, "-c", _VHACD_CHILD, str(src), str(dst)]
        proc = subprocess.Popen(
            [*args, json.dumps(work.vhacd_params())],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        # V-HACD reports no progress through vhacdx: the bar shows that it runs, and for how long.
        bar = tqdm(
            desc=f"{label}: convex decomposition ({what})",
            total=None,
            unit="s",
            bar_format="{desc}: {elapsed}",
            disable=None if progress is None else not progress,
            leave=False,
        )
        try:
            while True:
                try:
                    _, stderr = proc.communicate(timeout=0.5)
                    break
                except subprocess.TimeoutExpired:
                    if time.monotonic() - started > hang_guard_s:
                        proc.kill()
                        proc.communicate()
                        raise MeshImportError(
                            f"{label}: the convex decomposition ({what}) did not finish within "
                            f"its {hang_guard_s:g} s hang guard. Its result does not depend on "
                            "time, so nothing coarser stands in: allow it more time "
                            "(decomposition_budget_s), lower its resolution or hull count "
                            "(decomposition_resolution, decomposition_max_hulls), or export the "
                            "part as an extrusion"
                        ) from None
                    bar.refresh()
        finally:
            bar.close()
            if proc.poll() is None:  # interrupted (Ctrl-C): leave no V-HACD behind
                proc.kill()
                proc.wait()
        if proc.returncode != 0 or not dst.exists():
            tail = (stderr or "").strip().splitlines()[-1:] or ["no message"]
            raise MeshImportError(
                f"{label}: the convex decomposition ({what}) failed (exit {proc.returncode}: "
                f"{tail[0]})"
            )
        with np.load(dst) as out:
            hulls = [out[f"hull{k}"] for k in range(len(out.files))]
    log.info("%s: %s took %.1f s", label, what, time.monotonic() - started)
    # V-HACD can emit flat slivers (and a mesh with no volume is no collision piece): drop them.
    pieces = tuple(p for p in (convex_piece(h) for h in hulls) if p is not None)
    if not pieces:
        raise MeshImportError(
            f"{label}: the convex decomposition ({what}) returned no solid pieces"
        )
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
