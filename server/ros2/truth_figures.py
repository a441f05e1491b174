"""The truth figures a plant can give on its own, from its cell's truth of each period.

The plant does not see the controller's moves or task frame, so these are the plant's view:
the coverage of the seam by the true tool point in contact (`metrics.seam_coverage`, the same
rule as a run's), and the true contact force along the seam's true normal against the tracking
move's normal setpoint, from 0.5 s after the first contact to 0.5 s before the last. The exact
figures of a run (its tracking phase, its task normal) come from joining the run's telemetry with
the plant's truth: `server.ros2.scoring`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scenes.arms import TOOLS
from server.cell import truth as tr
from server.session.metrics import TRACKING_SETTLE_S, seam_coverage


def tracking_setpoint_n(run) -> float | None:
    """|normal force setpoint| of the first tracking move (None: the preset has none)."""
    for m in run.moves:
        if m.spec.tracking.mode != "off" and m.normal_axis is not None:
            return float(abs(m.setpoint[m.normal_axis]))
    return None


def plant_truth_figures(run, truth: np.ndarray, time_s: np.ndarray) -> dict[str, Any]:
    out: dict[str, Any] = {
        "phase": "from 0.5 s after the first true contact to 0.5 s before the last (the plant's own view)"
    }
    if len(truth) == 0:
        return out
    contact = truth[:, tr.CONTACT] > 0.5
    out["contact_periods"] = int(contact.sum())
    if not contact.any():
        return out
    T = truth[:, tr.T_WORKPIECE : tr.CONTACT].reshape(-1, 4, 4)
    R, o = T[:, :3, :3], T[:, :3, 3]
    p = truth[:, tr.TOOL_POINT : tr.TOOL_POINT + 3]
    p_wp = np.einsum("nji,nj->ni", R, p - o)
    seam = run.workpiece.seam
    tool = TOOLS[run.preset.cell.tool]
    idx = None
    if seam is not None:
        cov, _ = seam_coverage(seam, p_wp[contact], tool.tip_radius_m)
        out["coverage"] = cov
    first = int(np.argmax(contact))
    last = len(contact) - 1 - int(np.argmax(contact[::-1]))
    phase = np.zeros(len(contact), dtype=bool)
    phase[first : last + 1] = True
    # the moves are the controller's: the settle taken at both ends (approach, retract)
    phase &= (time_s >= time_s[first] + TRACKING_SETTLE_S) & (
        time_s <= time_s[last] - TRACKING_SETTLE_S
    )
    f_set = tracking_setpoint_n(run)
    if not phase.any() or f_set is None:
        return out
    f_on_part = (
        truth[phase, tr.FORCE_WORLD : tr.DEFLECTION] - truth[phase, tr.CUTTING : tr.CLEARANCE]
    )
    if seam is not None:
        _, idx = seam_coverage(seam, p_wp[phase], tool.tip_radius_m)
        n_world = -np.einsum("nij,nj->ni", R[phase], seam.normals[idx])
        f_n = np.sum(f_on_part * n_world, axis=1)
    else:
        f_n = np.linalg.norm(f_on_part, axis=1)
    err = f_n - f_set
    out.update(
        force_setpoint_n=f_set,
        phase_periods=int(phase.sum()),
        contact_force_error_rms_n=float(np.sqrt(np.mean(err**2))),
        contact_force_error_max_n=float(np.max(np.abs(err))),
        contact_ratio=float(np.mean(contact[phase])),
    )
    return out
