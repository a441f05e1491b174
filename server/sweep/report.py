"""`sweep.html`: the outcome map over two parameters, each figure against each parameter, and
the worst variants with the command that reproduces each. One self-contained page (PNG inlined).
"""

from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: no display on a line-side PC or in CI
import matplotlib.pyplot as plt
import numpy as np

from server.sweep.objective import KNOWN_METRICS, Objective
from server.sweep.plan import SweepPlan
from server.sweep.table import numeric

OUTCOME_COLORS = {
    "completed": "#2ca02c",
    "timeout": "#ff7f0e",
    "contact_lost": "#9467bd",
    "force_limit": "#d62728",
    "joint_limit": "#8c564b",
    "singularity": "#e377c2",
    "unreachable": "#7f7f7f",
    "aborted": "#bcbd22",
    "error": "#000000",
}
WORST_SHOWN = 10


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def _positions(rows: list[dict[str, Any]], key: str) -> tuple[np.ndarray, list[str] | None]:
    """Numbers as they are; anything else (modes, names) as categories 0, 1, …"""
    vals = numeric(rows, key)
    if not any(math.isnan(v) for v in vals):
        return np.asarray(vals), None
    labels = sorted({str(r.get(key)) for r in rows})
    return np.asarray([labels.index(str(r.get(key))) for r in rows], float), labels


def _color(outcome: Any) -> str:
    return OUTCOME_COLORS.get(str(outcome), "#1f77b4")


def map_keys(plan: SweepPlan, keys: list[str] | None) -> list[str]:
    axes = [a.key for a in plan.axes]
    if keys:
        return keys
    return axes[:2]


def outcome_map(
    plan: SweepPlan, rows: list[dict[str, Any]], keys: list[str], objective: Objective
) -> Any:
    """Each variant at (param 1, param 2), coloured by outcome, labelled with the objective."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    x, xl = _positions(rows, keys[0])
    if len(keys) > 1:
        y, yl = _positions(rows, keys[1])
        ylabel = keys[1]
    else:
        y, yl, ylabel = np.asarray(numeric(rows, objective.metric)), None, objective.metric
    outcomes = [str(r.get("outcome")) for r in rows]
    for o in sorted(set(outcomes)):
        sel = [i for i, oo in enumerate(outcomes) if oo == o]
        ax.scatter(x[sel], y[sel], s=140, c=_color(o), label=o, edgecolors="k", alpha=0.85)
    if len(keys) > 1:
        for i, r in enumerate(rows):
            v = objective.value(r)
            if not math.isnan(v):
                ax.annotate(f"{v:.2g}", (x[i], y[i]), textcoords="offset points", xytext=(0, 9),
                            ha="center", fontsize=7)  # fmt: skip
    for labels, setter in ((xl, ax.set_xticks), (yl, ax.set_yticks)):
        if labels:
            setter(range(len(labels)), labels)
    ax.set_xlabel(keys[0])
    ax.set_ylabel(ylabel)
    ax.set_title(f"outcome map ({len(rows)} variants; labels: {objective.metric})", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    return fig


def figures_present(rows: list[dict[str, Any]]) -> tuple[list[str], dict[str, float]]:
    """(metrics that vary across the sweep, {metric: value} of those that do not)."""
    varying, constant = [], {}
    for m in KNOWN_METRICS:
        vals = np.asarray([v for v in numeric(rows, m) if not math.isnan(v)])
        if not len(vals):
            continue
        if np.ptp(vals) <= 1e-6 * max(1.0, float(np.abs(vals).max())):
            constant[m] = float(vals[0])
        else:
            varying.append(m)
    return varying, constant


def figure_grid(plan: SweepPlan, rows: list[dict[str, Any]], metrics: list[str]) -> Any:
    keys = [a.key for a in plan.axes]
    fig, axes = plt.subplots(
        len(metrics), len(keys), figsize=(3.4 * len(keys), 2.3 * len(metrics)), squeeze=False
    )
    colors = [_color(r.get("outcome")) for r in rows]
    for j, k in enumerate(keys):
        x, labels = _positions(rows, k)
        for i, m in enumerate(metrics):
            ax = axes[i][j]
            ax.scatter(x, numeric(rows, m), c=colors, s=18, edgecolors="none")
            if labels:
                ax.set_xticks(range(len(labels)), labels, fontsize=7)
            ax.tick_params(labelsize=7)
            ax.ticklabel_format(axis="y", useOffset=False, style="plain")
            ax.grid(alpha=0.3)
            if i == len(metrics) - 1:
                ax.set_xlabel(k, fontsize=8)
            if j == 0:
                ax.set_ylabel(m.split(".", 1)[-1], fontsize=7)
    fig.suptitle("each figure against each parameter (colour = outcome)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    return fig


def worst(rows: list[dict[str, Any]], objective: Objective, n: int = WORST_SHOWN) -> list[dict]:
    return sorted(rows, key=objective.cost, reverse=True)[:n]


def write_sweep_report(
    plan: SweepPlan,
    rows: list[dict[str, Any]],
    out_dir: Path,
    *,
    objective: Objective,
    map_over: list[str] | None = None,
    title: str | None = None,
) -> Path:
    out_dir = Path(out_dir)
    keys = map_keys(plan, map_over)
    metrics, constant = figures_present(rows)
    metrics = metrics or [objective.metric]
    same = ", ".join(f"{m} = {v:.4g}" for m, v in constant.items())
    passed = sum(objective.passes(r) for r in rows)
    counts: dict[str, int] = {}
    for r in rows:
        counts[str(r.get("outcome"))] = counts.get(str(r.get("outcome")), 0) + 1
    by_id = {v.id: v for v in plan.variants}
    worst_rows = "".join(
        f"<tr><td>{r['index']}</td><td>{html.escape(str(r.get('outcome')))}</td>"
        f"<td>{objective.value(r):.4g}</td>"
        f"<td>{html.escape(', '.join(f'{a.key}={r.get(a.key)}' for a in plan.axes))}</td>"
        f"<td><code>{html.escape(plan.command(by_id[r['variant']]))}</code></td></tr>"
        for r in worst(rows, objective)
        if r["variant"] in by_id
    )
    axes_txt = "".join(
        f"<li><code>{html.escape(a.key)}</code>: {a.kind} "
        f"{html.escape(str(list(a.values) if a.values else list(a.dist)))}</li>"
        for a in plan.axes
    )
    page = f"""<!doctype html><html><head><meta charset="utf-8">
<title>{html.escape(title or "sweep " + plan.preset_ref)}</title>
<style>body{{font-family:sans-serif;margin:1.5em;max-width:1400px}}
table{{border-collapse:collapse;font-size:13px}}td,th{{border:1px solid #ccc;padding:3px 6px}}
code{{font-size:12px}}</style></head><body>
<h1>{html.escape(title or "Robustness sweep of " + plan.preset_ref)}</h1>
<p>{len(rows)} variants ({plan.mode}, seed {plan.seed}); outcomes:
{html.escape(", ".join(f"{k} {v}" for k, v in sorted(counts.items())))};
passing ({objective.metric}{"" if objective.limit is None else f" within {objective.limit}"},
completed): {passed}/{len(rows)}.</p>
<ul>{axes_txt}</ul>
<h2>Outcome map</h2><img alt="outcome map" src="data:image/png;base64,{_png(outcome_map(plan, rows, keys, objective))}">
<h2>Each figure against each parameter</h2>
<p>{"The same in every variant: " + html.escape(same) + "." if same else ""}</p><img alt="figures" src="data:image/png;base64,{_png(figure_grid(plan, rows, metrics))}">
<h2>Worst variants (by {html.escape(objective.metric)}, failures first)</h2>
<table><tr><th>#</th><th>outcome</th><th>{html.escape(objective.metric)}</th><th>parameters</th><th>reproduce</th></tr>
{worst_rows}</table>
<p>The full table: <a href="results.csv">results.csv</a>.</p>
</body></html>"""
    path = out_dir / "sweep.html"
    path.write_text(page, encoding="utf-8")
    return path


def outcome_map_png(plan: SweepPlan, rows: list[dict[str, Any]], objective: Objective) -> bytes:
    """The outcome map alone, as PNG bytes (the workbench shows it)."""
    fig = outcome_map(plan, rows, map_keys(plan, None), objective)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def outcome_map_rgb(plan: SweepPlan, rows: list[dict[str, Any]], objective: Objective):
    """The outcome map as an (H, W, 3) uint8 image (the workbench shows it as a GUI image)."""
    fig = outcome_map(plan, rows, map_keys(plan, None), objective)
    fig.set_dpi(70)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return rgb
