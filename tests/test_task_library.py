"""The preset schema and the task library: validation messages, atomic saves, read-only shipped."""

from __future__ import annotations

import math

import pytest

from task_library.overrides import apply_overrides
from task_library.schema import json_schema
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
    d["schema_version"] = 3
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
