"""Which metric a sweep ranks by and a tuning minimises, and what a failed variant costs.

A variant *passes* when its outcome is `completed` and, if a limit is given, its metric is on
the good side of it. Its *cost* (lower is better) is the metric (negated when higher is
better); a variant that did not complete costs FAIL_COST plus FAIL_COST × the share of the seam
it did not cover, so that among failures the search still sees which came closer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from server.sweep.spec import SweepError

FAIL_COST = 1000.0
# Metrics where more is better; every other metric is an error, a time or a size: less is better.
HIGHER_IS_BETTER = ("coverage", "contact_ratio", "margin", "manipulability", "min_wrist",
                    "min_elbow", "min_shoulder", "removed_fraction", "regulated_fraction")  # fmt: skip
DEFAULT_METRIC = "tracking.force_error_rms_n"
KNOWN_METRICS = (
    "tracking.coverage",
    "tracking.force_error_rms_n",
    "tracking.force_error_max_n",
    "tracking.contact_ratio",
    "tracking.orientation_error_rms_deg",
    "tracking.orientation_error_max_deg",
    "arms.tool_arm.min_joint_margin",
    "arms.tool_arm.min_manipulability",
    "arms.part_arm.min_joint_margin",
    "arms.part_arm.min_manipulability",
    "deburring.cutting_force_rms_error_n",
    "deburring.residual_burr_max_mm",
    "deburring.cycle_time_s",
    "sim_time_s",
)


def resolve_metric(name: str, available: list[str] | tuple[str, ...] = KNOWN_METRICS) -> str:
    """A full column name, or a unique last part of one (`force_error_rms_n`)."""
    if name in available:
        return name
    hits = [m for m in available if m.endswith("." + name)]
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        raise SweepError(f"--objective {name!r} is ambiguous: {', '.join(hits)}")
    raise SweepError(f"--objective {name!r}: unknown metric; one of {', '.join(available)}")


@dataclass(frozen=True)
class Objective:
    metric: str
    direction: Literal["minimize", "maximize"]
    limit: float | None = None  # passes when metric ≤ limit (minimize) or ≥ limit (maximize)
    quantile: float = 1.0  # 1 = the worst case over the robustness set

    @classmethod
    def of(
        cls,
        metric: str,
        *,
        direction: str | None = None,
        limit: float | None = None,
        quantile: float = 1.0,
    ) -> Objective:
        m = resolve_metric(metric)
        if direction is None:
            direction = "maximize" if any(h in m for h in HIGHER_IS_BETTER) else "minimize"
        if direction not in ("minimize", "maximize"):
            raise SweepError(f"--direction must be minimize or maximize, got {direction!r}")
        if limit is not None and not math.isfinite(limit):
            raise SweepError(f"--limit must be a finite number, got {limit}")
        if not (0.0 < quantile <= 1.0) or not math.isfinite(quantile):
            raise SweepError(f"--quantile must be in (0, 1] (1 = worst case), got {quantile}")
        return cls(m, direction, limit, quantile)  # type: ignore[arg-type]

    def value(self, row: dict[str, Any]) -> float:
        v = row.get(self.metric)
        try:
            x = float(v)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return math.nan
        return x

    def passes(self, row: dict[str, Any]) -> bool:
        if row.get("outcome") != "completed":
            return False
        x = self.value(row)
        if math.isnan(x):
            return False
        if self.limit is None:
            return True
        return x <= self.limit if self.direction == "minimize" else x >= self.limit

    def cost(self, row: dict[str, Any]) -> float:
        """Lower is better; a failed variant (see module doc) costs at least FAIL_COST."""
        x = self.value(row)
        if row.get("outcome") != "completed" or math.isnan(x):
            try:
                missed = 1.0 - float(row.get("tracking.coverage"))  # type: ignore[arg-type]
            except (TypeError, ValueError):
                missed = 1.0
            return FAIL_COST * (1.0 + min(max(missed, 0.0), 1.0))
        c = x if self.direction == "minimize" else -x
        if self.limit is not None and not self.passes(row):
            lim = self.limit if self.direction == "minimize" else -self.limit
            c = max(c, lim) + FAIL_COST / 2  # over the limit: worse than any passing variant
        return c

    def aggregate(self, costs: list[float]) -> float:
        """The stated quantile of the costs (1 = the worst), as one of the costs themselves."""
        return float(np.quantile(np.asarray(costs, float), self.quantile, method="higher"))

    def lower_bound(self, costs: list[float], total: int) -> float:
        """The least the aggregate over `total` variants can be, knowing only `costs` (the
        others may still come in at −∞). For the worst case that is the worst seen so far; it
        never decreases as costs come in, so a trial whose bound is already worse than the best
        finished trial can be pruned without changing the result."""
        if not costs:
            return -math.inf
        rank = int(np.ceil(self.quantile * (total - 1)))  # index of method="higher"
        k = rank - (total - len(costs))
        return float(sorted(costs)[k]) if k >= 0 else -math.inf
