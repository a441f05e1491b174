"""Behaviour lock: every shipped preset's metrics stay within 1 % of the recorded baseline.

`data/preset_metrics_baseline.json` holds `duet run NAME` metrics of every preset in
`task_library/presets/`, recorded before the control tick was split into stages; timing figures
(wall time, real-time factor, tick cost) are machine-dependent and not compared. A change that
moves a figure by more than 1 % must come with a new baseline and the reason for it.

The lock runs each preset on the *ideal* cell (`cell.ideal=true`: perfect sensor, no model
error, the plant's payload known to the controller), the cell the baseline was recorded on: the
realistic default (issue 15) changes every figure by design, and is checked by the behaviour
tests of each preset instead; the realistic cell's figures that the README quotes are locked by
`tests/test_preset_realistic.py`. Figures the baseline predates (clearances) are not compared.

Re-record (after a change that moves the figures on purpose, with the reason in the commit),
from the repository root:

    .venv/bin/python tests/test_preset_baselines.py ring_3d_dual deburr_dual   # those presets
    .venv/bin/python tests/test_preset_baselines.py                            # every one

It runs each named preset on the ideal cell as this test does and rewrites its entry (every
metric but the timing figures; the entries of presets not named are kept).
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if __name__ == "__main__":  # re-recording: the project's packages from this checkout
    sys.path.insert(0, str(ROOT))

from server.session.runner import TIMING_KEYS, run_preset  # noqa: E402
from task_library.overrides import apply_overrides  # noqa: E402
from task_library.storage import load  # noqa: E402

pytestmark = pytest.mark.slow

BASELINE_FILE = Path(__file__).parent / "data" / "preset_metrics_baseline.json"
BASELINE = json.loads(BASELINE_FILE.read_text())
PRESETS_DIR = ROOT / "task_library" / "presets"
REL_TOL = 0.01
ABS_TOL = 1e-9  # figures that are 0 in the baseline (no damping, no residual) stay ~0


def _leaves(d, prefix=""):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _leaves(v, f"{prefix}.{k}" if prefix else k)
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _leaves(v, f"{prefix}[{i}]")
    else:
        yield prefix, d


def differences(baseline: dict, metrics: dict) -> list[str]:
    """Every leaf of `baseline` that `metrics` misses or moves by more than the tolerance."""
    got = dict(_leaves({k: v for k, v in metrics.items() if k not in TIMING_KEYS}))
    pairs = _leaves({k: v for k, v in baseline.items() if k not in TIMING_KEYS})
    moves = (moved(key, want, got.get(key, "<missing>")) for key, want in pairs)
    return [m for m in moves if m]


def moved(key: str, want, have, *, abs_tol: float = ABS_TOL) -> str | None:
    """One figure against its recorded value: a line saying how it moved, or None when a float
    is within REL_TOL (or abs_tol) and anything else is equal."""
    if isinstance(want, float) and isinstance(have, int | float) and not isinstance(have, bool):
        if math.isclose(have, want, rel_tol=REL_TOL, abs_tol=abs_tol):
            return None
        return f"{key}: {want} → {have} ({(have - want) / (abs(want) or 1):+.2%})"
    return None if have == want else f"{key}: {want!r} → {have!r}"


def test_the_baseline_covers_every_shipped_preset():
    assert sorted(BASELINE) == sorted(p.stem for p in PRESETS_DIR.glob("*.toml"))


def test_the_comparison_sees_a_one_percent_change():
    base = BASELINE["disc_single"]
    moved = json.loads(json.dumps(base))
    moved["tracking"]["force_error_rms_n"] *= 1.011
    moved["moves"][0]["outcome"] = "timeout"
    diffs = differences(base, moved)
    assert len(diffs) == 2, diffs
    assert differences(base, json.loads(json.dumps(base))) == []


@pytest.mark.parametrize("name", sorted(BASELINE))
def test_preset_metrics_match_the_baseline(name):
    metrics, _ = run_preset(apply_overrides(load(name), ["cell.ideal=true"]))
    diffs = differences(BASELINE[name], metrics)
    assert not diffs, f"{name} moved beyond {REL_TOL:.0%}:\n" + "\n".join(diffs)


def record(names: list[str]) -> None:
    data = dict(BASELINE)
    with tempfile.TemporaryDirectory() as config:
        os.environ["DUET_CONFIG_DIR"] = config  # as the tests' conftest isolates every run
        for name in names:
            metrics, _ = run_preset(apply_overrides(load(name), ["cell.ideal=true"]))
            data[name] = {k: v for k, v in metrics.items() if k not in TIMING_KEYS}
            print(name, "recorded", flush=True)
    BASELINE_FILE.write_text(
        json.dumps(dict(sorted(data.items())), indent=1, sort_keys=True) + "\n"
    )
    print(f"wrote {BASELINE_FILE}")


if __name__ == "__main__":
    record(sys.argv[1:] or sorted(p.stem for p in PRESETS_DIR.glob("*.toml")))
