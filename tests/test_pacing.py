"""The one pacing rule (live workbench and calibration)."""

from __future__ import annotations

import pytest

from server.session.pacing import Pacer


def test_ahead_is_wall_time_early_at_the_chosen_speed():
    p = Pacer(speed=2.0)
    assert p.ahead_s(10.0, now_s=100.0) == 0.0  # first call: the reference
    assert p.ahead_s(11.0, now_s=100.25) == pytest.approx(0.25)  # 1 s sim = 0.5 s wall at 2×
    assert p.ahead_s(11.0, now_s=100.75) == pytest.approx(-0.25)  # late: run now


def test_far_behind_it_does_not_catch_up_and_a_reset_restarts_it():
    p = Pacer(speed=1.0, max_catch_up_s=1.0)
    p.ahead_s(0.0, now_s=0.0)
    assert p.ahead_s(0.1, now_s=5.0) == pytest.approx(-4.9)  # reported once ...
    assert p.ahead_s(0.2, now_s=5.0) == pytest.approx(0.1)  # ... then measured from there
    assert p.ahead_s(0.0, now_s=6.0) == 0.0  # simulated time went back: new reference
    p.restart()
    assert p.ahead_s(3.0, now_s=7.0) == 0.0
