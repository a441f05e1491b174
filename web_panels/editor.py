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
        """Index of the move the move-level panels show and edit."""
        return min(self._selected, len(self._preset.moves) - 1)

    def subscribe(self, listener: Listener) -> None:
        self._listeners.append(listener)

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
        for listener in self._listeners:
            listener(self)
