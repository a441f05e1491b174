"""What tracking needs of the collision model: the error at which orientation max passes 6°.

The simulated ball rides on the collision model, not on the part: where the model is a polygon
of chords inside the true outline, the contact normal the tracker follows jumps at every
vertex (by about sqrt(8 e / R) rad for a sagitta e on a radius R), though the part's own normal
turns smoothly. This benchmark measures what that does to tracking. For the seeded `ellipse`
family (`scenes.families`: the mesh and the seam exact; `collision_sagitta_m` makes the
collision prism a polygon inscribed in the outline whose chords stand that far inside it, the
vertices as far apart as that allows), each case of the generality suite
(`server.session.generality.run_case`: the `disc_single` gains, the realistic cell) is run with
the collision model off by e = 0 (exact), 0.01 … 2 mm, at 20 and 50 mm/s. Printed per case: the
model's measured error, outcome, coverage, force error RMS, orientation error RMS / max; then,
per speed, the largest e at which every seed still meets the suite's figures and the smallest at
which orientation max passes 6° — the bound tracking needs, against the check's present bound
(half the stylus radius, `server.session.setup.check_taught_path`).

Run: `PYTHONPATH=. .venv/bin/python benchmarks/bench_collision_bound.py [--seeds 2]
[--speeds 20 50] [--errors-mm 0 0.01 0.05 0.1 0.2 0.5 1 2] [--jobs 1]`.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from server.session.generality import Case, meets_figures, run_case

ERRORS_MM = (0.0, 0.01, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
STYLUS_BOUND_MM = 2.5  # half the 5 mm stylus ball: the check's bound today


def _run(job: tuple[int, float, float]) -> dict:
    seed, speed, e_mm = job
    row = run_case(Case("ellipse", seed, speed), collision_sagitta_m=e_mm / 1000.0)
    return {**row, "sagitta_mm": e_mm}


def _line(r: dict) -> str:
    return (
        f"{r['sagitta_mm']:>7.3f}{r['collision_error_max_mm']:>8.3f}{r['seed']:>5}"
        f"{r['speed_mm_s']:>6.0f}{r['min_radius_mm']:>7.1f}  {r['outcome']:<13}"
        f"{r['coverage']:>7.3f}{100 * r['force_error_rms']:>8.2f}"
        f"{r['orientation_error_rms_deg']:>8.2f}{r['orientation_error_max_deg']:>8.2f}  "
        f"{'pass' if meets_figures(r) else 'FAIL'}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2, help="ellipse seeds 0 … N−1")
    ap.add_argument("--speeds", type=float, nargs="+", default=[20.0, 50.0])
    ap.add_argument("--errors-mm", type=float, nargs="+", default=list(ERRORS_MM))
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args()
    jobs = [(s, v, e) for v in args.speeds for e in args.errors_mm for s in range(args.seeds)]
    print(
        f"{'e [mm]':>7}{'meas':>8}{'seed':>5}{'mm/s':>6}{'r_min':>7}  {'outcome':<13}"
        f"{'cover':>7}{'F rms%':>8}{'o rms°':>8}{'o max°':>8}  verdict"
    )
    t0, rows = time.perf_counter(), []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for k, r in enumerate(pool.map(_run, jobs), 1):
            rows.append(r)
            print(_line(r), f"  [{k}/{len(jobs)}]", flush=True)
    print(f"({len(rows)} runs in {time.perf_counter() - t0:.0f} s)")
    for v in args.speeds:
        at_v = [r for r in rows if r["speed_mm_s"] == v]
        ok = [
            e for e in args.errors_mm if all(meets_figures(r) for r in at_v if r["sagitta_mm"] == e)
        ]
        over = [
            e
            for e in args.errors_mm
            if any(r["orientation_error_max_deg"] > 6.0 for r in at_v if r["sagitta_mm"] == e)
        ]
        largest_ok = max((e for e in ok if all(e2 in ok for e2 in args.errors_mm if e2 <= e)),
                         default=None)  # fmt: skip
        print(
            f"{v:.0f} mm/s: every seed meets the figures up to e = "
            f"{'—' if largest_ok is None else f'{largest_ok:g} mm'}; orientation max passes 6° "
            f"from e = {'— (never)' if not over else f'{min(over):g} mm'} "
            f"(the check's bound today: {STYLUS_BOUND_MM:g} mm)"
        )
    sys.stdout.flush()


if __name__ == "__main__":
    main()
