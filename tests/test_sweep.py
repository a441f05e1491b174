"""Sweep specs, plans, the objective's bound and pruner: fast, no simulation."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.sweep.objective import FAIL_COST, Objective
from server.sweep.plan import make_plan
from server.sweep.spec import SweepError, format_value, parse_axes, parse_axis
from server.sweep.tune import _bound_pruner, parse_param
from task_library.overrides import parse_value


def test_spec_forms():
    assert parse_axis("cell.friction=0.05,0.1,0.2").values == (0.05, 0.1, 0.2)
    r = parse_axis("cell.friction=0.05:0.3:6")
    assert r.kind == "range" and r.values == pytest.approx(np.linspace(0.05, 0.3, 6))
    assert parse_axis("cell.sensor_noise_n=normal:0:0.5").dist == (0.0, 0.5)
    assert parse_axis("x.y=uniform:-2:2").kind == "uniform"
    assert parse_axis("redundancy.mode=single,relative").values == ("single", "relative")
    v = parse_axis("cell.part_arm_base_offset.xyz_mm=[0,1,0],[2, 0, 0]").values
    assert v == ([0, 1, 0], [2, 0, 0])


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("cell.friction", ["KEY=SPEC", "LOW:HIGH:COUNT"]),
        ("cell.friction=0.1:0.2", ["cell.friction", "LOW:HIGH:COUNT"]),
        ("cell.friction=0.1:0.2:1", ["cell.friction", "COUNT", "2…1000"]),
        ("cell.friction=0.1:0.2:x", ["cell.friction", "integer"]),
        ("cell.friction=0.1:nan:3", ["cell.friction", "finite"]),
        ("cell.friction=0.1,nan", ["cell.friction", "finite"]),
        ("cell.friction=normal:0:-1", ["cell.friction", "≥ 0"]),
        ("cell.friction=uniform:2:1", ["cell.friction", "LOW < HIGH"]),
        ("cell.friction=normal:0", ["cell.friction", "two numbers"]),
        ("cell.friction=normal:a:1", ["cell.friction", "not a number"]),
        ("cell.friction=0.1,,0.2", ["cell.friction", "empty item"]),
        ("cell..friction=1", ["empty key"]),
    ],
)
def test_bad_specs_name_the_key_and_the_forms(text, words):
    with pytest.raises(SweepError) as e:
        parse_axis(text)
    for w in words:
        assert w in str(e.value)


def test_plan_checks_every_variant_against_the_schema():
    with pytest.raises(SweepError, match=r"(?s)cell\.frictoin.*unknown field") as e:
        make_plan("disc_single", parse_axes(["cell.frictoin=0.1,0.2"]))
    assert "--vary" in str(e.value)
    with pytest.raises(SweepError, match=r"cell\.friction") as e:  # negative friction
        make_plan("disc_single", parse_axes(["cell.friction=0.1,-0.2"]))
    with pytest.raises(SweepError, match="--samples"):
        make_plan("disc_single", parse_axes(["cell.friction=uniform:0:1"]))
    with pytest.raises(SweepError, match="twice"):
        parse_axes(["cell.friction=0.1", "cell.friction=0.2"])


def test_grid_and_seeded_random_samples():
    grid = make_plan(
        "disc_single", parse_axes(["cell.friction=0.05:0.3:4", "cell.compliance_n_mm=3,5,8"])
    )
    assert grid.mode == "grid" and len(grid.variants) == 12
    assert len({v.id for v in grid.variants}) == 12
    assert grid.variants[5].params == {
        "cell.friction": pytest.approx(0.05 + 0.25 / 3),
        "cell.compliance_n_mm": 8,
    }
    axes = parse_axes(["cell.friction=uniform:0.05:0.4", "cell.compliance_n_mm=3,5,8"])
    a = make_plan("disc_single", axes, samples=6, seed=3)
    b = make_plan("disc_single", axes, samples=6, seed=3)
    c = make_plan("disc_single", axes, samples=6, seed=4)
    assert [v.params for v in a.variants] == [v.params for v in b.variants]
    assert [v.params for v in a.variants] != [v.params for v in c.variants]
    assert all(0.05 <= v.params["cell.friction"] <= 0.4 for v in a.variants)
    # the reproducing command carries exactly the variant's settings
    cmd = a.command(a.variants[0])
    assert cmd.startswith("duet run disc_single") and all(
        f"'{s}'" in cmd for s in a.variants[0].sets
    )


@given(st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.integers(-10**6, 10**6),
                 st.booleans(), st.text(alphabet="abcxyz_", min_size=1, max_size=8)))  # fmt: skip
def test_format_value_round_trips(v):
    assert parse_value(format_value(v)) == v


@settings(max_examples=200)
@given(
    st.lists(st.floats(-100, 100), min_size=2, max_size=12),
    st.integers(0, 11),
    st.sampled_from([1.0, 0.9, 0.5, 0.25]),
)
def test_lower_bound_never_exceeds_the_final_aggregate(costs, k, q):
    """Sound pruning: whatever the unseen costs are, the aggregate is ≥ the bound, and the bound
    never falls as costs arrive."""
    obj = Objective.of("force_error_rms_n", quantile=q)
    k = min(k, len(costs))
    final = obj.aggregate(costs)
    bounds = [obj.lower_bound(costs[:i], len(costs)) for i in range(k + 1)]
    assert all(b <= final for b in bounds)
    assert all(a <= b for a, b in itertools.pairwise(bounds))
    assert obj.lower_bound(costs, len(costs)) == final  # all seen: the bound is the value


def test_objective_costs_and_direction():
    obj = Objective.of("force_error_rms_n", limit=3.0)
    assert obj.metric == "tracking.force_error_rms_n" and obj.direction == "minimize"
    ok = {"outcome": "completed", "tracking.force_error_rms_n": 1.0}
    over = {"outcome": "completed", "tracking.force_error_rms_n": 5.0}
    failed = {"outcome": "contact_lost", "tracking.coverage": 0.25}
    assert obj.passes(ok) and not obj.passes(over) and not obj.passes(failed)
    assert obj.cost(ok) < obj.cost(over) < obj.cost(failed) == FAIL_COST * 1.75
    assert Objective.of("coverage").direction == "maximize"
    with pytest.raises(SweepError, match="one of"):
        Objective.of("force_rms")
    with pytest.raises(SweepError, match="quantile"):
        Objective.of("coverage", quantile=1.5)
    with pytest.raises(SweepError, match="finite"):
        Objective.of("coverage", limit=math.nan)


def test_param_ranges():
    assert parse_param("moves.track.gains.force_gain_per_s=1:20:log").log
    for bad in ("k=1", "k=2:1", "k=a:2", "k=0:2:log", "k=1:nan", "k=1:2:lin"):
        with pytest.raises(SweepError, match="--param"):
            parse_param(bad)


def test_bound_pruner_prunes_only_hopeless_trials():
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(pruner=_bound_pruner())
    t = study.ask()
    t.report(5.0, step=1)
    assert not t.should_prune()  # nothing finished yet: nothing to beat
    study.tell(t, 5.0)
    t = study.ask()
    t.report(4.0, step=1)
    assert not t.should_prune()  # could still end below 5
    t.report(6.0, step=2)
    assert t.should_prune()  # its bound is already worse than 5: it can never win


def test_sweep_service_refuses_beyond_its_queue(tmp_path):
    from server.sweep.service import SweepQueueFullError, SweepService

    service = SweepService(tmp_path, queue_size=0)
    plan = make_plan("disc_single", parse_axes(["cell.friction=0.1"]))
    with pytest.raises(SweepQueueFullError, match="queue is full"):
        service.submit(plan, Objective.of("force_error_rms_n"))
    service.close()
    assert service.view("0123456789abcdef") is None
