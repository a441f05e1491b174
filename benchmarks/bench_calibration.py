"""Error budget of the base calibration: one error source at a time, then all together.

Each row runs the whole routine (`duet calibrate`'s: MuJoCo touches through the control loop) on
the realistic cell with every error source off but the row's own, over the seeds given (the
seed draws the encoder zeros, the sensor's noise and the random base offset). It prints the
translation and rotation error against the simulated truth (median, max over the seeds), the
translation error against the truth as both arms' A1 encoder zeros let any calibration see it
(each A1 turns all its arm measures about its base's z axis: unobservable), the reported 95 %
bound, and how often the truth lay within it. The last row is the default realistic
cell with a random base offset of up to 10 mm / 2°: what `duet calibrate` meets on a cell set up
by tape measure.

Run: `.venv/bin/python benchmarks/bench_calibration.py [SEED ...] [--jobs N] [--rows a,b]`
(default seeds 0-19, 2 processes; about 3-4 s of CPU per calibration). A progress bar goes to
stderr. No accepted calibration or identification is used (a temporary config folder).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

# every source off: the sensor ideal, the model exact, the sphere its nominal size, no offset
OFF = [
    "cell.sensor.scale=0",
    "cell.sensor_noise_n=0",
    "cell.model_error.compliance_fraction=0",
    "cell.model_error.joint_offset_deg=0",
    "cell.model_error.tool_extra_mass_g=0",
    "sphere_radius_tolerance_mm=0",
]
DEFAULT = {  # the realistic cell's value of each source
    "sensor": ["cell.sensor.scale=1"],
    "compliance": ["cell.model_error.compliance_fraction=0.1"],
    "encoders": ["cell.model_error.joint_offset_deg=0.01"],
    "payload": ["cell.model_error.tool_extra_mass_g=120"],
    "sphere": ["sphere_radius_tolerance_mm=0.02"],
}


def offset_sets(seed: int) -> list[str]:
    return [
        "cell.part_arm_base_offset.random_mm=10",
        "cell.part_arm_base_offset.random_deg=2",
        f"cell.part_arm_base_offset.random_seed={seed}",
    ]


ROWS: dict[str, str] = {
    "none": "every source off",
    "sensor": "F/T sensor bias, drift, noise (scale 1)",
    "compliance": "compliance 10 % stiffer than its model",
    "encoders": "encoder zeros 0.01 deg RMS",
    "payload": "tool 120 g heavier than its catalogue",
    "sphere": "sphere radius +-0.02 mm",
    "offset": "base offset 10 mm / 2 deg",
    "all": "all of them (realistic cell + offset)",
}


def row_sets(row: str, seed: int) -> list[str]:
    sets = [*OFF, f"cell.seed={seed}"]
    if row == "all":
        for v in DEFAULT.values():
            sets += v
        return sets + offset_sets(seed)
    if row == "offset":
        return sets + offset_sets(seed)
    return sets + DEFAULT.get(row, [])


def run_one(row: str, seed: int) -> dict:
    from server.session.calibration import CalibrationError, run_calibration
    from server.session.calibration_runner import calibration_spec

    spec = calibration_spec(row_sets(row, seed), None, None)
    try:
        result = run_calibration(spec)
    except CalibrationError as e:
        return {"row": row, "seed": seed, "error": str(e)}
    dt_mm, dr_deg = result.error_vs_truth
    s = result.summary()
    bound = s.get("bound_95", {})
    seen = s.get("error_vs_truth_seen", {})
    return {
        "row": row,
        "seed": seed,
        "dt_mm": dt_mm,
        "dr_deg": dr_deg,
        "seen_mm": seen.get("translation_mm", math.nan),
        "bound_mm": bound.get("translation_mm", math.nan),
        "bound_deg": bound.get("rotation_deg", math.nan),
    }


def _init(config_dir: str) -> None:
    os.environ["DUET_CONFIG_DIR"] = config_dir


def _fmt(v: list[float], digits: int) -> str:
    if not v:
        return "-"
    return f"{np.median(v):.{digits}f} / {np.max(v):.{digits}f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seeds", nargs="*", type=int, help="seeds (default 0-19)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--rows", default=",".join(ROWS), help="comma-separated: " + ", ".join(ROWS))
    a = ap.parse_args()
    seeds = a.seeds or list(range(20))
    rows = [r.strip() for r in a.rows.split(",") if r.strip()]
    for r in rows:
        if r not in ROWS:
            ap.error(f"unknown row {r!r}: one of {', '.join(ROWS)}")
    from tqdm import tqdm

    results: dict[str, list[dict]] = {r: [] for r in rows}
    with tempfile.TemporaryDirectory() as config_dir:
        with ProcessPoolExecutor(a.jobs, initializer=_init, initargs=(config_dir,)) as pool:
            futs = [pool.submit(run_one, r, s) for r in rows for s in seeds]
            for f in tqdm(
                as_completed(futs), total=len(futs), file=sys.stderr, desc="calibrations"
            ):
                res = f.result()
                results[res["row"]].append(res)
    print(f"seeds {seeds[0]}..{seeds[-1]} ({len(seeds)}); error against the simulated truth")
    head = (
        f"{'source':<11} {'what':<40} {'translation mm':>16} {'rotation deg':>16} "
        f"{'w/o A1 zeros mm':>16} {'bound mm':>14} {'in 95% bound':>12} {'failed':>6}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        ok = [x for x in results[r] if "error" not in x]
        dt = [x["dt_mm"] for x in ok]
        dr = [x["dr_deg"] for x in ok]
        held = [
            x["dt_mm"] <= x["bound_mm"] and x["dr_deg"] <= x["bound_deg"]
            for x in ok
            if math.isfinite(x["bound_mm"])
        ]
        inside = f"{sum(held)}/{len(held)}" if held else "-"
        seen = [x["seen_mm"] for x in ok if math.isfinite(x["seen_mm"])]
        bound = [x["bound_mm"] for x in ok if math.isfinite(x["bound_mm"])]
        print(
            f"{r:<11} {ROWS[r]:<40} {_fmt(dt, 3):>16} {_fmt(dr, 4):>16} {_fmt(seen, 3):>16} "
            f"{_fmt(bound, 2):>14} {inside:>12} {len(results[r]) - len(ok):>6}"
        )
    print(
        "(median / max over the seeds; 'w/o A1 zeros': against the truth turned by both arms' "
        "A1 encoder zeros, which no calibration can observe)"
    )
    for r in rows:
        for x in sorted(results[r], key=lambda x: x["seed"]):
            if "error" in x:
                print(f"  {r} seed {x['seed']}: {x['error']}")


if __name__ == "__main__":
    main()
