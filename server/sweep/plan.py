"""From a preset and its swept axes to the variants of a sweep, each checked against the schema.

A grid is the Cartesian product of list/range axes; random sampling draws `samples` variants
from a seeded generator (distributions drawn, listed values picked with equal chance). Drawn
numbers are rounded to 6 significant digits so that the `--set` a variant lists reproduces
exactly the run it was.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from server.sweep.spec import Axis, SweepError, format_value
from task_library.overrides import apply_overrides
from task_library.schema import Preset
from task_library.storage import PresetError, locate

MAX_VARIANTS = 10_000


@dataclass(frozen=True)
class Variant:
    index: int
    params: dict[str, Any]
    sets: tuple[str, ...]  # base `--set`s, then this variant's assignments
    id: str


@dataclass(frozen=True)
class SweepPlan:
    preset_ref: str  # as the user named it: what a reproducing command passes to `duet run`
    preset: Preset  # with the base `--set`s applied
    preset_data: dict[str, Any]  # the preset before base sets, as plain data for the workers
    base_dir: str | None
    base_sets: tuple[str, ...]
    axes: tuple[Axis, ...]
    mode: str  # "grid" | "random"
    seed: int
    variants: tuple[Variant, ...] = field(default=())

    def command(self, v: Variant) -> str:
        sets = " ".join(f"--set '{s}'" for s in v.sets)
        return f"duet run {self.preset_ref} --out runs/{v.id} {sets}".strip()

    def describe(self) -> dict[str, Any]:
        return {
            "preset": self.preset_ref,
            "mode": self.mode,
            "seed": self.seed,
            "base_sets": list(self.base_sets),
            "axes": [
                {"key": a.key, "kind": a.kind, "values": list(a.values), "dist": list(a.dist)}
                for a in self.axes
            ],
            "variants": len(self.variants),
        }


def _round(v: Any) -> Any:
    return float(f"{v:.6g}") if isinstance(v, float) else v


def _variant_id(preset_data: dict[str, Any], sets: tuple[str, ...]) -> str:
    blob = json.dumps([preset_data, list(sets)], sort_keys=True).encode()
    return hashlib.sha1(blob).hexdigest()[:12]


def combinations(
    axes: list[Axis], *, samples: int | None, seed: int
) -> tuple[str, list[dict[str, Any]]]:
    """(mode, one {key: value} per variant)."""
    if samples is None:
        random_axes = [a.key for a in axes if a.random]
        if random_axes:
            raise SweepError(
                f"--vary {random_axes[0]}: a distribution needs random sampling; give --samples N"
            )
        combos = [
            dict(zip([a.key for a in axes], vals, strict=True))
            for vals in itertools.product(*(a.values for a in axes))
        ]
        return "grid", combos
    if not 1 <= samples <= MAX_VARIANTS:
        raise SweepError(f"--samples must be 1…{MAX_VARIANTS}, got {samples}")
    rng = np.random.default_rng(seed)
    return "random", [{a.key: _round(a.sample(rng)) for a in axes} for _ in range(samples)]


def make_plan(
    preset_ref: str,
    axes: list[Axis],
    *,
    base_sets: list[str] | tuple[str, ...] = (),
    samples: int | None = None,
    seed: int = 0,
    max_variants: int = MAX_VARIANTS,
    preset: Preset | None = None,
    base_dir: str | None = None,
) -> SweepPlan:
    """Every variant is validated here, so a bad key or value fails before anything runs."""
    if not axes:
        raise SweepError("--vary: give at least one KEY=SPEC")
    if preset is None:
        from task_library.storage import load

        path, source = locate(preset_ref)
        preset = load(preset_ref)
        base_dir = str(path.parent) if source == "path" else None
    base_sets = tuple(base_sets)
    try:
        based = apply_overrides(preset, list(base_sets)) if base_sets else preset
    except PresetError as e:
        raise SweepError(f"--set: {str(e).splitlines()[0]}", e.problems) from None
    mode, combos = combinations(axes, samples=samples, seed=seed)
    if len(combos) > max_variants:
        raise SweepError(f"the sweep has {len(combos)} variants; at most {max_variants}")
    data = preset.model_dump(mode="json", exclude_none=True)
    variants = []
    for i, combo in enumerate(combos):
        sets = base_sets + tuple(f"{k}={format_value(v)}" for k, v in combo.items())
        try:
            apply_overrides(preset, list(sets))
        except PresetError as e:
            keys = ", ".join(f"{k}={format_value(v)}" for k, v in combo.items())
            raise SweepError(f"--vary ({keys}): {str(e).splitlines()[0]}", e.problems) from None
        variants.append(Variant(i, combo, sets, _variant_id(data, sets)))
    return SweepPlan(
        preset_ref=preset_ref,
        preset=based,
        preset_data=data,
        base_dir=base_dir,
        base_sets=base_sets,
        axes=tuple(axes),
        mode=mode,
        seed=seed,
        variants=tuple(variants),
    )


def resolve_dir(path: str | Path | None) -> str | None:
    return None if path is None else str(Path(path).resolve())
