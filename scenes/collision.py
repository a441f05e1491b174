"""Collision helpers for generated and imported parts alike: `convex_piece` (a robust convex
hull) and how far a part's collision surface (the union of its convex pieces, which MuJoCo
collides) strays from its true surface: `distance_to_collision_surface`,
`protrusion_beyond_surface`, `measure_collision_error` and its on-disk cache
`cached_collision_error`; and the bound a run's path holds that error to
(`collision_error_bound`).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

# What tracking tolerates of the collision model (`benchmarks/bench_collision_bound.py`): the
# simulated ball rides on the model, and where the model is a polygon of chords inside the part
# the contact normal jumps at every vertex. On the seeded ellipses at 20 and 50 mm/s every case
# met the generality suite's figures with the model 0.1 mm off (orientation max ≤ 5.6°); 0.2 mm
# off, orientation max passed 6° in 4 of 12 (up to 9.8°).
TRACKING_COLLISION_ERROR_M = 1e-4


def collision_error_bound(tip_radius_m: float, tool_name: str) -> tuple[float, str]:
    """(bound [m], what it is, for a message) on the collision model's error along a run's
    path: what tracking tolerates, and never more than half the tool's tip radius (beyond that
    the ball would ride on a surface that is not the part's at all)."""
    half = 0.5 * tip_radius_m
    if TRACKING_COLLISION_ERROR_M <= half:
        return TRACKING_COLLISION_ERROR_M, (
            f"what tracking tolerates, {TRACKING_COLLISION_ERROR_M * 1e3:.2f} mm (beyond it the "
            "frame's orientation error passes 6°: benchmarks/bench_collision_bound.py)"
        )
    return half, f"half the {tool_name} tip radius, {half * 1e3:.2f} mm"


# A sample closer than this to a piece's plane counts as on it: far below any tessellation error,
# above float32 rounding at 1 m (STL / GLB files, and manifold3d's boolean output, store float32).
_ON_SURFACE_TOL_M = 1e-7


def convex_piece(points: np.ndarray) -> trimesh.Trimesh | None:
    """Convex hull of `points` as an outward-wound mesh, or None when the points are flat.

    Uses scipy's qhull directly: trimesh's own hull repairs winding through networkx, which the
    project does not depend on, and a flat set (V-HACD emits some) should be dropped, not raise.
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 4:
        return None
    try:
        hull = ConvexHull(points)
    except QhullError:
        return None
    if hull.volume <= 1e-15:  # (10 µm)³: a sliver, not a solid
        return None
    used = hull.vertices
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    faces = remap[hull.simplices]
    # qhull's facet equations carry outward normals; wind every triangle to agree with them.
    tri = points[hull.simplices]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", cross, hull.equations[:, :3]) < 0.0
    faces[flip] = faces[flip][:, ::-1]
    return trimesh.Trimesh(points[used], faces, process=False)


def _outward_planes(piece: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """(normals (F,3), offsets (F,)) of a convex piece: inside ⇔ normals·p − offsets ≤ 0 for all."""
    tri = piece.triangles
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    keep = norm > 1e-18  # sliver triangles have no trustworthy normal; their plane is a neighbour's
    normals = cross[keep] / norm[keep, None]
    return normals, np.einsum("ij,ij->i", normals, tri[keep, 0])


def _plane_excess(points: np.ndarray, pieces: Sequence[trimesh.Trimesh]) -> np.ndarray:
    """(N, K): for each point and convex piece, the largest signed distance to the piece's planes.

    ≤ 0 inside the piece, and −value is then the exact depth (the nearest face of a convex polytope
    is the one whose plane is nearest); > 0 outside, a lower bound of the distance.
    """
    out = np.empty((len(points), len(pieces)))
    for j, piece in enumerate(pieces):
        normals, offsets = _outward_planes(piece)
        step = max(1, 2_000_000 // max(1, len(offsets)))  # bound the (points × planes) temporary
        for a in range(0, len(points), step):
            out[a : a + step, j] = (points[a : a + step] @ normals.T - offsets).max(axis=1)
    return out


def distance_to_collision_surface(
    points: np.ndarray, pieces: Sequence[trimesh.Trimesh]
) -> np.ndarray:
    """(N,) distance [m] from each point to the surface of the union of convex `pieces`.

    Points outside every piece get their exact distance to the nearest piece. Points buried inside
    pieces get the largest depth below any containing piece's surface: exact for one piece, a lower
    bound where pieces overlap. Taking the *largest* depth matters: a true-surface point lying on
    piece A's face but 3 mm deep inside piece B means the collision shape bulges 3 mm there.
    """
    points = np.asarray(points, dtype=np.float64)
    excess = _plane_excess(points, pieces)
    dist = np.maximum(-excess.min(axis=1), 0.0)
    outside = excess.min(axis=1) > _ON_SURFACE_TOL_M
    if outside.any():
        union = trimesh.util.concatenate(list(pieces))
        _, d_out, _ = trimesh.proximity.closest_point(union, points[outside])
        dist[outside] = d_out
    return dist


def protrusion_beyond_surface(
    mesh: trimesh.Trimesh, pieces: Sequence[trimesh.Trimesh], *, n_samples: int, seed: int
) -> np.ndarray:
    """Distances [m] from collision-surface samples that lie outside the true solid to `mesh`.

    This is the other half of the error: a piece bridging a concavity of a thin part buries the
    true surface only as deep as the part is thin, but its bridge stands proud by the full depth
    of the concavity. Samples inside or on another piece (a shared wall) are not on the union's
    surface and are dropped; so are samples inside the true solid (gaps between V-HACD pieces are
    unreachable anyway, and a collision surface sunk below the true one is measured from the true
    side).
    """
    union = trimesh.util.concatenate(list(pieces))
    owner = np.repeat(np.arange(len(pieces)), [len(p.faces) for p in pieces])
    samples, face = trimesh.sample.sample_surface(union, n_samples, seed=seed)
    excess = _plane_excess(samples, pieces)
    excess[np.arange(len(samples)), owner[face]] = np.inf  # a sample is on its own piece
    samples = samples[excess.min(axis=1) > _ON_SURFACE_TOL_M]  # on or in another: not outer
    if not len(samples):
        return np.zeros(0)
    _, dist, _ = trimesh.proximity.closest_point(mesh, samples)
    # Inside/outside by ray casting is slow without embree: ask only where the answer matters.
    off = dist > 1e-6
    off[off] = ~mesh.contains(samples[off])
    return np.where(off, dist, 0.0)


def measure_collision_error(
    mesh: trimesh.Trimesh,
    pieces: Sequence[trimesh.Trimesh],
    *,
    n_samples: int = 5000,
    seed: int = 0,
) -> tuple[float, float]:
    """(max, median) distance [m] between the true surface and the collision surface.

    Samples `n_samples` points on `mesh` (fixed seed: reproducible, cacheable numbers) and measures
    each with `distance_to_collision_surface`; the max also covers `protrusion_beyond_surface` on
    n_samples / 5 collision-surface samples. The median is over the true-surface samples only.
    """
    points, _ = trimesh.sample.sample_surface(mesh, n_samples, seed=seed)
    dist = distance_to_collision_surface(points, pieces)
    proud = protrusion_beyond_surface(mesh, pieces, n_samples=max(1, n_samples // 5), seed=seed)
    return float(max(dist.max(), proud.max(initial=0.0))), float(np.median(dist))


def collision_error_cache_dir() -> Path:
    return Path.home() / ".cache" / "duet" / "collision_error"


def cached_collision_error(
    mesh: trimesh.Trimesh, pieces: Sequence[trimesh.Trimesh]
) -> tuple[float, float]:
    """`measure_collision_error` of a generated part, kept on disk by what it is a function of:
    the true mesh and the pieces (vertices and faces), the sampling (its defaults), this
    module's source and the trimesh and numpy versions. Its ~0.2-0.5 s were most of a built-in
    part's build, and so of every `duet run`'s set-up; the figures come back exactly (JSON
    floats round-trip). A cache that cannot be read or written is measured again."""
    h = hashlib.sha1(Path(__file__).read_bytes())
    h.update(f"trimesh {trimesh.__version__} numpy {np.__version__}".encode())
    for m in (mesh, *pieces):
        h.update(np.ascontiguousarray(m.vertices, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(m.faces, dtype=np.int64).tobytes())
        h.update(b"|")
    path = collision_error_cache_dir() / f"{h.hexdigest()[:24]}.json"
    try:
        got = json.loads(path.read_text(encoding="utf-8"))
        return float(got["max_m"]), float(got["median_m"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    err_max, err_median = measure_collision_error(mesh, pieces)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump({"max_m": err_max, "median_m": err_median}, f)
        os.replace(tmp, path)
    except OSError:
        pass  # measured, not kept
    return err_max, err_median
