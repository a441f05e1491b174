"""`tune.html`: the search (cost per trial, pruned trials marked) and the original against the
tuned preset on the fresh robustness sample."""

from __future__ import annotations

import html
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from server.sweep.report import _png
from server.sweep.tune_result import TuneResult


def _history(result: TuneResult):
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    done = [t for t in result.trials if t.value is not None]
    pruned = [t for t in result.trials if t.state == "pruned"]
    ax.plot([t.number for t in done], [t.value for t in done], "o", label="trial (aggregate cost)")
    best, run = [], np.inf
    for t in result.trials:
        run = min(run, t.value if t.value is not None else np.inf)
        best.append(run)
    ax.step([t.number for t in result.trials], best, where="post", c="k", lw=1, label="best so far")
    if pruned:
        top = max([t.value for t in done] + [1.0])
        ax.plot([t.number for t in pruned], [top] * len(pruned), "x", c="r",
                label="pruned (could no longer win)")  # fmt: skip
    ax.set_yscale("symlog")
    ax.set_xlabel("trial")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_ylabel("cost (lower is better)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return fig


def _check(result: TuneResult):
    s = result.extra["settings"]
    obj = s.objective
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    key = s.robust[0].key  # variants along the first robustness parameter
    for label, rows, m in (("original", result.check_original, "s"),
                           ("tuned", result.check_tuned, "o")):  # fmt: skip
        x = [r.get(key) if isinstance(r.get(key), int | float) else r["index"] for r in rows]
        y = [obj.value(r) for r in rows]
        c = ["#2ca02c" if obj.passes(r) else "#d62728" for r in rows]
        ax.scatter(x, y, marker=m, c=c, edgecolors="k", s=50, label=f"{label} (green = passes)")
    if obj.limit is not None:
        ax.axhline(obj.limit, ls="--", c="k", lw=0.8, label="limit")
    ax.set_xlabel(f"{key} (fresh robustness sample)")
    ax.set_ylabel(obj.metric)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return fig


def write_tune_report(result: TuneResult, out_dir: Path) -> Path:
    s = result.extra["settings"]
    obj = s.objective
    defaults = result.extra["defaults"]
    params = "".join(
        f"<tr><td><code>{html.escape(k)}</code></td><td>{defaults.get(k)}</td><td>{v:.4g}</td></tr>"
        for k, v in result.best_params.items()
    )
    rob = ", ".join(html.escape(f"{a.key} ({a.kind})") for a in s.robust)
    keys = [a.key for a in s.robust]
    rows = "".join(
        f"<tr><td>{o['index']}</td><td>{html.escape(', '.join(f'{k}={o.get(k)}' for k in keys))}</td>"
        f"<td>{html.escape(str(o.get('outcome')))}, {obj.value(o):.4g}</td>"
        f"<td>{html.escape(str(t.get('outcome')))}, {obj.value(t):.4g}</td></tr>"
        for o, t in zip(result.check_original, result.check_tuned, strict=True)
    )
    verdict = {True: "passes", False: "fails"}
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>tune {html.escape(s.preset_ref)}</title>
<style>body{{font-family:sans-serif;margin:1.5em;max-width:1100px}}
table{{border-collapse:collapse;font-size:13px}}td,th{{border:1px solid #ccc;padding:3px 6px}}</style>
</head><body><h1>Robust tuning of {html.escape(s.preset_ref)}</h1>
<p>Objective <code>{html.escape(obj.metric)}</code> ({obj.direction}{"" if obj.limit is None else f", limit {obj.limit}"}),
{"worst case" if obj.quantile == 1 else f"quantile {obj.quantile}"} over {rob};
{len(result.trials)} trials, {sum(t.state == "pruned" for t in result.trials)} pruned.
Tuned preset: <code>{html.escape(str(result.tuned_path))}</code>.</p>
<table><tr><th>parameter</th><th>original</th><th>tuned</th></tr>{params}</table>
<h2>On a fresh robustness sample (seed {result.extra["check_seed"]}, not tuned on)</h2>
<p>original: <b>{verdict[result.original_passes]}</b> (aggregate cost {result.original_agg:.4g});
tuned: <b>{verdict[result.tuned_passes]}</b> (aggregate cost {result.tuned_agg:.4g}).</p>
<img alt="check" src="data:image/png;base64,{_png(_check(result))}">
<table><tr><th>#</th><th>variant</th><th>original</th><th>tuned</th></tr>{rows}</table>
<h2>Search</h2><img alt="history" src="data:image/png;base64,{_png(_history(result))}">
</body></html>"""
    path = Path(out_dir) / "tune.html"
    path.write_text(page, encoding="utf-8")
    return path
