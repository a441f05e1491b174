"""Sweep throughput: variants per minute on a loopback Dask LocalCluster of 1 and of 2 workers.

The same sweep (`duet sweep`'s planner and executor, each variant a `run_preset` writing its
metrics, telemetry and report) runs on a fresh cluster of each size. Each worker first imports
the simulation (a warm-up task per worker), so the figure is the steady rate, not the start-up;
the cluster start-up and warm-up are printed beside it. The ratio is the speed-up of the second
worker: near 2 on an idle 2-core machine, less when other processes share the cores.

Run: `.venv/bin/python benchmarks/bench_sweep.py [--variants N] [--preset NAME]` (default 8
variants of disc_single tracking 60 mm of the rim). Takes about a minute here.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from server.sweep.cluster import open_client
from server.sweep.execute import run_sweep
from server.sweep.plan import make_plan
from server.sweep.spec import parse_axes

SETS = [
    "moves.track.stop.closed_loop=false",
    "moves.track.stop.distance_mm=60",
    "moves.retract.stop.distance_mm=5",
]


def _warm() -> int:
    import server.session.runner  # noqa: F401  (MuJoCo, pinocchio, trimesh, matplotlib)

    return os.getpid()


def rate(preset: str, n_variants: int, workers: int) -> tuple[float, float, float]:
    """(variants per minute, cluster start-up + warm-up [s], sweep wall time [s])."""
    plan = make_plan(preset, parse_axes([f"cell.friction=0.05:0.3:{n_variants}"]), base_sets=SETS)
    t0 = time.perf_counter()
    with open_client(workers=workers) as client:
        client.wait_for_workers(workers)
        client.run(_warm)
        t1 = time.perf_counter()
        with tempfile.TemporaryDirectory() as d:
            rows, ran = run_sweep(client, plan, Path(d))
        t2 = time.perf_counter()
    assert ran == n_variants and all(r.get("outcome") != "error" for r in rows), rows
    return n_variants / (t2 - t1) * 60.0, t1 - t0, t2 - t1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", type=int, default=8)
    ap.add_argument("--preset", default="disc_single")
    a = ap.parse_args()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"{a.variants} variants of {a.preset} ({', '.join(SETS)})")  # fmt: skip
    results = {}
    for w in (1, 2):
        per_min, start, wall = rate(a.preset, a.variants, w)
        results[w] = per_min
        print(f"{w} worker{'s' if w > 1 else ' '}: {per_min:6.1f} variants/min "
              f"(sweep {wall:5.1f} s; cluster start + warm-up {start:4.1f} s)")  # fmt: skip
    print(f"ratio 2 workers / 1 worker: {results[2] / results[1]:.2f}")


if __name__ == "__main__":
    main()
