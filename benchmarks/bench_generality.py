"""The generality suite: seeded parts nobody tuned for, tracked at 20 and 50 mm/s.

Families (`scenes.families`): star-shaped outlines with concave valleys, ellipses of varying
aspect, steep open walls with a wavy face, and rings of varying cross-section held by the part
arm. Each part has an analytic ground-truth seam; the presets copy the shipped ones
(`server.session.generality`). Printed per shape: smallest radius of the seam, outcome,
coverage, force error RMS / max (fraction of the 20 N setpoint) and orientation error RMS / max
of the task normal against the seam normal, the lowest speed override and the mean speed
[mm/s] over the tracking phase; then the verdict of issue 14's figures on the shapes
whose smallest radius is ≥ 25 mm (completed, coverage ≥ 0.99, force RMS ≤ 5 %, orientation
RMS ≤ 2°, max ≤ 6°).

Run: `PYTHONPATH=. .venv/bin/python benchmarks/bench_generality.py [--seeds 3] [--speeds 20 50]
[--families star ellipse wall profiled_ring] [--jobs 1] [--json FILE]`.

`--open-walls`: instead, tasks taught by a click on open walls (issue 27 item 1,
`server.session.generality.OPEN_WALL_SHAPES`: a straight wall, a curved one and the sinusoidal
benchmark wall with slopes to 57.5°), proposed as the workbench proposes them
(`task_library.proposal`, open contour) and run on the realistic cell: per shape, speed and seed
(the seed draws the click point — on the sinusoidal wall the start of a slope — and the
direction) the end is, in turn, a second click 200 mm on, a distance of 200 mm, or the contour's
end. Printed: outcome, the track move's reason, coverage of the taught stretch, force error RMS,
orientation error RMS / max over the stretch, and the whole run's orientation max (round a
wall's end the frame turns away from the seam's last normal, which there judges nothing).

`--on-side`: instead, parts lying on their side (issue 27 item 2,
`server.session.generality.ON_SIDE_SHAPES`: a disc and a seeded ellipse on the table, the seeded
profiled ring and a seeded elliptical ring with a hole in the part arm, each with its axis along
+y; `--shapes` picks some), clicked at a seeded point of the
seam: the axis proposed from the part (`scenes.axis.propose_axis`), the part placed upright in
its holder (`task_library.proposal.upright_in_holder`), the closed contour round the axis.
Printed: the axis and where it came from, outcome, coverage, force error RMS, orientation error
RMS / max, the angle between the taught frame's y as the controller ran it and the part's axis;
seeds the suite was built on (`ON_SIDE_TUNED_SEEDS`) and the others are counted apart. With
`--lying`, also the way not taken: the disc left lying on the table, the stylus along −n̂.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor

from scenes.families import FAMILIES
from server.session.generality import (
    JUDGED_MIN_RADIUS_MM,
    ON_SIDE_SHAPES,
    ON_SIDE_TUNED_SEEDS,
    OPEN_WALL_ENDS,
    OPEN_WALL_SHAPES,
    Case,
    OnSideCase,
    OpenWallCase,
    meets_figures,
    meets_open_wall_figures,
    run_case,
    run_lying_case,
    run_on_side_case,
    run_open_wall_case,
)


def _row(r: dict) -> str:
    judged = r["min_radius_mm"] >= JUDGED_MIN_RADIUS_MM
    verdict = ("pass" if meets_figures(r) else "FAIL") if judged else "(r<25)"
    return (
        f"{r['family']:<14}{r['seed']:>4}{r['speed_mm_s']:>6.0f}{r['min_radius_mm']:>8.1f}"
        f"  {r['outcome']:<13}{r['coverage']:>7.3f}{100 * r['force_error_rms']:>8.2f}"
        f"{100 * r['force_error_max']:>8.1f}{r['orientation_error_rms_deg']:>8.2f}"
        f"{r['orientation_error_max_deg']:>8.2f}{r['speed_override_min']:>7.2f}"
        f"{r['speed_mean_mm_s']:>7.1f}  {verdict}"
    )


def _open_row(r: dict) -> str:
    return (
        f"{r['shape']:<11}{r['seed']:>4}{r['speed_mm_s']:>6.0f}  {r['end']:<12}"
        f"{r['slope_at_click_deg']:>6.1f}  {r['outcome']:<13}{r['stretch_coverage']:>7.3f}"
        f"{100 * r['force_error_rms']:>8.2f}{r['orientation_error_rms_deg']:>8.2f}"
        f"{r['orientation_error_max_deg']:>8.2f}{r['run_orientation_error_max_deg']:>8.2f}"
        f"{r['speed_mean_mm_s']:>7.1f}  {'pass' if meets_open_wall_figures(r) else 'FAIL'}  "
        f"{r['track_reason']}"
    )


def _open_walls(args) -> None:
    cases = [
        (OpenWallCase(shape, seed, v), OPEN_WALL_ENDS[seed % len(OPEN_WALL_ENDS)])
        for v in args.speeds
        for shape in OPEN_WALL_SHAPES
        for seed in range(args.seeds)
    ]
    print(
        f"{'wall':<11}{'seed':>4}{'mm/s':>6}  {'end':<12}{'slope°':>6}  {'outcome':<13}"
        f"{'cover':>7}{'F rms%':>8}{'o rms°':>8}{'o max°':>8}{'run max':>8}{'v mean':>7}"
        "  verdict  track move's reason"
    )
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for r in pool.map(run_open_wall_case, [c for c, _ in cases], [e for _, e in cases]):
            rows.append(r)
            print(_open_row(r), flush=True)
    passed = sum(meets_open_wall_figures(r) for r in rows)
    print(
        f"\n{passed} of {len(rows)} open-wall tasks meet the figures (completed, stretch "
        f"coverage ≥ 0.99, force RMS ≤ 5 %, orientation ≤ 2° RMS / 6° max) "
        f"({len(rows)} runs in {time.perf_counter() - t0:.0f} s)"
    )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(rows, f, indent=1)


def _side_row(r: dict) -> str:
    axis = "".join("xyz"[i] for i, v in enumerate(r["axis"]) if abs(v) > 0.9) or "?"
    return (
        f"{r['shape']:<11}{r['seed']:>4}{r['speed_mm_s']:>6.0f}{r['min_radius_mm']:>7.1f}"
        f"  {r['holder']:<9}{axis:>2} "
        f"{r['axis_source']:<11}{r['outcome']:<13}{r['coverage']:>7.3f}"
        f"{100 * r['force_error_rms']:>8.2f}{r['orientation_error_rms_deg']:>8.2f}"
        f"{r['orientation_error_max_deg']:>8.2f}{r.get('taught_y_axis_deg', float('nan')):>8.3f}"
        f"{r['speed_mean_mm_s']:>7.1f}  {'pass' if meets_figures(r) else 'FAIL'}"
    )


def _on_side(args) -> None:
    cases = [
        OnSideCase(shape, seed, v)
        for v in args.speeds
        for shape in args.shapes
        for seed in range(args.seeds)
    ]
    print(
        f"{'part':<11}{'seed':>4}{'mm/s':>6}{'r_min':>7}  {'holder':<9}{'axis':>4} {'from':<10}"
        f"{'outcome':<13}"
        f"{'cover':>7}{'F rms%':>8}{'o rms°':>8}{'o max°':>8}{'y∠axis°':>8}{'v mean':>7}  verdict"
    )
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for r in pool.map(run_on_side_case, cases):
            rows.append(r)
            print(_side_row(r), flush=True)
    for label, tuned in (("seeds built on", True), ("seeds not tuned on", False)):
        part = [r for r in rows if (r["seed"] in ON_SIDE_TUNED_SEEDS) == tuned]
        if part:
            seeds = sorted({r["seed"] for r in part})
            print(
                f"{label} ({', '.join(map(str, seeds))}): {sum(meets_figures(r) for r in part)} "
                f"of {len(part)} meet the figures (completed, coverage ≥ 0.99, force RMS ≤ 5 %, "
                "orientation ≤ 2° RMS / 6° max)"
            )
    print(f"({len(rows)} runs in {time.perf_counter() - t0:.0f} s)")
    if args.lying:  # the way not taken: the disc left lying, the stylus along −n̂
        print("\nthe disc left lying on the table, stylus along −n̂, one arm turning about y:")
        for where in ("facing", "top"):
            for v in args.speeds:
                r = run_lying_case(where, v)
                print(f"  clicked {where:<7}{v:>4.0f} mm/s  {r['outcome']:<12} coverage "
                      f"{r['coverage']:.3f}  ({r['reason']})", flush=True)  # fmt: skip
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(rows, f, indent=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="seeds 0 … N−1 per family")
    ap.add_argument("--speeds", type=float, nargs="+", default=[20.0, 50.0])
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=list(FAMILIES))
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--json", help="also write the rows to this file")
    ap.add_argument(
        "--integral-feedforward",
        action="store_true",
        help="the shipped presets' tracker (integral feed-forward) instead of the curvature filter",
    )
    ap.add_argument(
        "--open-walls",
        action="store_true",
        help="tasks taught by a click on open walls (straight, curved, sinusoidal) instead",
    )
    ap.add_argument(
        "--on-side",
        action="store_true",
        help="tasks taught by a click on parts lying on their side (table and part arm) instead",
    )
    ap.add_argument(
        "--shapes",
        nargs="+",
        default=list(ON_SIDE_SHAPES),
        choices=list(ON_SIDE_SHAPES),
        help="with --on-side: the parts to run",
    )
    ap.add_argument(
        "--lying",
        action="store_true",
        help="with --on-side: also the disc left lying on the table, stylus along −n̂",
    )
    args = ap.parse_args()
    if args.on_side:
        _on_side(args)
        return
    if args.open_walls:
        _open_walls(args)
        return
    cases = [Case(f, s, v) for v in args.speeds for f in args.families for s in range(args.seeds)]
    print(
        f"{'shape':<14}{'seed':>4}{'mm/s':>6}{'r_min':>8}  {'outcome':<13}{'cover':>7}"
        f"{'F rms%':>8}{'F max%':>8}{'o rms°':>8}{'o max°':>8}{'ovr':>7}{'v mean':>7}  verdict"
    )
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        flags = [not args.integral_feedforward] * len(cases)
        for r in pool.map(run_case, cases, flags):
            rows.append(r)
            print(_row(r), flush=True)
    judged = [r for r in rows if r["min_radius_mm"] >= JUDGED_MIN_RADIUS_MM]
    passed = sum(meets_figures(r) for r in judged)
    print(
        f"\n{passed} of {len(judged)} shapes with r_min ≥ {JUDGED_MIN_RADIUS_MM:g} mm meet the "
        f"figures ({len(rows)} runs in {time.perf_counter() - t0:.0f} s)"
    )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
