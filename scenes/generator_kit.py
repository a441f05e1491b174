"""What every workpiece generator is built with (`scenes.generators`, `scenes.families`).

A generator is a function of its parameters that returns a `Workpiece` with an exact ground-truth
seam. It validates its parameters first, then calls `params_checked()`, then builds; decorated
with `@cached`, it is memoised on its arguments and every caller gets its own mesh copies.
`run_checks_only` runs one only as far as `params_checked()` (so a request can be refused in
milliseconds); `exact_workpiece` assembles the result with its measured collision error.
"""

from __future__ import annotations

import contextvars
import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import trimesh

from scenes.collision import cached_collision_error
from scenes.errors import DuetError
from scenes.workpiece import Seam, Workpiece, WorkpieceError, copy_workpiece

# Seam sample spacing: half the ≤ 1 mm that seam metrics need, so the bound holds with margin on
# curved seams too.
SEAM_SPACING_M = 0.5e-3

# Parameters are checked before any geometry is built so that a request can be refused at once
# (and no request can ask for a 1e300 m part): a part an industrial arm holds is at most about a
# metre across.
MAX_LENGTH_M = 1.0

_check_only = contextvars.ContextVar("workpiece_check_only", default=False)


class _ParamsChecked(DuetError):
    """Raised by `params_checked()` when a generator runs in check-only mode."""


def params_checked() -> None:
    """Every generator calls this once its parameters are validated and before it builds anything;
    `run_checks_only` runs a generator only up to here."""
    if _check_only.get():
        raise _ParamsChecked


def run_checks_only(name: str, generator: Callable[..., Workpiece], params: dict[str, Any]) -> None:
    """Run the `@cached` generator `name` on `params` up to its `params_checked()` call: the
    errors it would raise for them, without building anything."""
    token = _check_only.set(True)
    try:
        generator.__wrapped__(**params)  # type: ignore[attr-defined]  (the uncached builder)
    except _ParamsChecked:
        return
    finally:
        _check_only.reset(token)
    raise AssertionError(f"{name}: the generator never calls params_checked()")


def circle_xy(radius_m: float, segments: int) -> np.ndarray:
    theta = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    return radius_m * np.column_stack([np.cos(theta), np.sin(theta)])


def prism(contour_xy: np.ndarray, z0_m: float, z1_m: float) -> trimesh.Trimesh:
    """Watertight extrusion of a convex CCW contour between z0 and z1.

    Caps are fans from the contour's mean (inside, since the contour is convex) rather than from a
    contour vertex, whose far thinner slivers slow proximity queries and shade badly.
    """
    m = len(contour_xy)
    centre = contour_xy.mean(axis=0)
    vertices = np.vstack(
        [
            np.column_stack([contour_xy, np.full(m, z0_m)]),
            np.column_stack([contour_xy, np.full(m, z1_m)]),
            [[*centre, z0_m], [*centre, z1_m]],
        ]
    )
    i = np.arange(m)
    j = (i + 1) % m
    bottom, top = np.full(m, 2 * m), np.full(m, 2 * m + 1)
    faces = np.vstack(
        [
            np.column_stack([bottom, j, i]),
            np.column_stack([top, m + i, m + j]),
            np.column_stack([i, j, m + j]),
            np.column_stack([i, m + j, m + i]),
        ]
    )
    return trimesh.Trimesh(vertices, faces, process=False)


def require_positive(**lengths_m: float) -> None:
    for name, value in lengths_m.items():
        ok = isinstance(value, int | float) and math.isfinite(value)
        if not (ok and 0.0 < value <= MAX_LENGTH_M):
            raise WorkpieceError(
                f"{name} must be a length in (0, {MAX_LENGTH_M:g}] m, got {value!r}"
            )


def exact_workpiece(
    name: str,
    mesh: trimesh.Trimesh,
    pieces: tuple[trimesh.Trimesh, ...],
    seam: Seam,
    chord_error_m: float,
    description: str,
    params: dict[str, Any],
    visual_pieces: tuple[trimesh.Trimesh, ...] = (),
) -> Workpiece:
    if not mesh.is_watertight:  # a generator bug, not a user error
        raise AssertionError(f"{name}: generated mesh is not watertight")
    err_max, err_median = cached_collision_error(mesh, pieces)
    return Workpiece(
        name=name,
        mesh=mesh,
        collision_pieces=pieces,
        # The pieces approximate the analytic part, not just its tessellation.
        collision_error_max_m=max(err_max, chord_error_m),
        collision_error_median_m=err_median,
        seam=seam,
        description=description,
        params=params,
        visual_pieces=visual_pieces,
    )


def freeze(value: Any) -> Any:
    """Lists / arrays → nested tuples so that parameters can key the cache."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return tuple(freeze(v) for v in value)
    return value


def cached(build: Callable[..., Workpiece]) -> Callable[..., Workpiece]:
    """Memoise a generator on its (frozen) arguments; every caller gets its own mesh copies."""
    memo = functools.lru_cache(maxsize=16)(build)

    @functools.wraps(build)
    def generator(*args: Any, **kwargs: Any) -> Workpiece:
        frozen_kwargs = {k: freeze(v) for k, v in kwargs.items()}
        return copy_workpiece(memo(*(freeze(a) for a in args), **frozen_kwargs))

    return generator
