"""`duet sweep` and `duet tune`: their arguments and what they print."""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from pathlib import Path
from typing import Any

from server.sweep.spec import SweepError
from task_library.storage import PresetError


def _fail(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def _finite_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return x


def _cluster_args(s: argparse.ArgumentParser) -> None:
    s.add_argument("--address", help="tcp://HOST:PORT of an existing Dask scheduler "
                   "(default: a local cluster on 127.0.0.1)")  # fmt: skip
    s.add_argument("--workers", type=int, help="worker processes of the local cluster "
                   "(default: one per core)")  # fmt: skip
    s.add_argument("--seed", type=int, default=0, help="seed of the random samples (default 0)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a preset field in every variant")  # fmt: skip


def add_parsers(sub: Any) -> None:
    s = sub.add_parser("sweep", help="run a preset over a grid or random samples of settings")
    s.add_argument("preset")
    s.add_argument("--vary", action="append", required=True, metavar="KEY=SPEC",
                   help="a --set key and its values: 'a,b,c', 'LOW:HIGH:COUNT', "
                   "'normal:MEAN:STD' or 'uniform:LOW:HIGH'")  # fmt: skip
    s.add_argument("--out", help="output folder (default runs/sweep_PRESET); rerun to resume")
    s.add_argument("--samples", type=int, help="N random samples instead of the grid")
    s.add_argument("--map", action="append", metavar="KEY",
                   help="parameter on the outcome map's axes (twice; default: the first two)")  # fmt: skip
    s.add_argument("--objective", default="force_error_rms_n",
                   help="metric that ranks the worst variants (default force_error_rms_n)")  # fmt: skip
    s.add_argument("--no-run-files", action="store_true",
                   help="keep only the table, not each variant's metrics/telemetry/report")  # fmt: skip
    _cluster_args(s)
    s.set_defaults(func=cmd_sweep)

    t = sub.add_parser("tune", help="search gains for the best worst case over a robustness set")
    t.add_argument("preset")
    t.add_argument("--param", action="append", required=True, metavar="KEY=LOW:HIGH[:log]",
                   help="a gain to search and its range")  # fmt: skip
    t.add_argument("--robust-over", action="append", required=True, metavar="KEY=SPEC",
                   help="the robustness set, as sweep --vary")  # fmt: skip
    t.add_argument("--objective", required=True, help="metric, e.g. force_error_rms_n")
    t.add_argument("--direction", choices=["minimize", "maximize"],
                   help="default: maximize coverage/margins/manipulability, minimize the rest")  # fmt: skip
    t.add_argument("--limit", type=_finite_float,
                   help="a variant passes only with the metric within this limit")  # fmt: skip
    t.add_argument("--quantile", type=_finite_float, default=1.0,
                   help="aggregate over the robustness set: 1 = worst case (default), 0.9 = …")  # fmt: skip
    t.add_argument("--trials", type=int, default=20, help="Optuna trials (default 20)")
    t.add_argument("--samples", type=int,
                   help="random robustness samples (needed for distributions)")  # fmt: skip
    t.add_argument("--check-samples", type=int, default=None,
                   help="size of the fresh sample both presets are compared on (default: as "
                   "the robustness set)")  # fmt: skip
    t.add_argument("--out", help="output folder (default runs/tune_PRESET)")
    _cluster_args(t)
    t.set_defaults(func=cmd_tune)


def _bar(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="variant", file=sys.stderr, dynamic_ncols=True)


def cmd_sweep(args: argparse.Namespace) -> int:
    from server.sweep.cluster import default_workers, open_client
    from server.sweep.execute import RESULTS, pending, run_sweep
    from server.sweep.objective import Objective
    from server.sweep.plan import make_plan
    from server.sweep.report import worst, write_sweep_report
    from server.sweep.spec import parse_axes
    from server.sweep.table import write_csv

    try:
        axes = parse_axes(args.vary)
        plan = make_plan(args.preset, axes, base_sets=args.set, samples=args.samples,
                         seed=args.seed)  # fmt: skip
        objective = Objective.of(args.objective)
        keys = [a.key for a in axes]
        for k in args.map or []:
            if k not in keys:
                raise SweepError(f"--map {k}: not a swept key; one of {', '.join(keys)}")
        if args.map and len(args.map) > 2:
            raise SweepError("--map: at most two parameters")
        out = Path(args.out) if args.out else Path("runs") / f"sweep_{plan.preset.name}"
        print(f"{len(plan.variants)} variants ({plan.mode}) of {args.preset} → {out}")
        todo = pending(plan, out)
        if todo and args.address is None:
            n = args.workers or default_workers()
            print(f"starting a local Dask cluster on 127.0.0.1 ({n} worker processes)")
        bar = _bar(len(plan.variants), "sweep")

        def on_row(row: dict, finished: int, total: int) -> None:
            bar.n = finished
            bar.set_postfix_str(f"last: {row.get('outcome')}", refresh=True)

        # a sweep with nothing left to run (all resumed) needs no cluster
        cluster = open_client(address=args.address, workers=args.workers) if todo else (
            contextlib.nullcontext(None))  # fmt: skip
        try:
            with cluster as client:
                rows, ran = run_sweep(client, plan, out, on_row=on_row,
                                      write_runs=not args.no_run_files)  # fmt: skip
        except KeyboardInterrupt:
            bar.close()
            print(f"interrupted; {RESULTS} keeps the finished variants: rerun the same command "
                  "to resume", file=sys.stderr)  # fmt: skip
            return 130
        bar.close()
    except PresetError as e:
        return _fail(str(e))
    table = write_csv(plan, rows, out / "results.csv")
    report = write_sweep_report(plan, rows, out, objective=objective, map_over=args.map)
    counts: dict[str, int] = {}
    for r in rows:
        counts[str(r.get("outcome"))] = counts.get(str(r.get("outcome")), 0) + 1
    print(f"ran {ran}, resumed {len(rows) - ran}; outcomes: "
          + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))  # fmt: skip
    by_id = {v.id: v for v in plan.variants}
    for r in worst(rows, objective, 3):
        print(f"  worst: #{r['index']} {r.get('outcome')} {objective.metric}="
              f"{objective.value(r):.4g}  {plan.command(by_id[r['variant']])}")  # fmt: skip
    print(f"wrote {table}, {report}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from server.sweep.tune import TuneSettings, tune

    try:
        settings = TuneSettings.parse(args)
        result = tune(settings, out=sys.stdout)
    except PresetError as e:
        return _fail(str(e))
    return 0 if result.tuned_passes else 1
