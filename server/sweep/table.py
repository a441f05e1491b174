"""The sweep's one table: a row per variant, its parameters, then its metrics (`results.csv`)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from server.sweep.plan import SweepPlan

LEAD = ("index", "variant", "outcome", "completed", "reason")


def columns(plan: SweepPlan, rows: list[dict[str, Any]]) -> list[str]:
    params = [a.key for a in plan.axes]
    cols = [*LEAD[:2], *params, *LEAD[2:]]
    for r in rows:
        cols += [k for k in r if k not in cols]
    return cols


def write_csv(plan: SweepPlan, rows: list[dict[str, Any]], path: Path) -> Path:
    cols = columns(plan, rows)
    with Path(path).open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(c) is None else r.get(c) for c in cols])
    return Path(path)


def read_csv(path: Path) -> list[dict[str, str]]:
    with Path(path).open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def numeric(rows: list[dict[str, Any]], key: str) -> list[float]:
    """The column as floats (NaN where missing or not a number)."""
    out = []
    for r in rows:
        v = r.get(key)
        try:
            out.append(
                float(v) if v not in (None, "") and not isinstance(v, bool) else float("nan")
            )
        except (TypeError, ValueError):
            out.append(float("nan"))
    return out
