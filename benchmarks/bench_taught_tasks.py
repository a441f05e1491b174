"""Tasks taught by one click on parts nobody tuned for: the proposal's two trackers side by side.

A click on a seam point of a built-in or seeded part (the point facing a given angle about the
part's axis, with the seam's outward normal: what the workbench's picking gives), proposed by
`task_library.proposal.propose_contour_task` at 20 and 50 mm/s, run headless with the proposal
as it comes (the curvature filter, `tracking.curvature_model = true`) and with the integral
feed-forward of the shipped presets instead. Printed per case: outcome, coverage, force error
RMS (fraction of the 20 N setpoint), orientation error RMS / max and the simulated time.

Run: `PYTHONPATH=. .venv/bin/python benchmarks/bench_taught_tasks.py [--jobs 2]`.
"""

from __future__ import annotations

import argparse
import math
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any, NamedTuple

import numpy as np

from scenes.workpieces import build_workpiece
from server.session.runner import run_preset
from task_library.proposal import propose_contour_task, taught_frame
from task_library.schema import Preset

TIP_RADIUS_M = 0.005  # the stylus ball


class Case(NamedTuple):
    workpiece: str
    params: dict[str, Any]
    holder: str
    click_angle_deg: float  # where on the seam the operator clicks, about the part's axis
    speed_mm_s: float
    curvature_model: bool


CASES = (  # (part, its parameters, holder, click angle)
    ("disc", {}, "table", 60.0),
    ("star", {"seed": 3}, "table", 200.0),
    ("ellipse", {"seed": 4}, "table", 120.0),
    ("ring_3d", {}, "part_arm", 60.0),
    ("profiled_ring", {"seed": 5}, "part_arm", 60.0),
)


def run_case(case: Case) -> dict[str, Any]:
    seam = build_workpiece(case.workpiece, **case.params).seam
    a = math.radians(case.click_angle_deg)
    P = seam.points_m
    facing = P[:, :2] @ np.array([math.cos(a), math.sin(a)]) / np.linalg.norm(P[:, :2], axis=1)
    k = int(np.argmax(facing))
    proposal = propose_contour_task(
        name="taught", workpiece=case.workpiece, workpiece_params=case.params,
        holder=case.holder, tip_radius_m=TIP_RADIUS_M,  # type: ignore[arg-type]
        T_wp_taught=taught_frame(P[k], seam.normals[k]), speed_mm_s=case.speed_mm_s,
    )  # fmt: skip
    data = proposal.preset.model_dump()
    data["moves"][1]["tracking"]["curvature_model"] = case.curvature_model
    metrics, _ = run_preset(Preset.model_validate(data))
    tr = metrics.get("tracking", {})
    return {
        **case._asdict(),
        "outcome": metrics["outcome"],
        "coverage": tr.get("coverage", 0.0),
        "force_error_rms": tr.get("force_error_rms_n", math.nan) / 20.0,
        "orientation_error_rms_deg": tr.get("orientation_error_rms_deg", math.nan),
        "orientation_error_max_deg": tr.get("orientation_error_max_deg", math.nan),
        "sim_time_s": metrics["sim_time_s"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    args = ap.parse_args()
    cases = [
        Case(wp, params, holder, angle, v, curv)
        for wp, params, holder, angle in CASES
        for v in (20.0, 50.0)
        for curv in (True, False)
    ]
    print(
        f"{'part':<24}{'holder':<10}{'mm/s':>5}  {'tracker':<10}{'outcome':<13}{'cover':>6}"
        f"{'F rms%':>8}{'o rms°':>8}{'o max°':>8}{'sim s':>7}"
    )
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for r in pool.map(run_case, cases):
            part = r["workpiece"] + "".join(f" {k}={v}" for k, v in r["params"].items())
            tracker = "curvature" if r["curvature_model"] else "integral"
            print(
                f"{part:<24}{r['holder']:<10}{r['speed_mm_s']:>5.0f}  {tracker:<10}"
                f"{r['outcome']:<13}{r['coverage']:>6.3f}{100 * r['force_error_rms']:>8.2f}"
                f"{r['orientation_error_rms_deg']:>8.2f}{r['orientation_error_max_deg']:>8.2f}"
                f"{r['sim_time_s']:>7.1f}",
                flush=True,
            )
    print(f"\n{len(cases)} runs in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
