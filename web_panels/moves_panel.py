"""The moves list: select the move the other panels edit; add, remove, reorder, rename."""

from __future__ import annotations

import re
from typing import Any

import viser

from task_library.schema import NAME_PATTERN, Preset
from web_panels.editor import EditorView, PresetEditor
from web_panels.form import Form
from web_panels.guard import Guard


def _label(p: Preset, i: int) -> str:
    return f"{i + 1}. {p.moves[i].name}"


def _options(h: Any, p: Preset, _i: int) -> None:
    opts = tuple(_label(p, k) for k in range(len(p.moves)))
    if tuple(h.options) != opts:
        h.options = opts


def unique_name(base: str, taken: set[str]) -> str:
    base = re.sub(r"_\d+$", "", base)[:58] or "move"
    k = 2
    while f"{base}_{k}" in taken:
        k += 1
    return f"{base}_{k}"


class MovesPanel:
    def __init__(
        self,
        server: viser.ViserServer | viser.ClientHandle,
        guard: Guard,
        editor: PresetEditor | EditorView,
        form: Form,
        order: float | None = None,
    ) -> None:
        """`server`: a browser's client for panels of its own (`move_views`)."""
        self.editor = editor
        gui = server.gui
        with gui.add_folder("Moves", order=order):
            p = editor.preset
            self.select = gui.add_dropdown("Move", tuple(_label(p, k) for k in range(len(p.moves))))
            form.bind(self.select, _label, self._write_select, "select move", _options)
            self.name = gui.add_text("Name", p.moves[0].name)
            form.bind_move(self.name, ("name",))
            self.buttons = gui.add_button_group("Edit", ("Add", "Remove", "Up", "Down"))
            self.buttons.on_click(guard.wrap(self._on_button, "moves"))

    def _write_select(self, d: dict[str, Any], _i: int, v: str) -> int:
        return int(v.split(".", 1)[0]) - 1

    def _on_button(self, event: Any) -> None:
        action = event.target.value
        moves = self.editor.preset.moves
        i = self.editor.selected
        if action == "Remove" and len(moves) == 1:
            raise ValueError("a preset needs at least one move")

        def change(d: dict[str, Any]) -> int:
            ms = d["moves"]
            if action == "Add":  # a copy of the selected move, right after it
                copy = dict(ms[i])
                copy["name"] = unique_name(ms[i]["name"], {m["name"] for m in ms})
                assert re.fullmatch(NAME_PATTERN, copy["name"])
                ms.insert(i + 1, copy)
                return i + 1
            if action == "Remove":
                del ms[i]
                return max(0, i - 1)
            j = i - 1 if action == "Up" else i + 1
            if 0 <= j < len(ms):
                ms[i], ms[j] = ms[j], ms[i]
                return j
            return i

        self.editor.edit(change)
