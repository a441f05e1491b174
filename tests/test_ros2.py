"""Duet over ROS 2, for real: rclpy and Fast DDS from the PyPI wheels (`make ros2`), two processes
(`duet plant` and `duet run --cell ros2`) in a private network namespace (`unshare -n`, only
`lo`, Fast DDS's shared-memory transport, a random ROS_DOMAIN_ID), no UDP socket open.

A lock-stepped run over ROS 2 is the in-process run: the same readings reach the controller (the
telemetry is identical), so its figures, scored on the plant's truth with the same metrics code
(`server.ros2.scoring`), match the in-process run's with the same seed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from server.ros2 import env as ros_env
from server.ros2 import netns
from server.ros2.cell_file import CELLS_DIR, CellFileError, load_cell_file

ROOT = Path(__file__).resolve().parents[1]
_MISSING = (
    ""
    if ros_env.site_packages(ros_env.prefix()).is_dir()
    else f"ROS 2 wheels not installed in {ros_env.prefix()} (make ros2)"
) or netns.available()
needs_ros = pytest.mark.skipif(
    bool(_MISSING) and not os.environ.get("CI"), reason=_MISSING or "ROS 2 available"
)


# --- no ROS needed ------------------------------------------------------------------------------
def test_shipped_cell_files_validate_and_errors_name_the_field(tmp_path):
    duet = load_cell_file()
    assert duet.sync == "lockstep" and duet.control_period_ms == 4.0
    assert duet.joint_names[0] == "tool_arm/A1" and len(duet.joint_names) == 12
    ur = load_cell_file(CELLS_DIR / "ur5e_pair.toml")
    assert ur.tool_arm.commands_topic == "/tool_arm/forward_velocity_controller/commands"
    assert ur.wrench.frame_id == "tool_arm_tool0_controller"
    text = (CELLS_DIR / "duet_plant.toml").read_text()
    cases = {
        "extra": (text.replace("[wrench]", "[wrench]\nframe = 'x'"), "wrench.frame"),
        "missing": (text.replace('frame_id = "tool_arm/ft_site"', ""), "wrench.frame_id"),
        "duplicate": (text.replace('"tool_arm/A2"', '"tool_arm/A1"'), "tool_arm"),
        "shared": (text.replace('"part_arm/A1"', '"tool_arm/A6"'), "part_arm.joints"),
        "topic": (text.replace('"/joint_states"', '"joint states"', 1), "tool_arm.joint_states"),
        "period": (text.replace("control_period_ms = 4.0", "control_period_ms = 0"), "control"),
    }
    for kind, (body, field) in cases.items():
        f = tmp_path / f"{kind}.toml"
        f.write_text(body)
        with pytest.raises(CellFileError, match=field.replace(".", r"\.")):
            load_cell_file(f)
    with pytest.raises(CellFileError, match="cannot read"):
        load_cell_file(tmp_path / "nope.toml")


def test_the_ros_wheels_stay_out_of_the_main_venv():
    """The bootstrapper's .pth would re-exec every interpreter of the venv (pytest, xdist and
    Dask workers): it must not be in the main venv, and importing the project's ROS 2 helpers
    imports no rclpy."""
    site = Path(sys.prefix) / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}"
    assert not list(site.glob("site-packages/ros_wheels_bootstrapper*"))
    code = (
        "import sys, server.ros2.env, server.ros2.cell_file, server.ros2.scoring, "
        "server.ros2.netns; print(sorted(m for m in sys.modules if m.startswith(('rclpy', "
        "'ros_wheels'))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert out.stdout.strip() == "[]"
    env = ros_env.dds_environment({"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"})
    assert env["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"  # a user's choice is kept
    assert ros_env.dds_environment({})["FASTDDS_BUILTIN_TRANSPORTS"] == "SHM"


# --- over ROS 2 ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def config_dir(tmp_path_factory) -> Path:
    """An isolated DUET_CONFIG_DIR holding accepted payload identifications, so that the plant,
    the run over ROS 2 and the in-process run all use the same payload."""
    from server.session import identification as ident
    from task_library.storage import load

    d = tmp_path_factory.mktemp("ros2_config")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DUET_CONFIG_DIR", str(d))
        for name in ("disc_single", "ring_3d_dual"):
            preset = load(name)
            key = ident.store_key(preset)
            if ident.stored_payload(preset.cell) is None:
                ident.save_identification(key, ident.identify(preset))
    return d


def _start_scenario(out: Path, config: Path, *args: str) -> subprocess.Popen:
    argv = netns.wrap([sys.executable, "-m", "server.ros2.netns", *args, "--out", str(out)])
    env = netns.ros_environment()
    env["DUET_CONFIG_DIR"] = str(config)
    return subprocess.Popen(argv, env=env, cwd=ROOT)


def _stop_scenario(proc: subprocess.Popen) -> None:
    """A scenario left running by a failed test: ended with its plant and run, so that no
    process of it publishes into the next test."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)  # the harness interrupts its plant and run on the way
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def _finish_scenario(proc: subprocess.Popen, out: Path, timeout_s: float = 900.0) -> dict:
    rc = proc.wait(timeout=timeout_s)
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in out.glob("*.log"))
    assert rc == 0, logs
    return json.loads((out / "scenario.json").read_text())


def _scenario(out: Path, config: Path, *args: str, timeout_s: float = 900.0) -> dict:
    return _finish_scenario(_start_scenario(out, config, *args), out, timeout_s)


def _in_process(preset_name: str, out: Path) -> dict:
    from server.session.runner import run_preset
    from task_library.storage import load

    metrics, _ = run_preset(load(preset_name), out)
    return metrics


@needs_ros
@pytest.mark.slow
@pytest.mark.parametrize("preset_name", ["disc_single", "ring_3d_dual"])
def test_a_run_over_ros2_scores_as_the_in_process_run(
    tmp_path, config_dir, monkeypatch, preset_name
):
    from server.ros2.scoring import score
    from task_library.storage import load

    monkeypatch.setenv("DUET_CONFIG_DIR", str(config_dir))
    # lock-stepped, the plant and the run take turns on one core: the in-process run meanwhile
    proc = _start_scenario(tmp_path, config_dir, "pair", preset_name)
    try:
        ref = _in_process(preset_name, tmp_path / "in_process")
        res = _finish_scenario(proc, tmp_path)
    finally:
        _stop_scenario(proc)
    assert res["udp_sockets"] == [], "DDS opened a UDP socket"
    run = json.loads((tmp_path / "run" / "metrics.json").read_text())
    plant = json.loads((tmp_path / "plant" / "plant.json").read_text())
    link = json.loads((tmp_path / "run" / "ros2.json").read_text())
    assert res["run_rc"] == 0 and run["outcome"] == "completed", run["reason"]
    assert run["ground_truth"] is False  # the run itself saw only what a robot shows
    # every command set the run sent ran one period of the plant, none was refused
    assert plant["commands_rejected"] == 0
    assert link["commands_sent"] == plant["command_sets"]
    assert plant["periods_stepped"] - plant["periods_after_timeouts"] == link["commands_sent"]
    truth = score(load(preset_name), tmp_path / "run", tmp_path / "plant")
    assert truth["ground_truth"] is True and truth["outcome"] == ref["outcome"] == "completed"
    t, r = truth["tracking"], ref["tracking"]
    assert abs(t["coverage"] - r["coverage"]) <= 0.005, (t["coverage"], r["coverage"])
    assert abs(t["force_error_rms_n"] - r["force_error_rms_n"]) <= 0.02, (
        t["force_error_rms_n"],
        r["force_error_rms_n"],
    )
    assert abs(run["sim_time_s"] - ref["sim_time_s"]) < 1e-6
    # the plant's own figures agree with the run's truth
    assert abs(plant["truth"]["coverage"] - r["coverage"]) <= 0.01


@needs_ros
@pytest.mark.slow
def test_a_short_command_is_rejected_and_the_plant_holds_the_last(tmp_path, config_dir):
    n = 100
    res = _scenario(
        tmp_path, config_dir, "short", "disc_single", f"--plant-arg=--command-timeout-periods={n}"
    )
    plant = json.loads((tmp_path / "plant" / "plant.json").read_text())
    assert res["udp_sockets"] == []
    assert plant["commands_rejected"] == 1
    rec = np.load(tmp_path / "plant" / "truth.npz")
    held, qd = rec["qd_cmd_held"][:, 0], rec["qd_rad_s"][:, 0]
    (stop,) = plant["timeout_stops"]
    k = stop["period"]  # the row of the period that timed out
    # up to the timeout the tool arm's A1 is held at the last valid command, moving at it
    moving = np.flatnonzero(held == res["commanded"])
    assert len(moving) and moving[-1] == k, (moving[-5:], k)
    assert abs(qd[k] - res["commanded"]) < 0.1 * res["commanded"]
    # the timeout counted its periods (realtime) and stopped the arms
    assert n <= stop["periods_without_command"] <= n + 1
    assert np.all(held[k + 1 :] == 0.0)
    assert stop["periods_to_rest"] is not None and stop["periods_to_rest"] <= 20
    assert res["velocity_at_end"] < 1e-3


@needs_ros
@pytest.mark.slow
def test_kill_9_of_the_run_the_plants_command_timeout_stops_the_arms(tmp_path, config_dir):
    n = 50  # periods: 0.2 s of wall time in lock-step
    res = _scenario(
        tmp_path,
        config_dir,
        "pair",
        "disc_single",
        f"--plant-arg=--command-timeout-periods={n}",
        "--kill-at-period=2000",
    )
    plant = json.loads((tmp_path / "plant" / "plant.json").read_text())
    assert res["killed"] and res["udp_sockets"] == []
    assert plant["command_timeouts"] >= 1
    stop = plant["timeout_stops"][0]
    assert stop["period"] >= 2000
    # in lock-step the timeout is N periods' worth of wall time without a command
    assert n * 0.004 <= stop["wall_s_without_command"] <= n * 0.004 + 0.1
    # then the arms were brought to rest within a few periods (servo delay and lag)
    assert stop["periods_to_rest"] is not None and stop["periods_to_rest"] <= 20
    rec = np.load(tmp_path / "plant" / "truth.npz")
    assert np.max(np.abs(rec["qd_rad_s"][-1])) < 1e-3
    assert np.all(rec["qd_cmd_held"][stop["period"] + 1 :] == 0.0)


@needs_ros
@pytest.mark.slow
def test_a_calibration_over_ros2_recovers_the_offset_as_in_process(tmp_path, config_dir):
    import io

    from server.session.calibration_report import calibrate
    from task_library.calibration import CalibrationSpec, validate_calibration
    from task_library.overrides import apply_to_data

    sets = [
        "cell.part_arm_base_offset.xyz_mm=[3, 4, 0]",
        "cell.part_arm_base_offset.rpy_deg=[0, 0, 1]",
    ]
    args = [f"--plant-arg=--set={s}" for s in sets] + [f"--run-arg=--set={s}" for s in sets]
    proc = _start_scenario(tmp_path, config_dir, "pair", "calibration", *args)
    try:
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("DUET_CONFIG_DIR", str(config_dir))
            data = apply_to_data(CalibrationSpec().model_dump(mode="json"), sets)
            spec = validate_calibration(data, source="test")
            assert calibrate(spec, tmp_path / "in_process", accept=False, out=io.StringIO())
        ref = json.loads((tmp_path / "in_process" / "calibration.json").read_text())
        res = _finish_scenario(proc, tmp_path)
    finally:
        _stop_scenario(proc)
    assert res["run_rc"] == 0 and res["udp_sockets"] in ([], None)
    got = json.loads((tmp_path / "run" / "calibration.json").read_text())
    assert "translation_error_mm" not in got  # a cell over ROS 2 has no truth
    # the same touches, the same fit: the offset recovered as in process
    assert np.allclose(got["xyz_mm"], ref["xyz_mm"], atol=0.05), (got["xyz_mm"], ref["xyz_mm"])
    assert np.allclose(got["rpy_deg"], ref["rpy_deg"], atol=0.005)
    err_mm = np.linalg.norm(np.subtract(got["xyz_mm"], ref["true_xyz_mm"]))
    assert err_mm <= max(2.0, ref["translation_error_mm"] + 0.05)


@needs_ros
@pytest.mark.slow
def test_the_workbenchs_robot_streams_at_rest_and_names_a_silent_driver(tmp_path, config_dir):
    """A Ros2Cell held as `duet serve --cell ros2` holds it, on a realtime plant: its reading
    follows the joint states with nothing commanded, it reports no problem, its reset (the
    joint move to a task's start) goes 2° at no more than the safe 10°/s and arrives; once the
    plant is stopped, `problems()` names the silent topics."""
    res = _scenario(tmp_path, config_dir, "idle", "disc_single")
    assert res["label"].startswith("ROS 2 · ")
    # the plant's clock moved on in the 0.5 s between the two readings (how far depends on
    # how fast the loaded machine lets the realtime plant run, so only that it moved)
    assert res["streamed_s"] > 0.0, res
    assert res["problems_live"] == []
    assert res["reset_max_command_deg_s"] <= 10.0 + 1e-9, res
    assert res["reset_error_deg"] <= 0.05 + 1e-9, res
    assert res["udp_sockets"] == [], "DDS opened a UDP socket"
    silent = res["problems_after_plant_stopped"]
    assert any("/joint_states" in p and "no joint state" in p for p in silent), silent
    assert any("wrench" in p for p in silent), silent
