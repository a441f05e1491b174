"""Fixes the check before Run can offer for a task its dry run along the part fails.

Each candidate is the task with a few fields changed, the changes a proposal could have made
differently: the part arm's turn (its A6 turns the hanging part about its own axis, so another
side of the part faces the tool arm), the part's placement on the table (turned about the
fixture's vertical axis), or a shorter pass (stopped short of the failure). A candidate is
offered only when the whole check before Run (`precheck.check_preset`, the dry run included)
passes it. The candidates are a fixed list, tried in order: the offer never depends on the
machine's speed or load.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from scenes.arms import PART_ARM
from server.session.dry_run import DryRunFailure
from task_library.overrides import apply_overrides
from task_library.schema import Preset
from task_library.storage import PresetError

TURNS_DEG = (30.0, -30.0, 60.0, -60.0, 90.0, -90.0, 120.0, -120.0, 150.0, -150.0, 180.0)
SHORTER_BY_M = 0.01  # a shorter pass stops this far short of the failure
MIN_PASS_M = 0.01  # no shorter pass below this


class Fix(NamedTuple):
    label: str  # what it changes, in words
    overrides: tuple[str, ...]  # `key=value` (`duet run --set`, `task_library.overrides`)


def _fmt(values) -> str:
    return "[" + ", ".join(f"{float(v):g}" for v in values) + "]"


def _candidates(preset: Preset, failure: DryRunFailure) -> list[Fix]:
    c = preset.cell
    out: list[Fix] = []
    if c.holder == "part_arm" and preset.start.part_arm_deg is not None:
        q = list(preset.start.part_arm_deg)
        lo, hi = PART_ARM.lower_deg[5], PART_ARM.upper_deg[5]
        for d in TURNS_DEG:
            a6 = q[5] + d
            if lo + 5.0 <= a6 <= hi - 5.0:
                turned = [*q[:5], round(a6, 4)]
                out.append(Fix(f"turn the part arm's A6 by {d:+g}° (start.part_arm_deg = "
                               f"{_fmt(turned)})",
                               (f"start.part_arm_deg={_fmt(turned)}",)))  # fmt: skip
    elif c.holder == "table":
        rpy = np.array(c.workpiece_pose.rpy_deg, float)
        for d in TURNS_DEG:
            r = rpy.copy()
            r[2] = (r[2] + d + 180.0) % 360.0 - 180.0
            out.append(Fix(f"turn the part on the table by {d:+g}° about its vertical axis "
                           f"(cell.workpiece_pose.rpy_deg = {_fmt(r)})",
                           (f"cell.workpiece_pose.rpy_deg={_fmt(r)}",)))  # fmt: skip
    shorter = failure.travel_m - SHORTER_BY_M
    if shorter >= MIN_PASS_M and failure.check != "collision_model":
        mi = int(failure.field.split(".")[1]) if failure.field.startswith("moves.") else None
        if mi is not None:
            mm = round(shorter * 1000.0)
            out.append(Fix(f"stop the pass after {mm} mm (moves.{mi}.stop.distance_mm = {mm})",
                           (f"moves.{mi}.stop.distance_mm={mm}",)))  # fmt: skip
    return out


def offer_fixes(
    preset: Preset, failure: DryRunFailure | None, base_dir: Path | None = None, *,
    most: int = 2, stop: Callable[[], bool] | None = None,
) -> tuple[Fix, ...]:  # fmt: skip
    """Up to `most` fixes the whole check passes: the first turn (of the part arm, or of the
    part on the table) that does, then the shorter pass. `stop()` true: no more candidates
    are tried (the caller no longer needs them)."""
    from server.session.precheck import check_preset

    if failure is None:
        return ()
    found: list[Fix] = []
    turned = False
    for fix in _candidates(preset, failure):
        if stop is not None and stop():
            break
        is_turn = not fix.overrides[0].startswith("moves.")
        if is_turn and turned:
            continue
        try:
            candidate = apply_overrides(preset, list(fix.overrides))
        except PresetError:
            continue
        if not check_preset(candidate, base_dir).problems:
            found.append(fix)
            turned = turned or is_turn
        if len(found) >= most:
            break
    return tuple(found)
