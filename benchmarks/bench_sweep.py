"""Sweep throughput: variants per minute on 1 and 2 local workers and on a two-worker Dask cluster.

The same sweep (`duet sweep`'s planner and executor, each variant a `run_preset` writing its
metrics, telemetry and report, as `duet sweep` does) runs on

- a fresh loopback `LocalCluster` of 1 worker, then of 2 (`duet sweep --workers N`);
- a two-worker Dask cluster started here on loopback as separate processes — `dask scheduler`
  on 127.0.0.1 and `dask worker --nworkers 2` — reached by its address (`duet sweep --address`).

Each worker first loads the compiled kernels and prepares the sweep's cell once (a warm-up task
per worker: `compile_hot_path`, then the preset's run prepared, which builds its workpiece and
identifies its payload), so the figure is the steady rate, not the start-up; the start-up and
warm-up are printed beside it. The default axis varies the tracking gain, which leaves the cell
as it is: every variant of a worker reuses that worker's loaded kernels, its workpiece and the
payload identified for the cell (stored per cell in the sweep's `$DUET_CONFIG_DIR`, a
throw-away folder here, shared by the workers). `--axis cell.friction=0.05:0.3:N` varies the
cell instead (a cell and an identification per variant).

The ratio is the speed-up of the second worker: near 2 on an idle 2-core machine, less when
other processes share the cores — the load average is printed before and after each sweep:
quote it with the figures.

A variant's time on its worker is printed beside its loop's: with each run's files written
(metrics, telemetry, report, as `duet sweep` does by default) the report's plots are most of
it; `--no-run-files` measures the table-only sweep (`duet sweep --no-run-files`).

Run: `.venv/bin/python benchmarks/bench_sweep.py [--variants N] [--preset NAME] [--axis A]
[--no-run-files]` (default 12 variants of disc_single tracking 60 mm of the rim). About two
minutes here.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import signal
import socket
import statistics
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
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
BIN = Path(__file__).resolve().parents[1] / ".venv" / "bin"


def _warm(preset: str, sets: list[str]) -> int:
    """On a worker: the kernels loaded, the preset's cell prepared (workpiece, identification),
    the report's plotting library imported."""
    import server.session.report  # noqa: F401  (matplotlib: every variant writes a report)
    from server.session.setup import prepare
    from server.session.warmup import compile_hot_path
    from task_library.overrides import apply_overrides
    from task_library.storage import load

    compile_hot_path()
    prepare(apply_overrides(load(preset), sets))
    return os.getpid()


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load {one:.2f}/{five:.2f} (1/5 min)"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def dask_cluster_on_loopback(workers: int) -> Iterator[str]:
    """`dask scheduler` and `dask worker --nworkers N` (one thread each) on 127.0.0.1, as one
    would start them by hand; yields the scheduler's address; ends the processes it started."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [
        subprocess.Popen(
            [
                str(BIN / "dask"),
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--dashboard-address",
                "127.0.0.1:0",
            ],
            start_new_session=True,
            **quiet,
        ),
        subprocess.Popen(
            [
                str(BIN / "dask"),
                "worker",
                address,
                "--nworkers",
                str(workers),
                "--nthreads",
                "1",
                "--host",
                "127.0.0.1",
                "--no-dashboard",
            ],
            start_new_session=True,
            **quiet,
        ),
    ]
    try:
        yield address
    finally:
        for p in reversed(procs):  # the workers first, then the scheduler
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def rate(
    preset: str, axis: str, workers: int, *, address: str | None = None, write_runs: bool = True
) -> dict[str, float]:
    """Variants per minute, the start-up + warm-up and the sweep's wall time [s]."""
    plan = make_plan(preset, parse_axes([axis]), base_sets=SETS)
    n = len(plan.variants)
    t0 = time.perf_counter()
    with open_client(workers=None if address else workers, address=address) as client:
        client.wait_for_workers(workers, timeout=120)
        pids = client.run(_warm, preset, SETS)
        assert len(set(pids.values())) == workers, pids
        t1 = time.perf_counter()
        with tempfile.TemporaryDirectory() as d:
            rows, ran = run_sweep(client, plan, Path(d), write_runs=write_runs)
        t2 = time.perf_counter()
    assert ran == n and all(r.get("outcome") != "error" for r in rows), rows
    per_worker = {}
    for r in rows:
        per_worker[r["worker"]] = per_worker.get(r["worker"], 0) + 1
    return {
        "variant_s": statistics.median(r["elapsed_s"] for r in rows),
        "loop_s": statistics.median(r["wall_time_s"] for r in rows),
        "per_min": n / (t2 - t1) * 60.0,
        "start_s": t1 - t0,
        "wall_s": t2 - t1,
        "spread": " ".join(str(c) for c in sorted(per_worker.values(), reverse=True)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", type=int, default=12)
    ap.add_argument("--preset", default="disc_single")
    ap.add_argument("--axis", default=None, help="default: moves.track.tracking.gain_per_s")
    ap.add_argument("--no-run-files", action="store_true",
                    help="as duet sweep --no-run-files: the table only, no run's metrics, "
                    "telemetry and report")  # fmt: skip
    a = ap.parse_args()
    axis = a.axis or f"moves.track.tracking.gain_per_s=6:10:{a.variants}"
    if shutil.which(str(BIN / "dask")) is None:
        raise SystemExit(f"{BIN / 'dask'} missing: pip install 'dask[distributed]'")
    config = tempfile.mkdtemp(prefix="duet_bench_sweep_")  # the workers inherit it
    os.environ["DUET_CONFIG_DIR"] = config
    files = "the table only (--no-run-files)" if a.no_run_files else "each run's files written"
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; {a.preset}, "
          f"{axis} ({', '.join(SETS)}); {files}; {_load()}")  # fmt: skip
    results = {}
    cases = [("1 local worker", 1, False), ("2 local workers", 2, False),
             ("2-worker Dask cluster, loopback", 2, True)]  # fmt: skip
    for label, w, external in cases:
        before = _load()
        if external:
            with dask_cluster_on_loopback(w) as address:
                r = rate(a.preset, axis, w, address=address, write_runs=not a.no_run_files)
        else:
            r = rate(a.preset, axis, w, write_runs=not a.no_run_files)
        results[label] = r["per_min"]
        print(f"{label:<33}{r['per_min']:6.1f} variants/min (sweep {r['wall_s']:5.1f} s, "
              f"variants per worker {r['spread']}; a variant {r['variant_s']:.2f} s on its "
              f"worker, its loop {r['loop_s']:.2f} s; start + warm-up {r['start_s']:4.1f} s; "
              f"{before} → {_load()})")  # fmt: skip
    one = results["1 local worker"]
    print(
        f"ratio 2 local workers / 1: {results['2 local workers'] / one:.2f}; "
        f"2-worker Dask cluster / 1: {results['2-worker Dask cluster, loopback'] / one:.2f}"
    )
    shutil.rmtree(config, ignore_errors=True)


if __name__ == "__main__":
    main()
