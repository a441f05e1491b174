"""The run report: PNG plots and one self-contained HTML page (images inlined).

Plots: force vs setpoint over time, orientation error along the seam, joint margins of both arms
over time, the path in 3-D (workpiece frame) with the seam; for deburring, the burr map before
and after and the feed and cutting force along the edge.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: no display on a line-side PC or in CI
import matplotlib.pyplot as plt
import numpy as np

from server.session.deburr_metrics import deburring_phase, deburring_samples
from server.session.loop import Session
from server.session.metrics import nearest_points, tool_points, tracking_mask

_PNG = {"compress_level": 1}  # zlib's fastest: a larger file, a fraction of the encoding time


def _force_plot(session: Session, ax) -> None:
    tel = session.telemetry
    t = tel["time_s"]
    if session.has_truth:
        ax.plot(t, tel["contact_force_true_n"], lw=0.8, label="contact force (sim) [N]")
    fm = tel["force_mask"] > 0.5
    sp = np.where(fm[:, :3], np.abs(tel["setpoint"][:, :3]), np.nan)
    ax.plot(t, np.nanmax(np.where(np.isnan(sp), -np.inf, sp), axis=1).clip(0), "k--", lw=0.8,
            label="force setpoint [N]")  # fmt: skip
    ax.plot(t, np.linalg.norm(tel["wrench_task"][:, :3], axis=1), lw=0.5, alpha=0.6,
            label="|measured force| [N]")  # fmt: skip
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force [N]")
    ax.legend(fontsize=7)
    ax.set_title("Force vs setpoint")


def _orientation_plot(session: Session, ax) -> None:
    tel = session.telemetry
    mask = tracking_mask(session)
    seam = session.run.workpiece.seam
    ax.set_title("Tracking error along the seam")
    if seam is None or not mask.any():
        ax.text(0.5, 0.5, "no seam / no tracking phase", ha="center", transform=ax.transAxes)
        return
    pts = tool_points(session, mask)
    idx = nearest_points(seam.points_m[::4], pts)[0] * 4  # the brute force's very indices
    s = seam.arc_length_m[idx] * 1000
    ax.plot(
        s, np.rad2deg(tel["tracking_angle_error_rad"][mask]), ".", ms=1, label="measured α [deg]"
    )
    ax.set_xlabel("seam arc length [mm]")
    ax.set_ylabel("angle [deg]")
    ax.legend(fontsize=7)


def _margin_plot(session: Session, ax) -> None:
    tel = session.telemetry
    t = tel["time_s"]
    for k, a in enumerate(("tool_arm", "part_arm")):
        ax.plot(t, tel["min_joint_margin"][:, k], label=f"{a} min joint margin")
    ax2 = ax.twinx()
    for k, a in enumerate(("tool_arm", "part_arm")):
        ax2.plot(t, tel["manipulability"][:, k], "--", lw=0.8, label=f"{a} manipulability")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("margin [fraction of range]")
    ax2.set_ylabel("manipulability |det J| [m³]")
    ax.legend(fontsize=7, loc="upper left")
    ax2.legend(fontsize=7, loc="upper right")
    ax.set_title("Joint margins and manipulability")


def _path_plot(session: Session, fig) -> None:
    tel = session.telemetry
    ax = fig.add_subplot(2, 2, 4, projection="3d")
    pts = tool_points(session, np.ones(tel.n, dtype=bool)) * 1000
    source = "sim" if session.has_truth else "measured"
    ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], lw=0.8, label=f"tool point ({source})")
    seam = session.run.workpiece.seam
    shown = [pts]
    if seam is not None:
        s = seam.points_m * 1000
        ax.plot(s[:, 0], s[:, 1], s[:, 2], "k", lw=0.6, alpha=0.6, label="seam")
        shown.append(s)
    set_equal_aspect(ax, np.concatenate(shown))
    ax.set_title("Path in the workpiece frame [mm] (equal scales)")
    ax.legend(fontsize=7)


def set_equal_aspect(ax, pts: np.ndarray) -> None:
    """One scale on all three axes (a 0.1 mm wobble in z must not fill the plot as if it were
    the size of the part): a cube round the points' extent."""
    if not len(pts):
        return
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * max(float(np.max(hi - lo)), 1e-3)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def _deburr_figure(session: Session, out_dir: Path) -> Path | None:
    """The burr map before and after, and feed and cutting force, all along the edge."""
    process = session.run.cell.process
    phase = deburring_phase(session, tracking_mask(session))
    if process is None or not phase.any():
        return None
    burr = process.burr
    d = deburring_samples(session, phase)
    fig, (ax_burr, ax_feed) = plt.subplots(2, 1, figsize=(13, 6.5), sharex=True)
    s_mm = burr.s_m * 1000.0
    ax_burr.fill_between(s_mm, burr.initial_m * 1000.0, color="0.8", label="burr before")
    ax_burr.plot(s_mm, burr.height_m * 1000.0, "r", lw=1.0, label="burr after")
    ax_burr.set_ylabel("burr height [mm]")
    ax_burr.legend(fontsize=7)
    ax_burr.set_title("Burr map along the edge")
    ax_feed.plot(d.s_m * 1000.0, d.feed_m_s * 1000.0, "b", lw=0.8, label="feed [mm/s]")
    ax_feed.set_ylabel("feed [mm/s]", color="b")
    ax_f = ax_feed.twinx()
    ax_f.plot(d.s_m * 1000.0, d.force_n, "g", lw=0.6, label="cutting force [N]")
    f_set = [m.spec.feed.cutting_force_n for m in session.run.moves if m.spec.feed.enabled]
    if f_set:
        ax_f.axhline(f_set[0], color="k", ls="--", lw=0.8, label="setpoint [N]")
    ax_f.set_ylabel("force along the feed [N]", color="g")
    ax_f.legend(fontsize=7, loc="upper right")
    ax_feed.set_xlabel("along the edge [mm]")
    ax_feed.set_title("Feed and cutting force along the edge")
    fig.subplots_adjust(left=0.06, right=0.94, bottom=0.09, top=0.94, hspace=0.25)
    png = out_dir / "deburring.png"
    fig.savefig(png, dpi=90, pil_kwargs=_PNG)
    plt.close(fig)
    return png


def _figures_table(session: Session, metrics: dict) -> str:
    """The run's figures as a small HTML table: the tracking phase's (every tracking move's:
    coverage, force error RMS true / measured, orientation error RMS / max) and deburring's."""
    tr = metrics.get("tracking", {})
    moves = [m.spec.name for m in session.run.moves if m.spec.tracking.mode != "off"]
    rows: list[tuple[str, str]] = [("outcome", str(metrics.get("outcome")))]
    if moves and tr.get("ticks"):
        rows.append(("tracking moves", ", ".join(moves)))

        def fig(key: str, fmt: str) -> str:
            v = tr.get(key)
            return "—" if v is None else fmt.format(v)

        st = tr.get("stretch")
        if st is not None:  # an open pass: what it was taught to cover, then the whole seam
            rows.append((
                f"coverage of the taught stretch ({st['length_mm']:.0f} mm, to the "
                f"{' / '.join(st['ends_at'])})",
                f"{st['coverage']:.3f}",
            ))  # fmt: skip
        rows += [
            ("coverage" if st is None else "coverage of the whole seam", fig("coverage", "{:.3f}")),
            (
                "force error RMS true / measured",
                f"{fig('force_error_rms_n', '{:.2f}')} / "
                f"{fig('measured_force_error_rms_n', '{:.2f}')} N of "
                f"{fig('force_setpoint_n', '{:g}')} N",
            ),
            (
                "orientation error RMS / max",
                f"{fig('orientation_error_rms_deg', '{:.2f}')}° / "
                f"{fig('orientation_error_max_deg', '{:.2f}')}°",
            ),
        ]
    db = metrics.get("deburring")
    if db:
        for key, label in (
            ("cutting_force_rms_error_n", "cutting-force error RMS [N]"),
            ("residual_burr_max_mm", "residual burr max [mm]"),
            ("residual_burr_rms_mm", "residual burr RMS [mm]"),
        ):
            if isinstance(db.get(key), int | float):
                rows.append((label, f"{db[key]:.3f}"))
    cells = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in rows)
    return f'<table class="figures">{cells}</table>'


def write_report(session: Session, metrics: dict, out_dir: Path) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(13, 9))
    _force_plot(session, fig.add_subplot(2, 2, 1))
    _orientation_plot(session, fig.add_subplot(2, 2, 2))
    _margin_plot(session, fig.add_subplot(2, 2, 3))
    _path_plot(session, fig)
    fig.suptitle(f"{metrics.get('preset')} — outcome: {metrics.get('outcome')}")
    # fixed margins (room for the twin axis' label on the right): tight_layout measured every
    # tick label's extent, 0.3-0.5 s of a report that takes ~0.55 s
    fig.subplots_adjust(left=0.06, right=0.94, bottom=0.06, top=0.92, wspace=0.3, hspace=0.3)
    png = out_dir / "report.png"
    fig.savefig(png, dpi=90, pil_kwargs=_PNG)
    plt.close(fig)
    images = [png]
    deburr_png = _deburr_figure(session, out_dir)
    if deburr_png is not None:
        images.append(deburr_png)
    imgs = "".join(
        f'<img src="data:image/png;base64,{base64.b64encode(p.read_bytes()).decode()}" '
        'style="max-width:100%">'
        for p in images
    )
    page = f"""<!doctype html><html><head><meta charset="utf-8">
<title>Duet run — {html.escape(str(metrics.get("preset")))}</title>
<style>body{{font-family:sans-serif;margin:2em}} pre{{background:#f4f4f4;padding:1em}}
table.figures th{{text-align:left;padding-right:1em}}</style>
</head><body><h1>{html.escape(str(metrics.get("preset")))}: {html.escape(str(metrics.get("outcome")))}</h1>
{_figures_table(session, metrics)}
{imgs}
<details><summary>metrics.json (every figure of the run)</summary>
<pre>{html.escape(json.dumps(metrics, indent=2))}</pre></details></body></html>"""
    path = out_dir / "report.html"
    path.write_text(page, encoding="utf-8")
    return path
