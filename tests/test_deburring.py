"""Deburring: the cutting process in the cell, the feed law, and the shipped presets.

The runs are real MuJoCo runs through the CLI; the process model and the feed law are also
checked on their own, where their arithmetic can be stated exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from scenes.workpieces import build_workpiece
from server.cell.cutting import BurrMap, CuttingParams, CuttingProcess
from server.cli import main
from server.control.feed import FeedAdapter, FeedSettings
from task_library.schema import FeedAdaptationSpec, MoveSpec

CUTTER_R = 0.006
DT = 0.004


def _run(tmp_path: Path, preset: str, *sets: str, out: str = "out") -> tuple[int, dict, np.ndarray]:
    argv = ["run", preset, "--out", str(tmp_path / out), "--quiet"]
    for s in sets:
        argv += ["--set", s]
    code = main(argv)
    metrics = json.loads((tmp_path / out / "metrics.json").read_text())
    tel = np.genfromtxt(tmp_path / out / "telemetry.csv", delimiter=",", names=True)
    return code, metrics, tel


def _tangential_cutting_force(tel: np.ndarray, move_index: int) -> np.ndarray:
    """The process's cutting force against the feed (task x, world axes), per tick of a move."""
    m = tel["move_index"] == move_index
    f = np.column_stack([tel[f"cutting_force_true_world_n_{i}"][m] for i in range(3)])
    x_task = np.column_stack([tel[f"task_R_world_{3 * i}"][m] for i in range(3)])  # column 0
    return -np.sum(f * x_task, axis=1)


def _middle(a: np.ndarray) -> np.ndarray:
    return a[len(a) * 3 // 10 : len(a) * 9 // 10]


# --- the shipped presets ----------------------------------------------------------------------


@pytest.mark.slow
def test_deburr_dual_holds_the_cutting_force_and_removes_the_burr(tmp_path):
    code, m, _ = _run(tmp_path, "deburr_dual")
    d = m["deburring"]
    assert code == 0 and m["completed"], m["reason"]
    assert d["cutting_force_rms_error_n"] <= 0.10 * d["cutting_force_setpoint_n"], d
    t = m["tracking"]
    assert t["force_error_rms_n"] <= 0.10 * t["force_setpoint_n"], t  # the normal force, true
    # 15 N removes up to 113 mm³/s (cutting.py): more than the burr the adapted feed brings
    assert d["residual_burr_max_mm"] <= 0.1, d
    assert d["residual_burr_passed_max_mm"] <= 0.1, d  # nothing left behind where it passed
    assert d["removed_fraction"] > 0.99
    assert d["feed_at_max_burr_m_s"] <= 0.6 * d["feed_at_min_burr_m_s"], d
    assert d["regulated_fraction"] > 0.8  # the law was in its range for most of the cut
    assert (tmp_path / "out" / "deburring.png").stat().st_size > 10_000
    assert not m["joint_limits_crossed"]


@pytest.mark.slow
def test_constant_feed_lets_the_cutting_force_follow_the_burr(tmp_path):
    code, m, _ = _run(tmp_path, "deburr_constant_feed")
    d = m["deburring"]
    assert code == 0 and m["completed"], m["reason"]
    assert d["cutting_force_max_n"] >= 2.0 * d["cutting_force_min_n"], d
    assert d["cutting_force_rms_error_n"] is None  # no setpoint: nothing was regulated
    t = m["tracking"]
    assert t["force_error_rms_n"] <= 0.10 * t["force_setpoint_n"], t
    # 5 mm/s is slow enough for 15 N to cut the thickest burr (README: residual 0.000 mm)
    assert d["residual_burr_passed_max_mm"] <= 0.1, d
    assert d["residual_burr_max_mm"] <= 0.1, d


# --- the process model in the cell ----------------------------------------------------------

CONSTANT_BURR = (
    "cell.workpiece_params.burr_height_min_m=0.001",
    "cell.workpiece_params.burr_height_max_m=0.001",
    "moves.deburr.stop.distance_mm=40",
)


@pytest.mark.slow
def test_doubling_the_feed_doubles_the_cutting_force(tmp_path):
    forces = []
    for v in (4.0, 8.0):
        code, _, tel = _run(tmp_path, "deburr_constant_feed", *CONSTANT_BURR,
                            f"moves.deburr.directions.x.velocity_mm_s={v}", out=f"v{v}")  # fmt: skip
        assert code == 0
        forces.append(float(np.mean(_middle(_tangential_cutting_force(tel, 1)))))
    assert forces[0] > 0.5  # it really cut
    assert forces[1] / forces[0] == pytest.approx(2.0, rel=0.15), forces


@pytest.mark.slow
def test_the_cutter_rides_up_on_the_burr_at_a_high_feed_or_a_low_force(tmp_path):
    """A constant 2 mm burr, 40 mm of it: the residual burr the cutter leaves behind grows with
    the feed at a fixed normal force and shrinks with the force at a fixed feed (the law
    h − κ·F/(b·v) of cutting.py; κ = 7.5 mm³/(N·s) here)."""
    residual = {}
    for force, feed in ((5, 10), (5, 20), (5, 30), (10, 20), (20, 20)):
        code, m, _ = _run(tmp_path, "deburr_constant_feed",
                          "cell.workpiece_params.burr_height_min_m=0.002",
                          "cell.workpiece_params.burr_height_max_m=0.002",
                          "moves.deburr.stop.distance_mm=40",
                          f"moves.deburr.directions.x.velocity_mm_s={feed}",
                          f"moves.deburr.directions.y.force_n={force}", out=f"f{force}v{feed}")  # fmt: skip
        assert code == 0 and m["completed"], m["reason"]
        residual[force, feed] = m["deburring"]["residual_burr_passed_rms_mm"]
    # measured: 0.14 < 0.88 < 1.52 mm (law in steady state 0.12, 1.06, 1.37)
    assert residual[5, 10] < residual[5, 20] < residual[5, 30], residual
    assert residual[5, 30] > 1.0, residual  # riding on the burr: most of it is left
    # measured: 0.88 > 0.07 > 0.00 mm
    assert residual[5, 20] > residual[10, 20] > residual[20, 20], residual
    assert residual[20, 20] < 0.01, residual  # enough force: cut down to the nominal edge


@pytest.mark.slow
def test_no_burr_no_cutting_force(tmp_path):
    code, m, tel = _run(tmp_path, "deburr_constant_feed",
                        "cell.workpiece_params.burr_height_max_m=0",
                        "moves.deburr.stop.distance_mm=30")  # fmt: skip
    assert code == 0
    cut = np.column_stack([tel[f"cutting_force_true_world_n_{i}"] for i in range(3)])
    assert np.all(cut == 0.0)
    assert m["tracking"]["contact_ratio"] > 0.99  # the cutter did run along the edge


# --- the process model and the feed law on their own ----------------------------------------


def _process(**params) -> CuttingProcess:
    wp = build_workpiece("deburr_edge", **params)
    return CuttingProcess(BurrMap(wp.seam), CuttingParams(), CUTTER_R)


def _pass(
    process: CuttingProcess, v_m_s: float, x0=-0.14, x1=0.14, y_off=0.0, press_n=15.0
) -> list[np.ndarray]:
    """The cutter fed along the edge, touching the nominal edge (y_off = 0) and pressed on it
    with press_n (the part's contact force on it, along the edge normal +y)."""
    forces = []
    f_contact, no_burr = np.array([0.0, press_n, 0.0]), np.zeros(3)
    for x in np.arange(x0, x1, v_m_s * DT):
        p = np.array([x, 0.06 + CUTTER_R + y_off, 0.01])
        forces.append(process.update(p, p, f_contact, no_burr, DT))
    return forces


def test_cutting_force_is_u_a_v_over_omega_r():
    """Constant burr h: F_t = u·(h·b)·v/(ω·r), against the feed; normal = k_n·F_t, outwards."""
    h = 0.001
    pr = _process(burr_height_min_m=h, burr_height_max_m=h)
    prm = pr.params
    v = 0.005
    f = np.array(_pass(pr, v, -0.05, 0.05))
    expected = prm.specific_energy_j_m3 * h * prm.burr_width_m * v / (prm.omega_rad_s * CUTTER_R)
    mid = _middle(f)
    np.testing.assert_allclose(-mid[:, 0], expected, rtol=1e-6)
    np.testing.assert_allclose(mid[:, 1], prm.normal_ratio * expected, rtol=1e-6)


def test_a_second_pass_cuts_nothing_and_the_burr_is_gone():
    pr = _process()
    first = _pass(pr, 0.01)
    assert max(np.linalg.norm(f) for f in first) > 1.0
    assert pr.burr.height_m.max() < 1e-9
    assert pr.removed_volume_m3 == pytest.approx(
        pr.burr.initial_m.sum() * pr.burr.spacing_m * pr.params.burr_width_m, rel=1e-3
    )
    second = _pass(pr, 0.01)
    assert all(not f.any() for f in second)


def test_a_cutter_held_off_the_edge_leaves_the_burr():
    pr = _process()
    forces = _pass(pr, 0.01, y_off=0.003, press_n=0.0)  # 3 mm out: above the 2 mm peak
    assert all(not f.any() for f in forces)
    np.testing.assert_array_equal(pr.burr.height_m, pr.burr.initial_m)


def _ride(h_m: float, v_m_s: float, press_n: float, length_m: float = 0.08) -> CuttingProcess:
    """The cutter fed along a constant burr h, pressed along the edge normal with press_n and
    resting where the process puts the uncut burr's support (a rigid burr: what the MuJoCo box
    does up to its µm-scale softness) — the burr carrying it while there is burr under it."""
    pr = _process(burr_height_min_m=h_m, burr_height_max_m=h_m)
    top, f_contact, f_burr = 0.0, np.zeros(3), np.zeros(3)
    for x in np.arange(-length_m / 2, length_m / 2, v_m_s * DT):
        p = np.array([x, 0.06 + CUTTER_R + top, 0.01])  # on the support, or the nominal edge
        pr.update(p, p, f_contact, f_burr, DT)
        top = 0.0 if pr.support_pose is None else float(pr.support_pose[0][1] - 0.06)
        f_contact = np.array([0.0, press_n, 0.0])
        f_burr = f_contact if top > 0.0 else np.zeros(3)
    return pr


def _steady_residual_m(pr: CuttingProcess) -> float:
    """Mean burr left on x = 0 … 30 mm: the pass's second half (the cutter set down on top of the
    burr at x = −40 mm settles within 25 mm), ending 10 mm behind where it stopped."""
    x = pr.burr.points_m[:, 0]
    return float(pr.burr.height_m[(x > 0.0) & (x < 0.03)].mean())


def test_the_residual_burr_follows_the_thrust_law():
    """Riding on a 2 mm burr, the cutter takes the depth κ·F/(b·v) the thrust allows: the
    residual is h − κ·F/(b·v), more at a higher feed, less with more force, none once κ·F ≥
    b·v·h. Measured (mm) at 5 / 10 / 15 N × 5, 10, 20, 30 mm/s:
    5 N: 0, 0.115, 1.06, 1.37; 10 N: 0, 0, 0.115, 0.74; 15 N: 0, 0, 0, 0.115."""
    h = 0.002
    prm = CuttingParams()
    kappa = prm.omega_rad_s * CUTTER_R / (prm.normal_ratio * prm.specific_energy_j_m3)
    table = {}
    for f in (5.0, 10.0, 15.0):
        for v in (0.005, 0.01, 0.02, 0.03):
            table[f, v] = res = _steady_residual_m(_ride(h, v, f))
            law = max(h - kappa * f / (prm.burr_width_m * v), 0.0)
            assert res == pytest.approx(law, abs=0.01e-3), (f, v, res, law)
    for f in (5.0, 10.0, 15.0):  # grows with the feed
        row = [table[f, v] for v in (0.005, 0.01, 0.02, 0.03)]
        assert all(np.diff(row) >= 0.0), row
    for v in (0.01, 0.02, 0.03):  # shrinks with the force
        col = [table[f, v] for f in (5.0, 10.0, 15.0)]
        assert all(np.diff(col) <= 0.0), col
    assert table[5.0, 0.03] > 1.0e-3 and table[15.0, 0.005] == 0.0


def test_the_burr_carries_the_cutter_until_it_is_cut():
    """Pressed without feed, the cutter stands on the burr's support and sinks into it at the
    rate κ·F / (contact area) — not to the nominal edge at once."""
    h = 0.002
    pr = _process(burr_height_min_m=h, burr_height_max_m=h)
    p = np.array([0.0, 0.06 + CUTTER_R + h, 0.01])  # resting on top of the burr
    f = np.array([0.0, 10.0, 0.0])
    tops = []
    for _ in range(50):
        pr.update(p, p, f, f, DT)
        assert pr.support_pose is not None  # burr under it: it still carries the cutter
        tops.append(float(pr.support_pose[0][1] - 0.06))
        p = np.array([0.0, 0.06 + CUTTER_R + tops[-1], 0.01])
    assert 0.0 < tops[-1] < tops[0] <= h  # sinking, still above the edge after 0.2 s
    removed = pr.removed_volume_m3
    assert removed == pytest.approx(pr.kappa_m3_per_n_s * 10.0 * 50 * DT, rel=1e-6)


def test_feed_law_settles_at_the_same_rate_whatever_the_burr():
    """Static plant F = c·v: the normalised law converges at the same rate γ for any c."""
    # in SI, with no acceleration limit to speak of (the preset schema caps it at 1e5 mm/s²)
    spec = FeedSettings(axis=0, cutting_force_n=4.0, gain_per_s=3.0, min_feed_m_s=1e-4,
                        max_feed_m_s=0.1, max_feed_accel_m_s2=1e3, filter_s=0.0)  # fmt: skip
    f_d = spec.cutting_force_n
    f0 = 0.4 * f_d
    target = f_d - (f_d - f0) * np.exp(-1.0)  # one time constant
    times = []
    for c in (200.0, 2000.0):  # N per m/s: a burr 10× larger
        fa = FeedAdapter(spec, f0 / c, DT)
        t = 0.0
        while c * fa.feed_m_s < target:
            fa.update(c * fa.feed_m_s)
            t += DT
        for _ in range(2000):
            fa.update(c * fa.feed_m_s)
        times.append(t)
        assert c * fa.feed_m_s == pytest.approx(f_d, rel=1e-3)
    assert times[0] == pytest.approx(times[1], rel=0.02), times
    # x = F/F_d obeys the logistic ẋ = γ·x·(1 − x): logit(x) grows at exactly γ
    logit = lambda x: np.log(x / (1.0 - x))  # noqa: E731
    t_logistic = (logit(target / f_d) - logit(f0 / f_d)) / spec.gain_per_s
    assert times[0] == pytest.approx(t_logistic, rel=0.02)


def test_feed_respects_its_limits():
    spec = FeedAdaptationSpec(enabled=True, min_feed_mm_s=2.0, max_feed_mm_s=10.0,
                              max_feed_accel_mm_s2=20.0)  # fmt: skip
    fa = FeedAdapter(spec, -0.005, DT)
    feeds = [fa.update(0.0) for _ in range(2000)]  # nothing to cut: speeds up to the max
    assert feeds[-1] == pytest.approx(-0.010)  # the sign of the setpoint is kept
    steps = np.abs(np.diff(feeds))
    assert steps.max() <= 20e-3 * DT + 1e-12
    feeds = [fa.update(1e3) for _ in range(2000)]  # far too much: slows down to the min
    assert feeds[-1] == pytest.approx(-0.002)


def test_feed_on_a_force_controlled_axis_is_refused():
    with pytest.raises(ValidationError, match=r"feed\.axis"):
        MoveSpec(name="m", directions={"x": {"force_n": 5.0}}, feed={"enabled": True},
                 stop={"time_s": 1.0})  # fmt: skip
