"""`duet tune`: Optuna searches gains for the best worst case (or quantile) over a robustness set.

A trial is one set of gains; its robustness set runs as Dask tasks and its rows stream back.
After each row the trial reports the *least* its aggregate can still become
(`Objective.lower_bound`); `BoundPruner` stops the trial once that already exceeds the best
finished trial, and its remaining tasks are cancelled. That pruning never drops a trial that
could have won. The first trial is the preset's own gains, so the tuned result is never worse
on the set it was tuned on.

The winner is written beside the original (beside a preset file given by path, else in the user
preset folder) as `NAME_tuned`, and both are run on a *fresh* robustness sample — other seed,
ranges drawn uniformly over their span — for `tune.html`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from server.sweep.objective import Objective
from server.sweep.plan import SweepPlan, make_plan
from server.sweep.spec import Axis, SweepError, format_value, parse_axes
from server.sweep.tune_result import TrialRecord, TuneResult
from task_library.overrides import apply_overrides
from task_library.schema import Preset
from task_library.storage import PresetError, load, locate, save_user_preset, to_toml, validate

MAX_TRIALS = 1000


@dataclass(frozen=True)
class Param:
    key: str
    low: float
    high: float
    log: bool = False


def parse_param(text: str) -> Param:
    """`KEY=LOW:HIGH` or `KEY=LOW:HIGH:log`."""
    if "=" not in text:
        raise SweepError(f"--param {text!r}: expected KEY=LOW:HIGH[:log]")
    key, spec = (s.strip() for s in text.split("=", 1))
    parts = spec.split(":")
    where = f"--param {key}"
    if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] != "log"):
        raise SweepError(f"{where}: expected LOW:HIGH or LOW:HIGH:log, got {spec!r}")
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise SweepError(f"{where}: LOW and HIGH must be numbers, got {spec!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
        raise SweepError(f"{where}: needs finite LOW < HIGH, got {spec!r}")
    log = len(parts) == 3
    if log and lo <= 0:
        raise SweepError(f"{where}: a log range needs LOW > 0, got {lo}")
    return Param(key, lo, hi, log)


@dataclass(frozen=True)
class TuneSettings:
    preset_ref: str
    params: tuple[Param, ...]
    robust: tuple[Axis, ...]
    objective: Objective
    trials: int = 20
    samples: int | None = None
    check_samples: int | None = None
    seed: int = 0
    base_sets: tuple[str, ...] = ()
    out_dir: Path | None = None
    address: str | None = None
    workers: int | None = None

    @classmethod
    def parse(cls, a: argparse.Namespace) -> TuneSettings:
        params = tuple(parse_param(p) for p in a.param)
        keys = [p.key for p in params]
        if len(set(keys)) != len(keys):
            raise SweepError("--param: a key is given twice")
        robust = tuple(parse_axes(a.robust_over, option="--robust-over"))
        both = set(keys) & {r.key for r in robust}
        if both:
            raise SweepError(f"--param and --robust-over both set {sorted(both)}")
        if not 1 <= a.trials <= MAX_TRIALS:
            raise SweepError(f"--trials must be 1…{MAX_TRIALS}, got {a.trials}")
        if a.check_samples is not None and a.check_samples < 1:
            raise SweepError(f"--check-samples must be ≥ 1, got {a.check_samples}")
        objective = Objective.of(
            a.objective, direction=a.direction, limit=a.limit, quantile=a.quantile
        )
        return cls(
            preset_ref=a.preset,
            params=params,
            robust=robust,
            objective=objective,
            trials=a.trials,
            samples=a.samples,
            check_samples=a.check_samples,
            seed=a.seed,
            base_sets=tuple(a.set or ()),
            out_dir=Path(a.out) if a.out else None,
            address=a.address,
            workers=a.workers,
        )


def _bound_pruner():
    import optuna

    class BoundPruner(optuna.pruners.BasePruner):
        """Prune once the trial's reported lower bound is worse than the best finished trial."""

        def prune(self, study: optuna.Study, trial: optuna.trial.FrozenTrial) -> bool:
            step = trial.last_step
            if step is None:
                return False
            done = [t.value for t in study.get_trials(deepcopy=False) if t.value is not None
                    and t.state == optuna.trial.TrialState.COMPLETE]  # fmt: skip
            return bool(done) and trial.intermediate_values[step] > min(done)

    return BoundPruner()


def _param_sets(params: dict[str, float]) -> tuple[str, ...]:
    return tuple(f"{k}={format_value(float(v))}" for k, v in params.items())


def _current_value(preset: Preset, key: str) -> Any:
    node: Any = preset.model_dump(mode="json")
    for part in key.split("."):
        if isinstance(node, list):
            named = [m for m in node if isinstance(m, dict) and m.get("name") == part]
            node = named[0] if named else node[int(part)] if part.isdigit() else None
        elif isinstance(node, dict):
            node = node.get(part)
        if node is None:
            return None
    return node


def fresh_axes(axes: tuple[Axis, ...]) -> tuple[Axis, ...]:
    """For the check: a range becomes uniform over its span; lists and distributions stay."""
    out = []
    for a in axes:
        if a.kind == "range":
            out.append(Axis(a.key, "uniform", dist=(min(a.values), max(a.values))))
        else:
            out.append(a)
    return tuple(out)


def _run_trial(client: Any, trial: Any, params: dict[str, float], plan: SweepPlan,
               obj: Objective) -> TrialRecord:  # fmt: skip
    """Stream the trial's variants; report the bound after each and stop once it is pruned."""
    from server.sweep.execute import stream

    total = len(plan.variants)
    costs: list[float] = []
    passes = True
    rows = stream(client, plan, plan.variants, out_dir=None)
    try:
        for row in rows:
            costs.append(obj.cost(row))
            passes = passes and obj.passes(row)
            trial.report(obj.lower_bound(costs, total), step=len(costs))
            if len(costs) < total and trial.should_prune():
                return TrialRecord(trial.number, params, "pruned", None, len(costs), False)
    finally:
        rows.close()  # cancels the tasks still queued (a running one finishes in its worker)
    return TrialRecord(trial.number, params, "complete", obj.aggregate(costs), total, passes)


def write_tuned(
    preset_ref: str, original: Preset, best: dict[str, float], obj: Objective, out_dir: Path
) -> Path:
    """The original with the tuned values (not the `--set`s of the evaluation), as NAME_tuned:
    beside a preset file, or in the user folder (its name and count rules) for a named preset;
    a copy goes to out_dir."""
    path, source = locate(preset_ref)
    aggregate = "worst case" if obj.quantile == 1 else f"quantile {obj.quantile}"
    tuned = apply_overrides(original, list(_param_sets(best))).model_copy(update={
        "name": f"{original.name[:58]}_tuned",
        "description": f"{original.description} — tuned by duet tune ({obj.metric}, "
                       f"{aggregate})"[:500],
    })  # fmt: skip
    text = to_toml(tuned)
    validate(tomllib.loads(text))  # what we write must read back
    if source == "path":
        tuned_path = path.parent / f"{tuned.name}.toml"
        tuned_path.write_text(text, encoding="utf-8")
    else:
        tuned_path = save_user_preset(tuned)
    (out_dir / tuned_path.name).write_text(text, encoding="utf-8")
    return tuned_path


def _import_optuna():
    try:
        import optuna
    except ImportError:
        from server.sweep.cluster import INSTALL_HINT

        raise SweepError(
            f"duet tune searches with Optuna, which is missing; {INSTALL_HINT}"
        ) from None
    return optuna


def tune(s: TuneSettings, *, out: TextIO = sys.stdout) -> TuneResult:
    optuna = _import_optuna()

    from server.sweep.cluster import open_client
    from server.sweep.execute import stream

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    original = load(s.preset_ref)
    path, source = locate(s.preset_ref)
    base_dir = str(path.parent) if source == "path" else None
    for p in s.params:  # both ends must be valid settings, or every trial would fail late
        for v in (p.low, p.high):
            try:
                apply_overrides(original, [*s.base_sets, f"{p.key}={format_value(v)}"])
            except PresetError as e:
                raise SweepError(f"--param {p.key}={p.low}:{p.high}: {e}") from None
    out_dir = s.out_dir or Path("runs") / f"tune_{original.name}"
    out_dir.mkdir(parents=True, exist_ok=True)

    def plan_for(params: dict[str, float], axes, *, seed: int, samples: int | None) -> SweepPlan:
        return make_plan(s.preset_ref, list(axes), base_sets=[*s.base_sets, *_param_sets(params)],
                         samples=samples, seed=seed, preset=original, base_dir=base_dir)  # fmt: skip

    defaults = {p.key: _current_value(original, p.key) for p in s.params}
    robust_plan = plan_for({}, s.robust, seed=s.seed, samples=s.samples)
    total = len(robust_plan.variants)
    study = optuna.create_study(
        direction="minimize",
        sampler=optuna.samplers.TPESampler(seed=s.seed, n_startup_trials=min(5, s.trials)),
        pruner=_bound_pruner(),
    )
    if all(isinstance(v, int | float) and p.low <= v <= p.high for p, v in
           zip(s.params, defaults.values(), strict=True)):  # fmt: skip
        study.enqueue_trial({k: float(v) for k, v in defaults.items()})
    records: list[TrialRecord] = []
    obj = s.objective
    print(f"tuning {len(s.params)} parameter(s) of {s.preset_ref} over {total} variants, "
          f"{s.trials} trials, objective {obj.metric} ({obj.direction}, "
          f"{'worst case' if obj.quantile == 1 else f'quantile {obj.quantile}'})", file=out)  # fmt: skip
    from tqdm import tqdm

    with open_client(address=s.address, workers=s.workers) as client:
        bar = tqdm(total=s.trials, desc="tune", unit="trial", file=sys.stderr)
        for _ in range(s.trials):
            trial = study.ask()
            params = {p.key: trial.suggest_float(p.key, p.low, p.high, log=p.log)
                      for p in s.params}  # fmt: skip
            plan = plan_for(params, s.robust, seed=s.seed, samples=s.samples)
            record = _run_trial(client, trial, params, plan, obj)
            if record.state == "pruned":
                study.tell(trial, state=optuna.trial.TrialState.PRUNED)
            else:
                study.tell(trial, record.value)
            records.append(record)
            bar.update(1)
            bar.set_postfix_str(f"best {study.best_value:.4g}", refresh=True)
        bar.close()
        best = {k: float(v) for k, v in study.best_trial.params.items()}

        tuned_path = write_tuned(s.preset_ref, original, best, obj, out_dir)

        # The check: a fresh sample neither trial saw, the original and the tuned gains.
        check_seed = s.seed + 1_000_003
        n_check = s.check_samples or total
        rows_by = {}
        for label, params in (("original", {}), ("tuned", best)):
            plan = plan_for(params, fresh_axes(s.robust), seed=check_seed, samples=n_check)
            rows_by[label] = sorted(stream(client, plan, plan.variants, out_dir=None),
                                    key=lambda r: r["index"])  # fmt: skip
    agg = {k: obj.aggregate([obj.cost(r) for r in v]) for k, v in rows_by.items()}
    ok = {k: all(obj.passes(r) for r in v) for k, v in rows_by.items()}
    from server.sweep.tune_report import write_tune_report

    result = TuneResult(
        best_params=best,
        tuned_path=tuned_path,
        trials=records,
        check_original=rows_by["original"],
        check_tuned=rows_by["tuned"],
        original_agg=agg["original"],
        tuned_agg=agg["tuned"],
        original_passes=ok["original"],
        tuned_passes=ok["tuned"],
        report=out_dir / "tune.html",
        extra={"defaults": defaults, "settings": s, "check_seed": check_seed},
    )
    write_tune_report(result, out_dir)
    summary = {
        "best_params": best,
        "defaults": defaults,
        "tuned_preset": str(tuned_path),
        "trials": [vars(t) for t in records],
        "check": {k: {"aggregate_cost": agg[k], "passes": ok[k]} for k in agg},
    }
    (out_dir / "tune.json").write_text(json.dumps(summary, indent=2, default=str), encoding="utf-8")
    n_pruned = sum(t.state == "pruned" for t in records)
    print(f"{len(records)} trials, {n_pruned} pruned; best " + ", ".join(
        f"{k}={v:.4g} (was {defaults[k]})" for k, v in best.items()), file=out)  # fmt: skip
    for k in ("original", "tuned"):
        worst = max(rows_by[k], key=obj.cost)
        print(f"fresh sample ({n_check} variants), {k}: "
              f"{'passes' if ok[k] else 'FAILS'}; aggregate cost {agg[k]:.4g}; worst "
              f"{worst.get('outcome')} {obj.metric}={obj.value(worst):.4g}", file=out)  # fmt: skip
    print(f"wrote {tuned_path}, {result.report}", file=out)
    return result
