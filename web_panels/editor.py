"""The editor state: one validated `Preset`, shared by every browser.

Edits are functions on the preset's plain-dict form; the result is validated back into a
`Preset` before it replaces the current one, so the editor never holds an invalid preset and a
preset loaded and saved without edits round-trips exactly. A refused edit raises `PresetError`
(its message lists `field: problem`) and leaves the state untouched.

Listeners run under the editor's lock, so widgets are refreshed in the order edits happened even
when two browsers edit at once.

The editor also keeps what an operator needs to edit safely: an undo/redo history of whole
presets (a preset is immutable, so a history entry is just a reference), the preset as last
loaded or saved (`dirty` = there are edits no file holds), and who made the last edit of what
(`last_edit`), so two browsers editing one task see each other's changes named.

Which move a browser's move panels show is that browser's own (`EditorView`, issue 28 item 6).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from task_library.schema import Preset
from task_library.storage import validate

Listener = Callable[["PresetEditor"], None]
HISTORY = 100  # undo steps kept


@dataclass(frozen=True)
class EditNote:
    """The last change: what (a field path or an action), by whom (viser client id), when."""

    what: str
    client_id: int | None
    time_s: float


class PresetEditor:
    def __init__(self, preset: Preset, base_dir: Path | None = None) -> None:
        self._preset = preset
        self._base_dir = base_dir
        self._selected = 0
        self._lock = threading.RLock()
        self._listeners: list[Listener] = []
        self._undo: list[tuple[Preset, Path | None]] = []
        self._redo: list[tuple[Preset, Path | None]] = []
        self._saved: Preset | None = preset  # the preset a file holds (None: none does)
        self.last_edit: EditNote | None = None
        self.generation = 0  # +1 per whole new preset (`replace`): the views start at move 1

    @property
    def lock(self) -> threading.RLock:
        return self._lock

    @property
    def preset(self) -> Preset:
        return self._preset

    @property
    def base_dir(self) -> Path | None:
        """Folder that relative mesh paths in the preset are resolved against."""
        return self._base_dir

    @property
    def selected(self) -> int:
        """Index of the move selected last (each browser's move panels show their own:
        `EditorView`)."""
        return min(self._selected, len(self._preset.moves) - 1)

    def subscribe(self, listener: Listener) -> None:
        with self._lock:  # (a browser's panels subscribe when it connects, on viser's thread)
            self._listeners.append(listener)

    def unsubscribe(self, listener: Listener) -> None:
        with self._lock:
            if listener in self._listeners:
                self._listeners.remove(listener)

    @property
    def dirty(self) -> bool:
        """The editor holds edits that no file holds (since the last load or save)."""
        return self._preset != self._saved

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    def mark_saved(self) -> None:
        with self._lock:
            self._saved = self._preset
            self._notify()

    def _push_history(self) -> None:
        self._undo.append((self._preset, self._base_dir))
        del self._undo[:-HISTORY]
        self._redo.clear()

    def _note(self, what: str, client_id: int | None) -> None:
        self.last_edit = EditNote(what, client_id, time.time())

    def edit(
        self,
        change: Callable[[dict[str, Any]], int | None],
        *,
        what: str = "edit",
        client_id: int | None = None,
    ) -> Preset:
        """Apply `change` to a dict copy; it may return a new selected move index."""
        with self._lock:
            data = self._preset.model_dump()
            selected = change(data)
            new = validate(data, source="edit")
            changed = new != self._preset
            if changed:
                self._push_history()
                self._note(what, client_id)
            self._preset = new
            if selected is not None:
                changed |= selected != self._selected
                self._selected = selected
            if changed:
                self._notify()
            return new

    def edit_move(self, change: Callable[[dict[str, Any]], None]) -> Preset:
        """Edit the selected move's dict."""

        def apply(data: dict[str, Any]) -> None:
            change(data["moves"][self.selected])

        return self.edit(apply)

    def select(self, index: int) -> None:
        with self._lock:
            index = max(0, min(int(index), len(self._preset.moves) - 1))
            if index != self._selected:
                self._selected = index
                self._notify()

    def replace(
        self,
        preset: Preset,
        base_dir: Path | None = None,
        *,
        saved: bool = True,
        what: str = "load",
        client_id: int | None = None,
    ) -> None:
        """A whole new preset (loaded: `saved`, a file holds it; proposed: not). Undo brings
        the one it replaced back."""
        with self._lock:
            if preset != self._preset or base_dir != self._base_dir:
                self._push_history()
                self._note(what, client_id)
            self._preset = preset
            self._base_dir = base_dir
            self._saved = preset if saved else None
            self._selected = 0
            self.generation += 1
            self._notify()

    def undo(self, client_id: int | None = None) -> bool:
        return self._step(self._undo, self._redo, "undo", client_id)

    def redo(self, client_id: int | None = None) -> bool:
        return self._step(self._redo, self._undo, "redo", client_id)

    def _step(self, source: list, target: list, what: str, client_id: int | None) -> bool:
        with self._lock:
            if not source:
                return False
            target.append((self._preset, self._base_dir))
            self._preset, self._base_dir = source.pop()
            self._note(what, client_id)
            self._notify()
            return True

    def refresh(self) -> None:
        """Re-send the state to the listeners (e.g. to undo a refused widget edit)."""
        with self._lock:
            self._notify()

    def _notify(self) -> None:
        for listener in list(self._listeners):
            listener(self)


class EditorView:
    """One browser's view of the shared editor: its own selected move (the move its move panels
    show and edit); the preset, its history and everything else are the editor's. An edit that
    returns a move index (select, add, remove, reorder) moves this view's selection only; a
    whole new preset (`replace`) brings every view back to the first move. Listeners get the
    view: those of the editor on every change of the preset, its own also when its selection
    changes."""

    def __init__(self, editor: PresetEditor) -> None:
        self.editor = editor
        self._selected = 0  # a browser that arrives starts on the first move
        self._generation = editor.generation
        self._own: list[Listener] = []
        self._relays: list[Listener] = []

    def __getattr__(self, name: str) -> Any:  # preset, lock, base_dir, dirty, undo, replace …
        return getattr(self.editor, name)

    @property
    def selected(self) -> int:
        with self.editor.lock:
            if self.editor.generation != self._generation:
                self._generation, self._selected = self.editor.generation, 0
            return min(self._selected, len(self.editor.preset.moves) - 1)

    def subscribe(self, listener: Listener) -> None:
        def relay(_editor: PresetEditor) -> None:
            listener(self)  # type: ignore[arg-type]

        self._own.append(listener)
        self._relays.append(relay)
        self.editor.subscribe(relay)

    def close(self) -> None:
        """Stop listening (the browser left)."""
        for relay in self._relays:
            self.editor.unsubscribe(relay)
        self._own.clear()
        self._relays.clear()

    def select(self, index: int) -> None:
        """Select a move in this view. The editor's `selected` follows (the move selected last
        in any browser: what a browser without move panels of its own acts on)."""
        with self.editor.lock:
            index = max(0, min(int(index), len(self.editor.preset.moves) - 1))
            if index == self.selected:
                return
            self._selected = index
            if index != self.editor.selected:
                self.editor.select(index)  # notifies every listener, this view's included
            else:
                for listener in list(self._own):
                    listener(self)  # type: ignore[arg-type]

    def edit(self, change: Callable[[dict[str, Any]], int | None], **kw: Any) -> Preset:
        """The editor's `edit`; a move index `change` returns selects that move in this view."""
        chosen: list[int | None] = []

        def apply(data: dict[str, Any]) -> None:
            chosen.append(change(data))

        with self.editor.lock:
            new = self.editor.edit(apply, **kw)
            if chosen and chosen[0] is not None:
                self.select(chosen[0])
            return new

    def edit_move(self, change: Callable[[dict[str, Any]], None]) -> Preset:
        """Edit this view's selected move's dict."""

        def apply(data: dict[str, Any]) -> None:
            change(data["moves"][self.selected])

        return self.edit(apply)
