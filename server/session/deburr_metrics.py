"""Deburring figures of a run, from simulation truth (the controller only ever saw forces).

The *cutting force* an operator sets is the force the tool exerts along its feed — cutting plus
contact friction, what a force sensor on the spindle reads and what the feed law regulates. Its
error is judged where the feed law is in its range: the cutter is cutting and the commanded feed
is below its maximum (at maximum feed there is too little burr to load the cutter: nothing to
regulate). `edge` samples are those over burr at least 10 % of the largest, so that the slivers
where the burr starts and ends do not decide the force range.

The residual burr is the plant's burr map after the run (`server/cell/cutting.py`: the burr
carries the cutter and is cut only as fast as the thrust allows): max and RMS over the cells that
carried burr, and over the stretch the cutter's centre passed while cutting (`passed`: what it
left behind, not what it never reached).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial import cKDTree

from server.control.feed import AXIS_INDEX
from server.session.telemetry import tool_points_in_workpiece

if TYPE_CHECKING:
    from server.session.loop import Session

_EDGE_FRACTION = 0.1
_FEED_AT_MAX = 0.98  # a commanded feed above this fraction of the maximum counts as saturated


def _rms_mm(h_m: np.ndarray) -> float:
    return float(np.sqrt(np.mean(h_m**2)) * 1000.0) if h_m.size else 0.0


def deburring_phase(session: Session, tracking: np.ndarray) -> np.ndarray:
    """Tracking-phase samples of a run with the cutting process on."""
    return tracking if session.run.cell.process is not None else np.zeros_like(tracking)


@dataclass(frozen=True)
class DeburrSamples:
    """Per tick of the deburring phase."""

    s_m: np.ndarray  # where along the edge the cutter is (arc length of the burr map)
    feed_m_s: np.ndarray  # measured speed along the feed direction
    feed_cmd_m_s: np.ndarray  # the feed the controller commanded
    force_n: np.ndarray  # force the tool exerts along the feed (cutting + friction), truth
    cutting: np.ndarray  # bool: the cutter is cutting
    burr_before_m: np.ndarray  # initial burr height where the cutter is
    time_s: np.ndarray


def deburring_samples(session: Session, phase: np.ndarray) -> DeburrSamples:
    tel, moves, burr = session.telemetry, session.run.moves, session.run.cell.process.burr
    mi = tel["move_index"][phase].astype(int)
    axis = np.array([AXIS_INDEX[moves[k].spec.feed.axis] for k in mi], dtype=int)
    rows = np.arange(len(mi))
    sign = np.sign(tel["setpoint"][phase][rows, axis])
    R = tel["task_R_world"][phase].reshape(-1, 3, 3)
    feed_dir = R[rows, :, axis] * sign[:, None]  # world
    # tool on workpiece along the feed: contact (friction) + the reaction of the cutting force
    f_on_wp = tel["contact_force_true_world_n"][phase] - tel["cutting_force_true_world_n"][phase]
    near = cKDTree(burr.points_m).query(tool_points_in_workpiece(tel, phase))[1]
    return DeburrSamples(
        s_m=burr.s_m[near],
        feed_m_s=tel["twist_meas_task"][phase][rows, axis] * sign,
        feed_cmd_m_s=tel["twist_cmd_task"][phase][rows, axis] * sign,
        force_n=np.sum(f_on_wp * feed_dir, axis=1),
        cutting=np.linalg.norm(tel["cutting_force_true_world_n"][phase], axis=1) > 1e-9,
        burr_before_m=burr.initial_m[near],
        time_s=tel["time_s"][phase],
    )


def deburring_metrics(session: Session, phase: np.ndarray) -> dict[str, Any] | None:
    process = session.run.cell.process
    if process is None or not phase.any():
        return None
    moves, burr = session.run.moves, process.burr
    d = deburring_samples(session, phase)
    f_resist, feed, feed_cmd, cutting, h0 = (
        d.force_n,
        d.feed_m_s,
        d.feed_cmd_m_s,
        d.cutting,
        d.burr_before_m,
    )
    mi = session.telemetry["move_index"][phase].astype(int)
    h_max = float(burr.initial_m.max())
    edge = cutting & (h0 >= _EDGE_FRACTION * h_max) if h_max > 0 else cutting
    out: dict[str, Any] = {
        "cutting_force_setpoint_n": None,
        "cutting_force_rms_error_n": None,
        "cutting_force_max_error_n": None,
        "regulated_fraction": None,
        "cutting_force_min_n": float(np.min(f_resist[edge])) if edge.any() else 0.0,
        "cutting_force_max_n": float(np.max(f_resist[edge])) if edge.any() else 0.0,
        "feed_min_m_s": float(np.min(feed[cutting])) if cutting.any() else None,
        "feed_max_m_s": float(np.max(feed[cutting])) if cutting.any() else None,
        "residual_burr_max_mm": float(burr.height_m.max() * 1000.0),
        "residual_burr_rms_mm": _rms_mm(burr.height_m[burr.initial_m > 0.0]),
        "residual_burr_passed_max_mm": None,
        "residual_burr_passed_rms_mm": None,
        "removed_fraction": float(1.0 - burr.height_m.sum() / burr.initial_m.sum())
        if burr.initial_m.sum() > 0
        else 1.0,
        "cycle_time_s": 0.0,
        "feed_at_max_burr_m_s": None,
        "feed_at_min_burr_m_s": None,
    }
    if cutting.any():
        t = d.time_s[cutting]
        out["cycle_time_s"] = float(t[-1] - t[0])
        # the stretch the cutter's centre went along while cutting (ahead of it: not yet cut)
        s_cut = d.s_m[cutting]
        passed = (burr.s_m >= s_cut.min()) & (burr.s_m <= s_cut.max()) & (burr.initial_m > 0.0)
        if passed.any():
            out["residual_burr_passed_max_mm"] = float(burr.height_m[passed].max() * 1000.0)
            out["residual_burr_passed_rms_mm"] = _rms_mm(burr.height_m[passed])
    if h_max > 0:
        hi, lo = h0 >= 0.9 * h_max, h0 <= 0.1 * h_max
        if hi.any():
            out["feed_at_max_burr_m_s"] = float(np.median(feed[hi]))
        if lo.any():
            out["feed_at_min_burr_m_s"] = float(np.median(feed[lo]))
    adapted = [moves[k].spec.feed for k in np.unique(mi) if moves[k].spec.feed.enabled]
    if adapted:
        spec = adapted[0]
        f_set = spec.cutting_force_n
        regulated = cutting & (feed_cmd < _FEED_AT_MAX * spec.max_feed_mm_s / 1000.0)
        out["cutting_force_setpoint_n"] = f_set
        out["regulated_fraction"] = float(np.mean(regulated[cutting])) if cutting.any() else 0.0
        if regulated.any():
            err = f_resist[regulated] - f_set
            out["cutting_force_rms_error_n"] = float(np.sqrt(np.mean(err**2)))
            out["cutting_force_max_error_n"] = float(np.max(np.abs(err)))
    return out
