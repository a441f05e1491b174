"""Two-way bindings between viser widgets and the editor's preset.

Each binding says how to read its widget value from (preset, selected move) and how to write a
widget value into the preset's dict form. A widget change is one small edit (only that field),
so an echo of a refresh can never mix stale widget values into the preset. After every accepted
or refused edit all widgets are refreshed from the editor: a refused value snaps back to the last
valid state in every browser.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from task_library.schema import Preset
from task_library.storage import PresetError
from web_panels.editor import PresetEditor
from web_panels.guard import Guard

log = logging.getLogger("duet.web")

Read = Callable[[Preset, int], Any]
Write = Callable[[dict[str, Any], int, Any], int | None]
Decorate = Callable[[Any, Preset, int], None]


@dataclass(frozen=True)
class Binding:
    handle: Any
    read: Read
    decorate: Decorate | None = None


def get_path(obj: Any, path: Sequence[str]) -> Any:
    for key in path:
        obj = getattr(obj, key)
    return obj


def set_path(data: dict[str, Any], path: Sequence[str], value: Any) -> None:
    for key in path[:-1]:
        data = data[key]
    data[path[-1]] = value


def _identity(v: Any) -> Any:
    return v


def none_as_zero(v: Any) -> float:
    """Optional positive numbers show as 0 = off (0 is never a valid value for them)."""
    return 0.0 if v is None else float(v)


def zero_as_none(v: Any) -> float | None:
    return None if float(v) == 0.0 else float(v)


FIELD_PATH = re.compile(r"^[\w.()\-]+: ")  # a problem line's 'moves.1.gains.force_per_s: '
# a schema path inside a message: moves.1.limits.max_force_n, start.tool_in_workpiece, cell.x
SCHEMA_PATH = re.compile(r"\b(?:moves\.\d+|start|cell|redundancy)(?:\.[A-Za-z_]\w*)+")
MOVE_PATH = re.compile(r"^moves\.(\d+)\.(.+)$")


def refusal(e: PresetError, label: str) -> PresetError:
    """A refused edit as the operator reads it: the field's label, not its schema path."""
    lines = e.problems or [str(e)]
    return PresetError(f"{label}: " + "; ".join(FIELD_PATH.sub("", p, count=1) for p in lines))


class Form:
    def __init__(self, editor: PresetEditor, guard: Guard) -> None:
        self.editor = editor
        self.guard = guard
        self._bindings: list[Binding] = []
        # schema path (a move's without its index: moves.gains.force_gain_per_s) → its widget
        self._fields: dict[str, Any] = {}
        # the forms of each browser's own move panels (`link`): problems are shown there too,
        # and their fields name problems by label
        self._linked: list[Form] = []
        self._problems: tuple[str, ...] = ()
        self._problems_at = -1  # the selected move the problems were placed for
        self._parent: Form | None = None  # the form this one is linked to
        editor.subscribe(lambda _e: self._changed())

    def bind(
        self,
        handle: Any,
        read: Read,
        write: Write | None,
        what: str,
        decorate: Decorate | None = None,
        per_move: bool = False,
        path: str | None = None,
    ) -> Any:
        """`what`: the field's schema path (logged); refusals name the widget's label (and the
        move, for a field of the selected move: `per_move`). `path`: the schema path the widget
        edits (a move's without its index), for naming problems by the widget's label."""
        self._bindings.append(Binding(handle, read, decorate))
        if path is not None:
            self._fields[path] = handle
        if write is not None:

            def changed(event: Any) -> None:
                # viser runs callbacks concurrently on its pool: reading the value under the
                # editor's lock makes the last callback to run apply the latest value.
                client = getattr(event, "client", None)
                with self.editor.lock:
                    value = handle.value
                    try:
                        self.editor.edit(
                            lambda d: write(d, self.editor.selected, value),
                            what=f"{getattr(handle, 'label', what)} = {value}",
                            client_id=getattr(client, "client_id", None),
                        )
                    except PresetError as e:
                        self.editor.refresh()  # put the last valid value back
                        err = refusal(e, self._label(handle, what, per_move))
                        if hasattr(handle, "refuse"):  # and say why under the field
                            handle.refuse(str(err))
                        raise err from None
                    if hasattr(handle, "refuse"):
                        handle.refuse("")

            handle.on_update(self.guard.wrap(changed, getattr(handle, "label", what)))
        self._refresh_one(self._bindings[-1], self.editor.preset, self.editor.selected)
        return handle

    def _changed(self) -> None:
        self.refresh()
        if self._problems and self.editor.selected != self._problems_at:
            self.show_problems(self._problems)  # a move's field shows the selected move's

    def handles(self) -> list[Any]:
        """The widgets this form binds."""
        return [b.handle for b in self._bindings]

    def link(self, other: Form) -> None:
        """Show problems in `other` too (a browser's own move panels), and name problems by
        its fields' labels."""
        with self.editor.lock:
            self._linked.append(other)
            other._parent = self
            other.show_problems(self._problems)

    def unlink(self, other: Form) -> None:
        with self.editor.lock:
            if other in self._linked:
                self._linked.remove(other)

    def _label(self, handle: Any, what: str, per_move: bool) -> str:
        label = str(getattr(handle, "label", "") or what)
        if per_move:
            label += f" (move {self.editor.preset.moves[self.editor.selected].name})"
        return label

    def bind_preset(
        self,
        handle: Any,
        path: Sequence[str],
        *,
        to_widget: Callable[[Any], Any] = _identity,
        from_widget: Callable[[Any], Any] = _identity,
    ) -> Any:
        """A preset-level field, e.g. ("redundancy", "mode")."""

        def write(d: dict[str, Any], _i: int, v: Any) -> None:
            set_path(d, path, from_widget(v))

        key = ".".join(path)
        return self.bind(handle, lambda p, _i: to_widget(get_path(p, path)), write, key, path=key)

    def bind_move(
        self,
        handle: Any,
        path: Sequence[str],
        *,
        to_widget: Callable[[Any], Any] = _identity,
        from_widget: Callable[[Any], Any] = _identity,
    ) -> Any:
        """A field of the selected move, e.g. ("tracking", "gain_per_s")."""

        def write(d: dict[str, Any], i: int, v: Any) -> None:
            set_path(d["moves"][i], path, from_widget(v))

        return self.bind(
            handle,
            lambda p, i: to_widget(get_path(p.moves[i], path)),
            write,
            "moves." + ".".join(path),
            per_move=True,
            path="moves." + ".".join(path),
        )

    # --- problems in the operator's words, next to their fields ------------------------------
    def _widgets_for(self, path: str) -> tuple[list[Any], int | None]:
        """The widgets that edit schema `path` (or a part of it) and the move index it names."""
        m = MOVE_PATH.match(path)
        index, key = (int(m[1]), "moves." + m[2]) if m else (None, path)
        best = max(
            (k for k in self._fields if key == k or key.startswith(k + ".")), key=len, default=None
        )
        if best is not None:
            return [self._fields[best]], index
        return [h for k, h in self._fields.items() if k.startswith(key + ".")], index

    def label_for(self, path: str) -> str:
        """`path` as the operator sees it: the label(s) of the widget(s) that edit it, and the
        move's name; the path itself when no widget edits it."""
        handles, index = self._widgets_for(path)
        for other in list(self._linked):  # a field of a browser's own move panels
            if handles:
                break
            handles, index = other._widgets_for(path)
        labels = [str(getattr(h, "label", "")) for h in handles if getattr(h, "label", "")]
        if not labels:
            return path if self._parent is None else self._parent.label_for(path)
        moves = self.editor.preset.moves
        where = f" (move {moves[index].name})" if index is not None and index < len(moves) else ""
        return " / ".join(labels) + where

    def in_words(self, problem: str) -> str:
        """A problem line with every schema path in it named by its label."""
        return SCHEMA_PATH.sub(lambda m: self.label_for(m[0]), problem)

    def show_problems(self, problems: Sequence[str]) -> None:
        """Put each problem under the widget it names (fields with a `problem` note), and take
        the notes of the fields no problem names any more away. A move's field shows the
        problems of the selected move only."""
        self._problems = tuple(problems)
        self._problems_at = self.editor.selected
        for other in list(self._linked):
            other.show_problems(problems)
        notes: dict[int, tuple[Any, list[str]]] = {}
        for h in self._fields.values():
            if hasattr(h, "problem"):
                notes[id(h)] = (h, [])
        selected = self.editor.selected
        for p in problems:
            m = FIELD_PATH.match(p)
            if m is None:
                continue
            handles, index = self._widgets_for(m[0][:-2])
            if index is not None and index != selected:
                continue
            for h in handles:
                if id(h) in notes:
                    notes[id(h)][1].append(self.in_words(FIELD_PATH.sub("", p, count=1)))
        for h, lines in notes.values():
            h.problem = "; ".join(lines)

    def refresh(self) -> None:
        with self.editor.lock:
            preset, selected = self.editor.preset, self.editor.selected
            for b in self._bindings:
                self._refresh_one(b, preset, selected)

    def _refresh_one(self, b: Binding, preset: Preset, selected: int) -> None:
        try:
            with self.guard.quiet():
                if b.decorate is not None:
                    b.decorate(b.handle, preset, selected)
                b.handle.value = b.read(preset, selected)
        except Exception:  # a display glitch must not stop the other widgets from refreshing
            log.exception("refreshing a widget failed")
