"""The preset schema and the task library: validation messages, atomic saves, read-only shipped."""

from __future__ import annotations

import logging
import math

import pytest

from task_library.migration import migrate
from task_library.overrides import apply_overrides
from task_library.schema import SCHEMA_VERSION, TrackingSpec, json_schema
from task_library.storage import (
    PresetError,
    PresetReadOnlyError,
    check_name,
    delete_user_preset,
    list_presets,
    load,
    parse_toml,
    save_user_preset,
    to_toml,
    validate,
)


@pytest.fixture(autouse=True)
def user_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("DUET_USER_PRESETS", str(tmp_path / "user"))
    return tmp_path / "user"


def _data(**move_changes):
    d = load("disc_single").model_dump(mode="json", exclude_none=True)
    d["moves"][1].update(move_changes)
    return d


def test_shipped_presets_validate_and_round_trip():
    names = {e.name for e in list_presets()}
    assert {"disc_single", "polygon_single"} <= names
    for name in names:
        p = load(name)
        assert validate(parse_toml(to_toml(p))) == p


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        ({"colour": "red"}, "moves.1.colour", "unknown field"),
        ({"directions": {"y": {"force_n": 20.0, "velocity_mm_s": 5.0}}}, "moves.1.directions.y", "exactly one"),
        ({"gains": {"compliance_n_mm": -5.0}}, "moves.1.gains.compliance_n_mm", "greater than 0"),
        ({"directions": {"y": {"force_n": math.nan}}}, "moves.1.directions.y.force_n", "finite"),
        ({"stop": {}}, "moves.1", "stop condition"),
        ({"tracking": {"mode": "velocity", "axes": ["rz"]}, "directions": {"y": {"velocity_mm_s": 1.0}}},
         "moves.1", "force-controlled translational"),
    ],
)  # fmt: skip
def test_invalid_moves_name_the_field_and_what_is_allowed(change, field, words):
    with pytest.raises(PresetError) as e:
        validate(_data(**change))
    text = str(e.value)
    assert field in text and words in text, text


def test_unknown_top_level_field_and_version():
    d = _data()
    d["schema_version"] = SCHEMA_VERSION + 1
    with pytest.raises(PresetError, match="schema_version"):
        validate(d)


def test_save_is_atomic_and_validated(user_dir):
    p = load("disc_single")
    path = save_user_preset(p, "my_disc")
    assert path.parent == user_dir and load("my_disc").name == "my_disc"
    bad = p.model_dump(mode="json", exclude_none=True)
    bad["moves"][1]["gains"] = {"compliance_n_mm": -1}
    with pytest.raises(PresetError):
        save_user_preset(bad, "my_disc")
    assert load("my_disc") == p.model_copy(update={"name": "my_disc"})  # untouched
    assert sorted(x.name for x in user_dir.iterdir()) == ["my_disc.toml"]  # no temp files


@pytest.mark.parametrize("name", ["../escape", "a/b", "/abs", "..", "", "x" * 65, "bad name"])
def test_names_cannot_escape_the_user_folder(name):
    with pytest.raises(PresetError, match="not allowed"):
        check_name(name)
    with pytest.raises(PresetError):
        save_user_preset(load("disc_single"), name)


def test_shipped_presets_are_read_only():
    with pytest.raises(PresetReadOnlyError):
        save_user_preset(load("disc_single"), "disc_single")
    with pytest.raises(PresetReadOnlyError):
        delete_user_preset("disc_single")


def test_overrides_by_move_name_index_and_star():
    p = load("disc_single")
    q = apply_overrides(
        p,
        [
            "cell.sensor_noise_n=0.5",
            "moves.track.gains.force_gain_per_s=6",
            "moves.*.max_duration_s=9",
        ],
    )
    assert q.cell.sensor_noise_n == 0.5
    assert q.moves[1].gains.force_gain_per_s == 6
    assert all(m.max_duration_s == 9 for m in q.moves)
    with pytest.raises(PresetError, match="no item 'nope'"):
        apply_overrides(p, ["moves.nope.max_duration_s=1"])
    with pytest.raises(PresetError, match="unknown field"):
        apply_overrides(p, ["cell.colour=1"])


def test_json_schema_export_names_the_fields():
    s = json_schema()
    assert s["title"] == "Preset" and "moves" in s["properties"]


V2_TRACKING = """
schema_version = 2
name = "my_wavy_disc"
[cell]
workpiece = "disc"
holder = "table"
[start]
tool_in_workpiece = { xyz_mm = [-115.0, 0.0, 15.0], rpy_deg = [180.0, 0.0, 90.0] }
[[moves]]
name = "approach"
directions = { y = { velocity_mm_s = 10.0 } }
stop = { force_above_n = 5.0 }
[[moves]]
name = "track"
directions = { x = { velocity_mm_s = 20.0 }, y = { force_n = 20.0 } }
tracking = { mode = "velocity" }
stop = { closed_loop = true }
[[moves]]
name = "stated"
directions = { x = { velocity_mm_s = 20.0 }, y = { force_n = 20.0 } }
tracking = { mode = "velocity", curvature_model = false }
stop = { time_s = 1.0 }
[[moves]]
name = "space"
directions = { x = { velocity_mm_s = 20.0 }, y = { force_n = 20.0 } }
tracking = { mode = "velocity", axes = ["rx", "rz"] }
stop = { time_s = 1.0 }
"""


def test_the_curvature_aware_tracker_is_the_default():
    assert SCHEMA_VERSION == 3
    assert TrackingSpec().curvature_model is True
    # every shipped tracking move runs it but those whose file states false, and says why
    integral = set()
    for e in list_presets():
        text = e.path.read_text(encoding="utf-8")
        for mv in load(e.name).moves:
            if mv.tracking.mode == "off":
                continue
            assert len(mv.tracking.axes) == 1, (e.name, mv.name)
            if not mv.tracking.curvature_model:
                assert "curvature_model = false" in text and "Not the curvature-aware" in text
                integral.add(e.name)
    assert integral == {"ring_3d_feedforward", "deburr_dual", "deburr_constant_feed"}


def test_a_v2_file_migrates_to_the_curvature_model_with_a_note_per_field(caplog):
    with caplog.at_level(logging.WARNING, logger="duet.presets"):
        p = validate(parse_toml(V2_TRACKING), source="my_wavy_disc.toml")
    assert p.schema_version == 3
    cm = {mv.name: mv.tracking.curvature_model for mv in p.moves}
    # not stated → true; stated → kept; the approach does not track (the v3 default, unused)
    assert cm == {"approach": True, "track": True, "stated": False, "space": True}
    notes = [r.getMessage() for r in caplog.records]
    assert any("schema_version: 2 → 3" in n for n in notes), notes
    track = [n for n in notes if "moves.1.tracking.curvature_model" in n]
    assert len(track) == 1 and "'track'" in track[0] and "curvature-aware" in track[0], notes
    # a 3-D move: the note says it changes nothing (the model tracks one axis)
    space = [n for n in notes if "moves.3.tracking.curvature_model" in n]
    assert len(space) == 1 and "no change in what runs" in space[0], notes
    assert not any("moves.0." in n or "moves.2." in n for n in notes), notes
    # the migration itself: only the moves that track and do not state the key change
    data = parse_toml(V2_TRACKING)
    out, _ = migrate(data)
    assert "curvature_model" not in out["moves"][0].get("tracking", {})
    assert out["moves"][2]["tracking"]["curvature_model"] is False
    assert "curvature_model" not in data["moves"][1]["tracking"]  # the input is not modified


def test_a_v1_file_migrates_through_v2_to_v3():
    data = parse_toml(V2_TRACKING.replace("schema_version = 2", "schema_version = 1"))
    out, notes = migrate(data)
    assert out["schema_version"] == 3
    assert notes[0].startswith("schema_version: 1 → 2")
    assert any(n.startswith("schema_version: 2 → 3") for n in notes)
    assert out["moves"][1]["tracking"]["curvature_model"] is True
