"""Two arms as one redundant manipulator: the thesis result and its supporting figures.

Real MuJoCo runs of the shipped presets through the CLI entry point.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from server.cli import main
from server.control.kinematics import DualArmModel
from server.control.spatial import shift_jacobian

pytestmark = pytest.mark.slow

F_SET = 20.0
# Manipulability |det J| [m³] is 0.35–0.45 in the working poses of these arms; 0.1 is where one
# factor of |sin q5|·|sin(q3+β)|·r has fallen to a quarter of that, i.e. within ~14° of a wrist
# or elbow singularity: the DLS damping would start to cost task accuracy below it.
MANIPULABILITY_FLOOR = 0.1


def _run(
    tmp_path: Path, preset: str, *sets: str, out: str = "out", anyway: bool = False
) -> tuple[int, dict]:
    argv = ["run", preset, "--out", str(tmp_path / out), "--quiet"] + ["--anyway"] * anyway
    for s in sets:
        argv += ["--set", s]
    code = main(argv)
    return code, json.loads((tmp_path / out / "metrics.json").read_text())


def test_ring_3d_dual_goes_all_the_way_round(tmp_path):
    code, m = _run(tmp_path, "ring_3d_dual")
    t = m["tracking"]
    assert code == 0 and m["completed"], m["reason"]
    assert t["coverage"] >= 0.999
    assert t["force_error_rms_n"] <= 0.05 * F_SET
    assert t["contact_ratio"] >= 0.995
    for arm in ("tool_arm", "part_arm"):
        assert m["arms"][arm]["min_joint_margin"] >= 0.05, arm
        assert m["arms"][arm]["min_manipulability"] >= MANIPULABILITY_FLOOR, arm
    assert not m["joint_limits_crossed"]
    # the share each arm really made (from its measured joint motion) is the one commanded:
    # no limit or servo lag took motion from an arm (measured here 0.084 against 0.087)
    for arm in ("tool_arm", "part_arm"):
        a = m["arms"][arm]
        assert a["motion_share_measured"] == pytest.approx(a["motion_share"], abs=0.01), arm
    assert m["arms"]["tool_arm"]["motion_share_measured"] > 0.05  # both arms really move
    assert m["arms"]["part_arm"]["motion_share_measured"] > 0.5  # the part arm turns the part


def test_saddle_dual_follows_a_non_planar_contour_all_the_way_round(tmp_path):
    code, m = _run(tmp_path, "saddle_dual")
    t = m["tracking"]
    assert code == 0 and m["completed"], m["reason"]
    assert t["coverage"] >= 0.999
    assert t["force_error_rms_n"] <= 0.05 * F_SET
    assert t["contact_ratio"] >= 0.995
    assert t["orientation_error_rms_deg"] < 2.0
    assert not m["joint_limits_crossed"]
    for arm in ("tool_arm", "part_arm"):
        assert m["arms"][arm]["min_manipulability"] >= MANIPULABILITY_FLOOR, arm


def test_a_thinner_ring_than_the_preset_was_written_for(tmp_path):
    """r = 35 mm: at 20 mm/s the contour turns at 33°/s, above the preset's 30°/s limit. The
    controller slows down (speed override) instead of losing the contour."""
    code, m = _run(tmp_path, "ring_3d_dual", "cell.workpiece_params.cylinder_radius_m=0.035",
                   "cell.workpiece_params.collar_radius_m=0.06",
                   "start.tool_in_workpiece.xyz_mm=[0, 50, 94]")  # fmt: skip
    t = m["tracking"]
    assert code == 0 and m["completed"], m["reason"]
    assert t["coverage"] >= 0.999
    assert t["force_error_rms_n"] <= 0.05 * F_SET
    assert t["orientation_error_rms_deg"] <= 3.0
    assert 0.1 < t["speed_override_min"] < 0.95  # it did slow down (above the floor)


def test_ring_3d_single_cannot_finish_and_stops_in_control(tmp_path):
    code, m = _run(tmp_path, "ring_3d_single", anyway=True)  # the check before Run refuses it
    assert code == 1 and not m["completed"]
    assert m["outcome"] in ("joint_limit", "singularity", "unreachable")
    assert 0.1 < m["tracking"]["coverage"] < 0.9  # it says how far it got
    assert not m["joint_limits_crossed"]
    tel = np.genfromtxt(tmp_path / "out" / "telemetry.csv", delimiter=",", names=True)
    assert tel["contact_force_true_n"].max() < 2 * F_SET  # no force spike at the stop


def test_feedforward_removes_most_of_the_force_error(tmp_path):
    code, with_ff = _run(tmp_path, "ring_3d_feedforward", out="ff")
    _, without = _run(tmp_path, "ring_3d_feedforward",
                      "redundancy.part_motion.feedforward_to_tool=false", out="noff")  # fmt: skip
    assert code == 0 and with_ff["completed"]
    assert (
        with_ff["tracking"]["force_error_rms_n"] <= 0.2 * without["tracking"]["force_error_rms_n"]
    )


def test_motion_share_follows_the_weights(tmp_path):
    """Sweep the tool-arm weight (a cost: the heavier arm moves less) over 0.1 … 10 with the
    null-space objectives off: their internal motion would move share between the arms too."""
    off = [
        f"redundancy.objectives.{k}=0"
        for k in ("joint_limits", "posture", "wrist", "elbow", "shoulder")
    ]
    shares = []
    for w in (0.1, 1.0, 10.0):
        # (w = 0.1 without the objectives is refused: tool arm A5 reaches its limit 24 mm in;
        # the share is measured over the 2 s before that)
        _, m = _run(tmp_path, "ring_3d_dual", f"redundancy.tool_arm_weight={w}",
                    "moves.track.max_duration_s=2.0", *off, out=f"w{w}", anyway=True)  # fmt: skip
        shares.append(m["arms"]["tool_arm"]["motion_share"])
    assert shares[0] > shares[1] > shares[2], shares
    assert shares[0] > 0.75 and shares[-1] < 0.25, shares


def test_compare_writes_a_side_by_side_report(tmp_path, capsys):
    out = tmp_path / "cmp"
    code = main(["compare", "ring_3d_single", "ring_3d_dual", "--out", str(out)])
    assert code == 0
    # both run all the same; what the check before Run says of the one that cannot finish
    said = capsys.readouterr().out
    assert "ring_3d_single: the check before Run refuses it — moves.1.stop.distance_mm" in said
    assert "ring_3d_dual: the check before Run" not in said
    page = (out / "compare.html").read_text()
    assert "ring_3d_single" in page and "ring_3d_dual" in page and "<img" in page
    both = json.loads((out / "compare.json").read_text())
    assert both["ring_3d_dual"]["completed"] and not both["ring_3d_single"]["completed"]


def test_relative_jacobian_matches_finite_differences(rng):
    """J_rel (6×12) maps [q̇_A; q̇_B] to the twist of the tool point relative to the workpiece, at
    the task origin, world axes — checked against differences of the relative pose."""
    import pinocchio as pin

    kin = DualArmModel(holder="part_arm")
    eps = 1e-6
    for _ in range(10):
        q = rng.uniform(kin.lower * 0.8, kin.upper * 0.8)
        kin.update(q)
        p_tp = kin.position("tool_arm/tool_point").copy()
        p_wp = kin.position("workpiece").copy()
        p = p_tp + rng.normal(0, 0.05, 3)  # a task origin near the tool point
        J = shift_jacobian(kin.jacobian("tool_arm/tool_point"), p - p_tp) - shift_jacobian(
            kin.jacobian("workpiece"), p - p_wp
        )
        R_wp0 = kin.rotation("workpiece").copy()
        # the task origin as a point fixed to the tool, seen from the workpiece
        r_tool = kin.rotation("tool_arm/tool_point").T @ (p - p_tp)

        def rel(qq, r_tool=r_tool):
            kin.update(qq)
            R_tp, x_tp = kin.rotation("tool_arm/tool_point"), kin.position("tool_arm/tool_point")
            R_w, x_w = kin.rotation("workpiece"), kin.position("workpiece")
            return R_w.T @ (x_tp + R_tp @ r_tool - x_w), R_w.T @ R_tp

        J_fd = np.zeros((6, 12))
        for i in range(12):
            dq = np.zeros(12)
            dq[i] = eps
            pp, Rp = rel(q + dq)
            pm, Rm = rel(q - dq)
            J_fd[:3, i] = R_wp0 @ (pp - pm) / (2 * eps)  # workpiece-frame velocity, world axes
            J_fd[3:, i] = R_wp0 @ pin.log3(Rp @ Rm.T) / (2 * eps)
        assert np.abs(J - J_fd).max() < 1e-5


def test_wrist_objective_keeps_the_tool_arm_clear_of_its_singularity(tmp_path):
    code, with_obj = _run(tmp_path, "singularity_demo", out="with")
    _, without = _run(tmp_path, "singularity_demo", "redundancy.objectives.wrist=0", out="without")
    assert code == 0 and with_obj["completed"]
    m_with = with_obj["arms"]["tool_arm"]["min_manipulability"]
    m_without = without["arms"]["tool_arm"]["min_manipulability"]
    assert m_without * 5 <= m_with, (m_without, m_with)
    # without it, A5 really went through 0° (the wrist straightened and bent the other way)
    tel = np.genfromtxt(tmp_path / "without" / "telemetry.csv", delimiter=",", names=True)
    assert tel["q_rad_4"][0] > 0 > tel["q_rad_4"].min()


def test_a_singularity_ends_the_move_with_its_name(tmp_path):
    code, m = _run(tmp_path, "singularity_demo", "redundancy.objectives.wrist=0",
                   "redundancy.min_manipulability=0.01")  # fmt: skip
    assert code == 1 and m["outcome"] == "singularity", m["reason"]
    assert "tool_arm" in m["reason"]
    assert m["arms"]["tool_arm"]["min_manipulability"] > 0.005  # stopped near the threshold
