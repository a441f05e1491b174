"""Each browser its own move (issue 28 item 6): `EditorView`s of one `PresetEditor` — the
selection is a view's own, the preset is shared, and a form over a view shows its move."""

from __future__ import annotations

from task_library.storage import load
from web_panels.editor import EditorView, PresetEditor


def _editor() -> PresetEditor:
    return PresetEditor(load("disc_single"))  # approach, track, retract


def test_each_view_selects_its_own_move():
    editor = _editor()
    a, b = EditorView(editor), EditorView(editor)
    seen: dict[str, list[int]] = {"a": [], "b": []}
    a.subscribe(lambda v: seen["a"].append(v.selected))
    b.subscribe(lambda v: seen["b"].append(v.selected))
    a.select(1)
    b.select(0)
    assert (a.selected, b.selected) == (1, 0)
    assert seen["a"][-1] == 1 and all(i == 0 for i in seen["b"])
    assert editor.selected == 1  # the move selected last in any view (a's; b's was already 0)
    # an edit of b's move by b: the preset has it, a still shows its own move
    b.edit_move(lambda m: m["directions"]["y"].update(velocity_mm_s=12.0))
    assert editor.preset.moves[0].directions.y.velocity_mm_s == 12.0
    assert (a.selected, b.selected) == (1, 0) and seen["a"][-1] == 1


def test_an_edit_that_returns_a_move_moves_only_that_views_selection():
    editor = _editor()
    a, b = EditorView(editor), EditorView(editor)
    a.select(2)

    def add_copy(d):
        d["moves"].insert(1, dict(d["moves"][0], name="approach_2"))
        return 1

    b.edit(add_copy, what="add")
    assert [m.name for m in editor.preset.moves][:2] == ["approach", "approach_2"]
    assert (a.selected, b.selected) == (2, 1)


def test_a_new_preset_brings_every_view_to_the_first_move_and_a_closed_view_stops_listening():
    editor = _editor()
    a, b = EditorView(editor), EditorView(editor)
    a.select(1)
    b.select(2)
    calls: list[int] = []
    b.subscribe(lambda v: calls.append(v.selected))
    editor.replace(load("polygon_single"))
    assert (a.selected, b.selected) == (0, 0) and calls[-1] == 0
    b.close()
    n = len(calls)
    a.select(1)
    editor.refresh()
    assert len(calls) == n  # b left: nothing reaches it
    assert EditorView(editor).selected == 0  # a browser that arrives starts on move 1
