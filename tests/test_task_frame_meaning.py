"""One meaning of a task-frame pose (issue 12, item 1): absolute in the frame it is attached to.

The controller's task frame is read from telemetry (what it ran), never from the preset; older
(schema version 1) files are migrated with a note per change and run the frame they ran before.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from scenes.arms import rpy_to_matrix
from scenes.rotations import matrix_to_rpy_deg, rpy_deg_to_matrix
from server.session.loop import Session
from server.session.setup import prepare
from task_library.migration import migrate
from task_library.schema import SCHEMA_VERSION
from task_library.storage import PresetError, load, read_file, validate

V1_RING = """
schema_version = 1
name = "old_ring"
[cell]
workpiece = "ring_3d"
holder = "part_arm"
[start]
tool_in_workpiece = { xyz_mm = [0.0, 65.0, 94.0], rpy_deg = [-90.0, 0.0, 180.0] }
[[moves]]
name = "approach"
task_frame = { attached_to = "tool", pose = { rpy_deg = [90.0, 0.0, 0.0] } }
directions = { y = { velocity_mm_s = 10.0 } }
stop = { force_above_n = 5.0 }
[[moves]]
name = "track"
directions = { x = { velocity_mm_s = 20.0 }, y = { force_n = 20.0 } }
stop = { time_s = 1.0 }
[[moves]]
name = "tilt"
task_frame = { pose = { xyz_mm = [0.0, 0.0, 5.0], rpy_deg = [0.0, 0.0, 30.0] } }
stop = { time_s = 1.0 }
[[moves]]
name = "press"
task_frame = { attached_to = "workpiece", pose = { xyz_mm = [0.0, 50.0, 94.0] } }
directions = { z = { force_n = 5.0 } }
stop = { time_s = 1.0 }
[[moves]]
name = "after"
task_frame = { pose = { rpy_deg = [0.0, 0.0, 45.0] } }
stop = { time_s = 1.0 }
"""


def _R(pose) -> np.ndarray:
    return rpy_to_matrix(np.deg2rad(pose.rpy_deg))


def test_rpy_helpers_invert_each_other(rng):
    for rpy in rng.uniform(-179, 179, (50, 3)) * np.array([1, 0.49, 1]):
        R = np.array(rpy_deg_to_matrix(tuple(rpy)))
        np.testing.assert_allclose(R, rpy_to_matrix(np.deg2rad(rpy)), atol=1e-12)
        np.testing.assert_allclose(matrix_to_rpy_deg(tuple(map(tuple, R))), rpy, atol=1e-5)


def test_v1_file_is_migrated_to_the_frames_it_ran(tmp_path, caplog):
    path = tmp_path / "old_ring.toml"
    path.write_text(V1_RING)
    with caplog.at_level(logging.WARNING, logger="duet.presets"):
        p = read_file(path)
    assert p.schema_version == SCHEMA_VERSION == 3  # through 2 (this migration) to 3
    m = {mv.name: mv.task_frame for mv in p.moves}
    Rx90 = rpy_to_matrix(np.deg2rad([90.0, 0.0, 0.0]))
    np.testing.assert_allclose(_R(m["approach"].pose), Rx90, atol=1e-9)
    # version 1 continued the approach frame: track ran Rx(90°), tilt Rx(90°)·T(5 mm z)·Rz(30°)
    np.testing.assert_allclose(_R(m["track"].pose), Rx90, atol=1e-9)
    np.testing.assert_allclose(
        _R(m["tilt"].pose), Rx90 @ rpy_to_matrix(np.deg2rad([0, 0, 30.0])), atol=1e-9
    )
    np.testing.assert_allclose(m["tilt"].pose.xyz_mm, Rx90 @ [0, 0, 5.0], atol=1e-9)
    # a workpiece frame is kept as written; the tool chain restarts after it
    assert m["press"].attached_to == "workpiece" and m["press"].pose.xyz_mm == (0.0, 50.0, 94.0)
    assert m["after"].pose.rpy_deg == (0.0, 0.0, 45.0)
    notes = [r.getMessage() for r in caplog.records]
    assert any("schema_version: 1 → 2" in n for n in notes)
    for field in ("moves.1.task_frame.pose", "moves.2.task_frame.pose", "moves.3.task_frame.pose"):
        assert any(field in n for n in notes), (field, notes)
    # unchanged frames: no note (version 2 → 3 notes only tracking.curvature_model)
    frames = [n for n in notes if "task_frame" in n]
    assert not any("moves.4." in n or "moves.0." in n for n in frames), frames


def test_migration_leaves_current_files_and_unknown_versions_alone():
    d = load("ring_3d_dual").model_dump(mode="json", exclude_none=True)
    assert migrate(d) == (d, [])
    d["schema_version"] = 7
    assert migrate(d).data is d
    with pytest.raises(PresetError, match="schema_version"):
        validate(d)


def test_shipped_presets_run_the_frames_their_v1_files_ran():
    """The shipped files were rewritten by hand; they equal the migration of their v1 text."""
    for name in ("ring_3d_dual", "deburr_dual", "saddle_dual", "disc_single"):
        p = load(name)
        v1 = p.model_dump(mode="json", exclude_none=True)
        v1["schema_version"] = 1
        for mv in v1["moves"][1:]:  # what v1 files said: later moves inherit the approach frame
            mv.pop("task_frame", None)
        assert validate(v1).moves == p.moves, name


def test_tracking_needs_a_tool_frame():
    d = load("disc_single").model_dump(mode="json", exclude_none=True)
    d["moves"][1]["task_frame"] = {"attached_to": "workpiece"}
    with pytest.raises(PresetError, match=r"moves\.1.*attach the frame to the tool"):
        validate(d)


def _frames(session: Session, move_index: int) -> tuple[np.ndarray, np.ndarray]:
    tel = session.telemetry
    i = int(np.flatnonzero(tel["move_index"] == move_index)[0])
    return tel["task_origin_world_m"][i], tel["task_R_world"][i].reshape(3, 3)


@pytest.mark.slow
def test_executed_frame_equals_the_taught_frame_at_each_moves_start():
    """disc_single with its approach re-taught on the workpiece, then a workpiece frame after a
    tool frame that tracking has turned: each runs, at its first tick, exactly its pose in the
    workpiece frame (version 1 composed it onto the running frame: 89 mm off in the issue)."""
    d = load("disc_single").model_dump(mode="json", exclude_none=True)
    rim = {"xyz_mm": [-100.0, 0.0, 15.0], "rpy_deg": [0.0, -90.0, 0.0]}  # z = −x: outward
    d["moves"][0]["task_frame"] = {"attached_to": "workpiece", "pose": rim}
    d["moves"][0]["directions"] = {"z": {"velocity_mm_s": -10.0}}
    d["moves"][1]["stop"] = {"distance_mm": 30.0}
    press = {"xyz_mm": [-40.0, -92.0, 15.0], "rpy_deg": [10.0, 20.0, 30.0]}
    d["moves"][2] = {
        "name": "hold",
        "task_frame": {"attached_to": "workpiece", "pose": press},
        "stop": {"time_s": 0.05},
    }
    run = prepare(validate(d))
    s = Session(run)
    s.run_headless()
    assert [m.outcome for m in s.state.moves] == ["completed"] * 3, s.state.reason
    T_w_wp = run.kin.forward(run.q_start, "workpiece")  # the table does not move
    for k, pose in ((0, rim), (2, press)):
        p, R = _frames(s, k)
        p_taught = T_w_wp[:3, :3] @ (np.array(pose["xyz_mm"]) / 1000) + T_w_wp[:3, 3]
        R_taught = T_w_wp[:3, :3] @ rpy_to_matrix(np.deg2rad(pose["rpy_deg"]))
        angle = np.degrees(np.arccos(np.clip((np.trace(R_taught.T @ R) - 1) / 2, -1, 1)))
        assert np.linalg.norm(p - p_taught) < 1e-6 and angle < 1e-4, (k, p - p_taught, angle)
    # the tool frame of the track move is its pose in the tool-point frame: here identity
    p1, R1 = _frames(s, 1)
    tel = s.telemetry
    i = int(np.flatnonzero(tel["move_index"] == 1)[0])
    run.kin.update(tel["q_rad"][i])
    T_w_tp = run.kin.pose("tool_arm/tool_point")
    np.testing.assert_allclose(R1, T_w_tp[:3, :3], atol=1e-9)
    np.testing.assert_allclose(p1, T_w_tp[:3, 3], atol=1e-9)
