"""A number the operator types, committed as a whole: on Enter, or when they act elsewhere.

viser's number input sends every keystroke, and its formatter drops what it does not expect:
typing 1000 where the limit is 100 stored 1 on the way, "1e-3" stored 1, 1e9 stored 19. Here the
field is a text input inside its own (headerless) viser form: keystrokes are a *draft* only;
Enter submits the form and the whole string is parsed (`parse_number`: scientific notation
accepted, half-typed input such as "1e" or "-" refused), range-checked, then passed on. The
browser tells the server nothing when a field loses focus, so "leaving the field" is taken to be
the operator's next action that reaches the server: every guarded callback commits the pending
drafts first (`Guard.flush_drafts`), so a typed value is never silently left behind a Run.

A refused value leaves the stored value as it was and puts it back in the field; the message
names the field, what was typed and what is allowed.

viser's client sends all GUI messages through one latest-wins 50 ms throttle, so the submit of an
Enter pressed right after the last keystroke can reach the server before that keystroke's text
(or, within one 50 ms window, replace it). A submit that finds the text unchanged is therefore
held for SUBMIT_GRACE_S: a draft arriving in that time is committed as if Enter came after it.
When the keystroke was replaced, the field is refreshed to the stored value — visible, never
silent — and the operator presses Enter again.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from web_panels.guard import Guard

SUBMIT_GRACE_S = 0.5


class NumberInputError(ValueError):
    """A typed number was refused; the message names the field and what is allowed."""


def parse_number(
    text: str,
    label: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    integer: bool = False,
) -> float:
    """The whole of `text` as a finite number within [lo, hi], or NumberInputError."""
    s = str(text).strip().replace("\u2212", "-")  # a typographic minus pasted from a document
    allowed = _allowed(lo, hi, integer)
    if not s:
        raise NumberInputError(f"{label}: the field is empty — type a number; {allowed}")
    try:
        v = float(s)
    except ValueError:
        raise NumberInputError(
            f"{label}: {text!r} is not a number (type digits, an optional sign, '.', and an "
            f"exponent such as 1e-3); {allowed}"
        ) from None
    if not math.isfinite(v):
        raise NumberInputError(f"{label}: {text!r} is not a finite number; {allowed}")
    if integer and v != round(v):
        raise NumberInputError(f"{label}: {text!r} is not a whole number; {allowed}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise NumberInputError(f"{label}: {text!r} is out of range; {allowed}")
    return float(round(v)) if integer else v


def _allowed(lo: float | None, hi: float | None, integer: bool) -> str:
    kind = "a whole number" if integer else "a number"
    if lo is not None and hi is not None:
        return f"allowed: {kind} from {lo:g} to {hi:g}"
    if lo is not None:
        return f"allowed: {kind} ≥ {lo:g}"
    if hi is not None:
        return f"allowed: {kind} ≤ {hi:g}"
    return f"allowed: {kind}"


def format_number(v: float) -> str:
    """Shortest text that reads back as v (1e-3 stays 0.001, 1e9 stays 1e+09)."""
    return repr(float(v)) if not float(v).is_integer() or abs(v) >= 1e16 else f"{v:.1f}"


@dataclass(frozen=True)
class Commit:
    """What `on_update` callbacks receive (the shape of a viser event where they need it)."""

    target: NumberField
    client: Any


class NumberField:
    """Duck-types the viser handle attributes the panels use: value, label, visible,
    disabled, on_update (called on commit only)."""

    def __init__(
        self,
        gui: Any,
        guard: Guard,
        label: str,
        value: float,
        *,
        lo: float | None = None,
        hi: float | None = None,
        integer: bool = False,
        hint: str | None = None,
    ) -> None:
        self.guard = guard
        self._label = label
        self.lo, self.hi, self.integer = lo, hi, integer
        self._value = self._coerce(value)
        self._lock = threading.Lock()
        self._callbacks: list[Callable[[Any], None]] = []
        self._client: Any = None
        self._submit_until = 0.0  # a submit is waiting for its keystroke (see module docstring)
        self._commit_late = guard.wrap(lambda _e: self.commit(), label)
        self._form = gui.add_form(None)
        with self._form:
            self._text = gui.add_text(label, self._format(self._value), hint=hint)
            # what is wrong with this field, under it: the last refusal of a typed value (until
            # a value is accepted) and the check before Run's problems naming it (`problem`)
            self._note = gui.add_markdown("", visible=False)
        self._refused = ""
        self._problem = ""
        self._text.on_update(self._on_draft)  # not guarded: a draft must not flush itself
        # the field's own Enter commits its own draft: flushed first, as by any other action,
        # the submit would find the text committed, take itself for an Enter ahead of its keys
        # and commit the next keystrokes typed within SUBMIT_GRACE_S (seen: "7" Enter, then
        # "6.5" typed 0.4 s later was committed at once)
        self._form.on_submit(guard.wrap(self._on_submit, label, own_draft=self))

    # --- notes under the field ---------------------------------------------------------------
    @property
    def note(self) -> str:
        """What the field's note says now ('' when it is hidden)."""
        return self._note.content if self._note.visible else ""

    @property
    def problem(self) -> str:
        return self._problem

    @problem.setter
    def problem(self, text: str) -> None:
        """The check before Run's problem with this field ('' when none)."""
        if text != self._problem:
            self._problem = text
            self._show_note()

    def refuse(self, text: str) -> None:
        """Say under the field why its typed value was refused ('' once one is accepted)."""
        self._set_refused(text)

    def _set_refused(self, text: str) -> None:
        if text != self._refused:
            self._refused = text
            self._show_note()

    def _show_note(self) -> None:
        lines = [f"⚠ {t}" for t in (self._refused, self._problem) if t]
        text = "  \n".join(lines)
        if self._note.content != text:
            self._note.content = text
        if self._note.visible != bool(lines):
            self._note.visible = bool(lines)

    # --- the handle interface --------------------------------------------------------------
    # --- what the field holds (a subclass may hold something else, e.g. three numbers) ----
    def _coerce(self, v: Any) -> Any:
        return float(v)

    def _format(self, v: Any) -> str:
        return str(int(v)) if self.integer else format_number(v)

    def _parse(self, text: str) -> Any:
        return parse_number(text, self._label, lo=self.lo, hi=self.hi, integer=self.integer)

    @property
    def value(self) -> Any:
        return int(self._value) if self.integer else self._value

    @value.setter
    def value(self, v: Any) -> None:
        """Set by the workbench (a refresh). A draft stays while the value it would replace
        stands; a new value replaces it, and the browser that typed it is told (the task
        changed under its fingers: from another browser, an undo, a load)."""
        with self._lock:
            new = self._coerce(v)
            if new == self._value:
                # a refresh of another field: what is being typed here stays — a draft, or keys
                # whose event is still on its way (rewriting the text then would eat them)
                return
            drafted = self.guard.has_draft(self)
            typed, typer = self._text.value, self._client
            self._value = new
            self.guard.discard_draft(self)
            with self.guard.quiet():
                self._text.value = self._format(self._value)
        if drafted and typer is not None and typed != self._format(new):
            self.guard.notify(
                self._label,
                f"what you were typing ({typed!r}) was replaced: the task changed elsewhere and "
                f"this field now holds {self._format(new)}. Type it again if you still want it.",
                client=typer,
                color="yellow",
                seconds=15.0,
            )

    @property
    def typer_id(self) -> int | None:
        """The browser whose typing the pending draft is (None: no draft or unknown)."""
        return getattr(self._client, "client_id", None) if self.dirty else None

    @property
    def label(self) -> str:
        return self._label

    @label.setter
    def label(self, text: str) -> None:
        self._label = text
        self._text.label = text

    @property
    def visible(self) -> bool:
        return self._form.visible

    @visible.setter
    def visible(self, v: bool) -> None:
        self._form.visible = v

    @property
    def disabled(self) -> bool:
        return self._text.disabled

    @disabled.setter
    def disabled(self, v: bool) -> None:
        self._text.disabled = v

    @property
    def text(self) -> str:
        """What the field shows now (a draft while one is pending)."""
        return self._text.value

    @property
    def dirty(self) -> bool:
        return self.guard.has_draft(self)

    def on_update(self, fn: Callable[[Any], None]) -> Callable[[Any], None]:
        self._callbacks.append(fn)
        return fn

    # --- drafts and commits ----------------------------------------------------------------
    def _on_draft(self, event: Any) -> None:
        if self.guard.is_quiet:
            return
        self._client = getattr(event, "client", None)
        if self._text.value != self._format(self._value):
            self.guard.add_draft(self)
            if time.monotonic() < self._submit_until:  # its Enter came first
                self._submit_until = 0.0
                self._commit_late(event)
        else:
            self.guard.discard_draft(self)

    def _on_submit(self, event: Any) -> None:
        submitter = getattr(event, "client", None)
        typer = self.typer_id
        if typer is not None and submitter is not None and submitter.client_id != typer:
            # the text came from another browser's keys (the field is shared): never commit a
            # value this operator did not type
            text = self._text.value
            with self._lock:
                self.guard.discard_draft(self)
                with self.guard.quiet():
                    self._text.value = self._format(self._value)
            raise NumberInputError(
                f"{self._label}: {text!r} was typed in another browser, not here; nothing was "
                f"committed and the field holds {self._format(self._value)} again — type your "
                "value and press Enter"
            )
        self._client = submitter or self._client
        if self._text.value == self._format(self._value) and not self.dirty:
            self._submit_until = time.monotonic() + SUBMIT_GRACE_S
            return
        self.commit()

    def commit(self) -> None:
        """Parse the draft and pass it on; a refusal restores the stored value and raises."""
        with self._lock:
            self.guard.discard_draft(self)
            text = self._text.value
            if text == self._format(self._value):
                return
            try:
                v = self._parse(text)
            except NumberInputError as e:
                with self.guard.quiet():
                    self._text.value = self._format(self._value)
                self._set_refused(str(e))
                raise
            old = self._value
            self._value = v
            if text != self._format(v):  # shown as the field shows its values ("7" → "7.0")
                with self.guard.quiet():
                    self._text.value = self._format(v)
        self._set_refused("")  # parsed: the last refusal no longer stands (unless the edit's)
        event = Commit(self, self._client)
        try:
            for fn in self._callbacks:
                fn(event)
        except Exception as e:
            with self._lock:
                if self._value == v:  # nobody refreshed it meanwhile: put the old value back
                    self._value = old
                    with self.guard.quiet():
                        self._text.value = self._format(old)
            self._set_refused(str(e))
            raise


class Vec3Field(NumberField):
    """Three numbers typed as "x, y, z" (commas or spaces), each parsed as `parse_number`."""

    def _coerce(self, v: Any) -> tuple[float, float, float]:
        a, b, c = (float(x) for x in v)
        return (a, b, c)

    def _format(self, v: Any) -> str:
        return ", ".join(f"{float(x):.6g}" for x in v)

    def _parse(self, text: str) -> tuple[float, float, float]:
        parts = [p for p in str(text).replace(",", " ").split() if p]
        if len(parts) != 3:
            raise NumberInputError(
                f"{self._label}: {text!r} is not three numbers; type them as x, y, z"
            )
        a, b, c = (parse_number(p, self._label, lo=self.lo, hi=self.hi) for p in parts)
        return (a, b, c)
