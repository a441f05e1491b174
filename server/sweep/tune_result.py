"""What `duet tune` produces: one record per trial, and the result (`tune.py` makes it,
`tune_report.py` draws it; both import it from here)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class TrialRecord:
    number: int
    params: dict[str, float]
    state: str  # complete | pruned
    value: float | None  # the aggregate cost (complete trials)
    ran: int  # variants that ran before it ended
    passes: bool


@dataclass
class TuneResult:
    best_params: dict[str, float]
    tuned_path: Path
    trials: list[TrialRecord]
    check_original: list[dict[str, Any]]
    check_tuned: list[dict[str, Any]]
    original_agg: float
    tuned_agg: float
    original_passes: bool
    tuned_passes: bool
    report: Path
    extra: dict[str, Any] = field(default_factory=dict)
