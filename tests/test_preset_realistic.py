"""Realistic-cell lock: the figures the README's preset table quotes, as measured, per preset.

`data/preset_metrics_realistic.json` holds, for every preset in `task_library/presets/`, the
figures of `duet run NAME` on the default cell — the realistic one (noisy, drifting, offset F/T
sensor, unlisted payload identified before the run, compliance and servo model errors, mastering
error; docs/realistic-cell.md) — that the README's preset table quotes: the outcome and each
move's, the tracking phase's coverage, force error RMS true / measured and max, orientation
error RMS / max, the deburring figures, and the arms' figures the table names. README table =
this lock = what a run measures: a change that moves one of them by more than `REL_TOL` fails
here and must come with the re-recorded file, the README row and the reason.

Re-record (after a change that moves the figures on purpose), from the repository root:

    .venv/bin/python tests/test_preset_realistic.py            # every entry
    .venv/bin/python tests/test_preset_realistic.py disc_single  # some of them
    .venv/bin/python tests/test_preset_realistic.py ring_3d_dual~catalogue_payload

It runs each preset as this test does (in a throw-away `$DUET_CONFIG_DIR`: no stored base
calibration or payload identification of the developer's) and rewrites its entry. The ideal-cell
lock (`tests/test_preset_baselines.py`) is separate and locks every figure on the ideal cell.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if __name__ == "__main__":  # re-recording: the project's packages from this checkout
    sys.path.insert(0, str(ROOT))

from test_preset_baselines import moved  # noqa: E402

from server.session.runner import run_preset  # noqa: E402
from task_library.overrides import apply_overrides  # noqa: E402
from task_library.storage import load  # noqa: E402

pytestmark = pytest.mark.slow

DATA = Path(__file__).parent / "data" / "preset_metrics_realistic.json"
PRESETS_DIR = ROOT / "task_library" / "presets"
REL_TOL = 0.01
ABS_TOL = 1e-6  # figures that are 0 (no residual burr) stay ~0

# The figures the README's preset table quotes (dotted paths into metrics.json); a key a run
# does not have (no tracking move, no deburring) is recorded as absent and must stay absent.
KEYS = (
    "outcome",
    "tracking.coverage",
    "tracking.force_error_rms_n",
    "tracking.measured_force_error_rms_n",
    "tracking.force_error_max_n",
    "tracking.orientation_error_rms_deg",
    "tracking.orientation_error_max_deg",
    "deburring.cutting_force_rms_error_n",
    "deburring.cutting_force_min_n",
    "deburring.cutting_force_max_n",
    "deburring.residual_burr_max_mm",
    "deburring.residual_burr_rms_mm",
    "deburring.feed_at_max_burr_m_s",
    "deburring.feed_at_min_burr_m_s",
    "arms.tool_arm.min_joint_margin",
    "arms.part_arm.min_joint_margin",
    "arms.tool_arm.min_manipulability",
    "arms.part_arm.min_manipulability",
    "arms.tool_arm.min_clearance_mm",
    "arms.part_arm.min_clearance_mm",
)


# The comparisons the README's preset table quotes beside a preset's own figures: an entry
# "PRESET~what" is PRESET run with these overrides (on the same realistic cell).
VARIANTS: dict[str, tuple[str, list[str]]] = {
    "ring_3d_feedforward~no_feedforward": (
        "ring_3d_feedforward",
        ["redundancy.part_motion.feedforward_to_tool=false"],
    ),
    "singularity_demo~no_wrist_objective": ("singularity_demo", ["redundancy.objectives.wrist=0"]),
    "ring_3d_dual~catalogue_payload": ("ring_3d_dual", ["cell.payload_model=nominal"]),
}


def entry_preset(entry: str):
    """The preset an entry of the lock runs: a shipped one, or a variant's overrides on one."""
    name, sets = VARIANTS.get(entry, (entry, []))
    return apply_overrides(load(name), sets) if sets else load(name)


def entries() -> list[str]:
    return sorted([p.stem for p in PRESETS_DIR.glob("*.toml")] + list(VARIANTS))


def quoted(metrics: dict) -> dict:
    """The figures of `KEYS` that `metrics` has, and each move's outcome."""
    out: dict = {}
    for key in KEYS:
        v: object = metrics
        for part in key.split("."):
            v = v.get(part) if isinstance(v, dict) else None
        if v is not None:
            out[key] = v
    out["moves"] = [f"{m['name']}: {m['outcome']}" for m in metrics["moves"]]
    return out


def differences(want: dict, have: dict) -> list[str]:
    """Every figure recorded or measured that moved, appeared or went (the ideal-cell lock's
    comparison of one figure, `test_preset_baselines.moved`, at this lock's tolerances)."""
    keys = sorted(set(want) | set(have))
    moves = (
        moved(k, want.get(k, "<absent>"), have.get(k, "<absent>"), abs_tol=ABS_TOL) for k in keys
    )
    return [m for m in moves if m]


def _recorded() -> dict:
    return json.loads(DATA.read_text()) if DATA.is_file() else {}


def test_the_lock_covers_every_shipped_preset_and_variant():
    assert sorted(_recorded()) == entries()


def test_the_comparison_sees_a_one_percent_change_and_a_lost_figure():
    want = _recorded()["ring_3d_dual"]
    moved = json.loads(json.dumps(want))
    moved["tracking.orientation_error_max_deg"] *= 1.011
    moved["outcome"] = "joint_limit"
    del moved["tracking.coverage"]
    assert len(differences(want, moved)) == 3
    assert differences(want, json.loads(json.dumps(want))) == []


@pytest.mark.parametrize("name", sorted(_recorded()))
def test_realistic_cell_figures_match_the_lock(name):
    metrics, _ = run_preset(entry_preset(name))  # the default cell: the realistic one
    assert metrics["ground_truth"]
    diffs = differences(_recorded()[name], quoted(metrics))
    assert not diffs, f"{name} on the realistic cell moved beyond {REL_TOL:.0%}:\n" + "\n".join(
        diffs
    )


def record(names: list[str]) -> None:
    data = _recorded()
    with tempfile.TemporaryDirectory() as config:
        os.environ["DUET_CONFIG_DIR"] = config  # as the tests' conftest isolates every run
        for name in names:
            metrics, _ = run_preset(entry_preset(name))
            data[name] = quoted(metrics)
            print(name, json.dumps(data[name]), flush=True)
    DATA.write_text(json.dumps(dict(sorted(data.items())), indent=1, sort_keys=True) + "\n")
    print(f"wrote {DATA}")


if __name__ == "__main__":
    record(sys.argv[1:] or entries())
