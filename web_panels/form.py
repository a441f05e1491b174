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


def refusal(e: PresetError, label: str) -> PresetError:
    """A refused edit as the operator reads it: the field's label, not its schema path."""
    lines = e.problems or [str(e)]
    return PresetError(f"{label}: " + "; ".join(FIELD_PATH.sub("", p, count=1) for p in lines))


class Form:
    def __init__(self, editor: PresetEditor, guard: Guard) -> None:
        self.editor = editor
        self.guard = guard
        self._bindings: list[Binding] = []
        editor.subscribe(lambda _e: self.refresh())

    def bind(
        self,
        handle: Any,
        read: Read,
        write: Write | None,
        what: str,
        decorate: Decorate | None = None,
        per_move: bool = False,
    ) -> Any:
        """`what`: the field's schema path (logged); refusals name the widget's label (and the
        move, for a field of the selected move: `per_move`)."""
        self._bindings.append(Binding(handle, read, decorate))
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
                        raise refusal(e, self._label(handle, what, per_move)) from None

            handle.on_update(self.guard.wrap(changed, getattr(handle, "label", what)))
        self._refresh_one(self._bindings[-1], self.editor.preset, self.editor.selected)
        return handle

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

        return self.bind(handle, lambda p, _i: to_widget(get_path(p, path)), write, ".".join(path))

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
        )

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
