"""`--set key=value` overrides on a preset, validated like the preset itself.

Keys are dotted paths into the preset: `cell.sensor_noise_n=0.5`, `redundancy.mode=single`.
Moves are addressed by name or index (`moves.track.gains.force_gain_per_s=6`, `moves.0.…`), or
all at once with `*` (`moves.*.gains.compliance_n_mm=2.5`). Values are TOML literals (`1.5`,
`true`, `"text"`, `[1, 2, 3]`); a bare word is taken as a string.
"""

from __future__ import annotations

import copy
import tomllib
from typing import Any

from task_library.schema import Preset
from task_library.storage import PresetError, validate


def parse_value(text: str) -> Any:
    """One TOML value. A bare word that is no TOML literal is a string; text that would parse as
    more than one value (a line break, then more TOML) is refused, never cut to its first line."""
    if "\n" in text or "\r" in text:
        raise PresetError(
            f"--set value {text[:40]!r}: a value is one line (got a line break); write a table "
            "as an inline TOML table or use one --set per key"
        )
    try:
        doc = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        return text
    if set(doc) != {"v"}:  # one line holds one key = value; kept as a guard, not a parser rule
        raise PresetError(f"--set value {text[:40]!r}: not a single TOML value")
    return doc["v"]


def _targets(node: Any, key: str, path: str) -> list[Any]:
    if isinstance(node, list):
        if key == "*":
            return list(node)
        if key.isdigit() and int(key) < len(node):
            return [node[int(key)]]
        named = [m for m in node if isinstance(m, dict) and m.get("name") == key]
        if named:
            return named
        names = [m.get("name") for m in node if isinstance(m, dict)]
        raise PresetError(f"--set {path}: no item {key!r}; use an index, '*' or one of {names}")
    if isinstance(node, dict):
        node.setdefault(key, {})
        return [node[key]]
    raise PresetError(f"--set {path}: {key!r} is inside a value, not a table")


def apply_overrides(preset: Preset, assignments: list[str]) -> Preset:
    data = apply_to_data(preset.model_dump(mode="json", exclude_none=True), assignments)
    return validate(data, source="preset with --set overrides")


def apply_to_data(data: dict[str, Any], assignments: list[str]) -> dict[str, Any]:
    """The assignments applied to a copy of plain data (for any schema; the caller validates)."""
    data = copy.deepcopy(data)
    for a in assignments:
        if "=" not in a:
            raise PresetError(f"--set {a!r}: expected key=value")
        key, raw = a.split("=", 1)
        parts = [p for p in key.strip().split(".") if p]
        if not parts:
            raise PresetError(f"--set {a!r}: empty key")
        nodes: list[Any] = [data]
        for p in parts[:-1]:
            nodes = [t for n in nodes for t in _targets(n, p, key)]
        for n in nodes:
            if not isinstance(n, dict):
                raise PresetError(f"--set {key}: {parts[-2]!r} is a value, not a table")
            n[parts[-1]] = parse_value(raw.strip())
    return data
