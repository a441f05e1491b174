"""The figures a live run shows while it goes, one sample per snapshot, by the rules of
`metrics.py` applied to the latest control period (so the panel and metrics.json say the same
thing; the panel's RMS and max are over the snapshots it saw, metrics.json's over every tick).

- orientation error: the angle between the task's normal axis (the force-controlled translation
  the tracker uses, pointing where the tool pushes) and the seam's inward normal at the seam point
  nearest to the tool point — in a tracking move, in contact, on a part with a seam and a cell
  with the simulation's truth;
- cutting-force error: in a move whose feed is adapted (deburring), while the cutter cuts, the
  force resisting the feed (tool on part along the feed direction) minus the move's
  `cutting_force_n`.

None where the figure does not apply now.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from server.control.feed import AXIS_INDEX
from server.control.move import normal_axis


def orientation_error_deg(run: Any, tel: Any, i: int, move: Any, has_truth: bool) -> float | None:
    seam = run.workpiece.seam
    if i < 0 or seam is None or not has_truth or move.spec.tracking.mode == "off":
        return None
    if tel.cols["contact_true"][i, 0] < 0.5:
        return None
    sp = tel.cols["setpoint"][i]
    fm = tel.cols["force_mask"][i] > 0.5
    axis = normal_axis(fm.tolist(), sp.tolist())
    if axis is None:
        return None
    R_task = tel.cols["task_R_world"][i].reshape(3, 3)
    n_task = R_task[:, axis] * np.sign(sp[axis])
    T_wp = tel.cols["T_world_workpiece_true"][i]
    R_wp = T_wp[:9].reshape(3, 3)
    p_wp_world = T_wp[9:12]
    tool = tel.cols["tool_point_true_world_m"][i]
    p = R_wp.T @ (tool - p_wp_world)  # the tool point in the workpiece frame
    k = int(np.argmin(np.sum((seam.points_m - p) ** 2, axis=1)))
    n_seam = -(R_wp @ seam.normals[k])
    return float(np.rad2deg(np.arccos(np.clip(float(n_task @ n_seam), -1.0, 1.0))))


def cutting_force_error_n(tel: Any, i: int, move: Any) -> float | None:
    feed = move.spec.feed
    if i < 0 or feed is None or not feed.enabled:
        return None
    cutting = tel.cols["cutting_force_true_world_n"][i]
    if float(np.linalg.norm(cutting)) <= 1e-9:
        return None
    axis = AXIS_INDEX[feed.axis]
    sign = np.sign(tel.cols["setpoint"][i, axis])
    feed_dir = tel.cols["task_R_world"][i].reshape(3, 3)[:, axis] * sign
    f_on_wp = tel.cols["contact_force_true_world_n"][i] - cutting
    return float(f_on_wp @ feed_dir) - float(feed.cutting_force_n)
