"""The check before Run (issue 12, item 3/4): each problem names the field and what to do."""

from __future__ import annotations

import pytest

from server.session.precheck import precheck
from server.session.setup import prepare
from task_library.storage import load, validate


@pytest.mark.parametrize("name", ["disc_single", "ring_3d_dual", "deburr_dual"])
def test_shipped_presets_pass(name):
    assert precheck(prepare(load(name))) == ()


def _disc(**track_y):
    d = load("disc_single").model_dump(mode="json", exclude_none=True)
    d["moves"][1]["directions"]["y"] = track_y
    return d


def test_a_setpoint_that_pulls_away_is_flagged_with_the_sign_to_use():
    (problem,) = precheck(prepare(validate(_disc(force_n=-20.0))))
    assert problem.startswith("moves.1.directions.y.force_n:") and "pulls the tool away" in problem
    assert "use +20 N" in problem


def test_a_setpoint_at_the_force_limit_is_flagged():
    (problem,) = precheck(prepare(validate(_disc(force_n=60.0))))
    assert "moves.1.directions.y.force_n" in problem and "force limit 60 N" in problem
    assert "moves.1.limits.max_force_n" in problem


def test_an_unreachable_start_is_flagged_before_run():
    d = _disc(force_n=20.0)
    d["start"]["tool_in_workpiece"]["xyz_mm"] = [-3000.0, 0.0, 15.0]
    (problem,) = precheck(prepare(validate(d)))
    assert problem.startswith("start.tool_in_workpiece:") and "joint limits" in problem


@pytest.mark.parametrize(
    ("gain", "says"),
    [
        (1e-3, "settles the force loop in 3/k_f = 3e+03 s"),  # typed 1e-3 for 8 (issue 28)
        (50.0, "k_f·T = 0.20 at the 4 ms control period"),
    ],
)
def test_a_force_gain_outside_the_physics_is_flagged(gain, says):
    from server.session.precheck import precheck_preset

    d = load("disc_single").model_dump(mode="json", exclude_none=True)
    d["moves"][1]["gains"]["force_gain_per_s"] = gain
    preset = validate(d)
    (problem,) = precheck(prepare(preset))
    assert problem.startswith("moves.1.gains.force_gain_per_s:") and says in problem, problem
    assert precheck_preset(preset) == (problem,)  # the editor's check says the same
