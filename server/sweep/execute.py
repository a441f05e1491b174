"""Run a sweep's variants on a Dask client, streaming rows back as they finish, with resume.

Every finished variant is appended at once to `DIR/results.jsonl` (one JSON row per line), so an
interrupted sweep loses at most the variants that were running; the next call with the same DIR
reads the file and submits only the variants whose id is not in it. A variant's id hashes the
preset and its `--set`s, so changing the sweep never reuses a row that belongs to another run.
"""

from __future__ import annotations

import json
import math
import uuid
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from server.sweep.plan import SweepPlan, Variant
from server.sweep.task import run_variant

RESULTS = "results.jsonl"


def _json_safe(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def read_results(out_dir: Path) -> dict[str, dict[str, Any]]:
    """Rows already finished, by variant id; a torn last line (killed mid-write) is ignored."""
    path = Path(out_dir) / RESULTS
    rows: dict[str, dict[str, Any]] = {}
    if not path.is_file():
        return rows
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and "variant" in row:
            rows[row["variant"]] = row
    return rows


def variant_row(plan: SweepPlan, v: Variant, result: dict[str, Any]) -> dict[str, Any]:
    return {"variant": v.id, "index": v.index, **v.params, **result}


def stream(
    client: Any,
    plan: SweepPlan,
    variants: Iterable[Variant],
    *,
    out_dir: Path | None,
    write_runs: bool = True,
) -> Iterator[dict[str, Any]]:
    """Submit each variant as one Dask task; yield its row as it completes. Closing the
    generator early (a caller that has seen enough) cancels the tasks not yet finished."""
    variants = list(variants)
    if not variants:
        return
    from distributed import as_completed

    # One key per submission: the same variant submitted again (a later sweep, a repeated
    # trial) must not be matched to a task Dask still remembers or has just cancelled.
    batch = uuid.uuid4().hex[:8]
    futures = {}
    for v in variants:
        run_dir = str(Path(out_dir) / "runs" / v.id) if out_dir and write_runs else None
        fut = client.submit(
            run_variant,
            plan.preset_data,
            list(v.sets),
            base_dir=plan.base_dir,
            out_dir=run_dir,
            key=f"duet-variant-{v.id}-{batch}",
            pure=False,
        )
        futures[fut] = v
    try:
        for fut in as_completed(list(futures)):
            v = futures[fut]
            try:
                result = fut.result()
            except Exception as e:  # the run raised: a row with its error, not a lost sweep
                result = {"outcome": "error", "error": f"{type(e).__name__}: {e}"}
            yield variant_row(plan, v, result)
    finally:
        pending = [f for f in futures if not f.done()]
        if pending:
            client.cancel(pending)


def pending(plan: SweepPlan, out_dir: Path) -> int:
    """How many of the plan's variants have no row in out_dir yet."""
    done = read_results(out_dir)
    return sum(v.id not in done for v in plan.variants)


def run_sweep(
    client: Any,
    plan: SweepPlan,
    out_dir: Path,
    *,
    on_row: Callable[[dict[str, Any], int, int], None] | None = None,
    write_runs: bool = True,
) -> tuple[list[dict[str, Any]], int]:
    """All rows of the plan, in variant order, and how many were run now (the rest resumed).
    on_row(row, finished, total) is called after each variant, resumed ones first. `client`
    may be None when nothing is pending."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "sweep.json").write_text(json.dumps(plan.describe(), indent=2), encoding="utf-8")
    wanted = {v.id for v in plan.variants}
    done = {k: r for k, r in read_results(out_dir).items() if k in wanted}
    total = len(plan.variants)
    finished = 0
    for row in done.values():
        finished += 1
        if on_row:
            on_row(row, finished, total)
    todo = [v for v in plan.variants if v.id not in done]
    if todo and client is None:
        raise ValueError("run_sweep: variants are pending but no Dask client was given")
    path = out_dir / RESULTS
    torn = path.is_file() and not path.read_bytes().endswith(b"\n") and path.stat().st_size > 0
    with path.open("a", encoding="utf-8") as f:
        if torn:  # end the torn line, so the next row starts on its own
            f.write("\n")
        for row in stream(client, plan, todo, out_dir=out_dir, write_runs=write_runs):
            row = {k: _json_safe(v) for k, v in row.items()}
            f.write(json.dumps(row) + "\n")
            f.flush()
            done[row["variant"]] = row
            finished += 1
            if on_row:
                on_row(row, finished, total)
    return [done[v.id] for v in plan.variants], len(todo)
