"""`--vary KEY=SPEC`: what one swept parameter takes.

SPEC is one of
- a list `0.05,0.1,0.2` (TOML literals; brackets keep their commas: `[0,1,0],[0,2,0]`),
- a range with a count `0.05:0.3:6` (6 evenly spaced values, both ends included),
- a distribution for random samples: `normal:MEAN:STD` or `uniform:LOW:HIGH`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from task_library.overrides import parse_value
from task_library.storage import PresetError

MAX_VALUES = 1000
SPEC_HELP = "a list 'a,b,c', a range 'LOW:HIGH:COUNT', 'normal:MEAN:STD' or 'uniform:LOW:HIGH'"


class SweepError(PresetError):
    """Bad sweep or tuning input; the message names the option, the key and what is allowed."""


@dataclass(frozen=True)
class Axis:
    """One swept key. `values` for lists and ranges; `dist` = (kind, a, b) for distributions."""

    key: str
    kind: Literal["list", "range", "normal", "uniform"]
    values: tuple[Any, ...] = ()
    dist: tuple[float, float] = (0.0, 0.0)

    @property
    def random(self) -> bool:
        return self.kind in ("normal", "uniform")

    def sample(self, rng: np.random.Generator) -> Any:
        """One draw: from the distribution, or one of the listed values with equal chance."""
        if self.kind == "normal":
            return float(rng.normal(*self.dist))
        if self.kind == "uniform":
            return float(rng.uniform(*self.dist))
        return self.values[int(rng.integers(len(self.values)))]


def _split_list(text: str) -> list[str]:
    items, depth, cur = [], 0, ""
    for ch in text:
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            items.append(cur)
            cur = ""
        else:
            cur += ch
    return [*items, cur]


def _number(text: str, what: str, option: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise SweepError(f"{option}: {what} {text!r} is not a number ({SPEC_HELP})") from None
    if not math.isfinite(x):
        raise SweepError(f"{option}: {what} must be a finite number, got {text!r}")
    return x


def _check_value(v: Any, option: str) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        raise SweepError(f"{option}: values must be finite numbers, got {v!r}")
    return v


def parse_axis(text: str, *, option: str = "--vary") -> Axis:
    """`KEY=SPEC` → Axis; a SweepError names the option, the key and the allowed forms."""
    if "=" not in text:
        raise SweepError(f"{option} {text!r}: expected KEY=SPEC with SPEC {SPEC_HELP}")
    key, spec = (s.strip() for s in text.split("=", 1))
    where = f"{option} {key}"
    if not key or any(not p for p in key.split(".")):
        raise SweepError(f"{option} {text!r}: empty key or key part")
    if not spec:
        raise SweepError(f"{where}: empty SPEC; give {SPEC_HELP}")
    head, _, rest = spec.partition(":")
    if head in ("normal", "uniform"):
        parts = rest.split(":")
        if len(parts) != 2:
            raise SweepError(f"{where}: {head} takes two numbers ({head}:A:B), got {spec!r}")
        a, b = (_number(p, f"{head} parameter", where) for p in parts)
        if head == "normal" and b < 0:
            raise SweepError(f"{where}: normal's standard deviation must be ≥ 0, got {b}")
        if head == "uniform" and not a < b:
            raise SweepError(f"{where}: uniform needs LOW < HIGH, got {a} and {b}")
        return Axis(key, head, dist=(a, b))  # type: ignore[arg-type]
    if ":" in spec and not spec.lstrip().startswith(("[", "{", '"', "'")):
        parts = spec.split(":")
        if len(parts) != 3:
            raise SweepError(f"{where}: a range is LOW:HIGH:COUNT, got {spec!r} ({SPEC_HELP})")
        lo, hi = (_number(p, "range end", where) for p in parts[:2])
        try:
            count = int(parts[2])
        except ValueError:
            raise SweepError(f"{where}: range COUNT must be an integer, got {parts[2]!r}") from None
        if not 2 <= count <= MAX_VALUES:
            raise SweepError(f"{where}: range COUNT must be 2…{MAX_VALUES}, got {count}")
        values = tuple(float(f"{v:.12g}") for v in np.linspace(lo, hi, count))
        return Axis(key, "range", values=values)
    items = _split_list(spec)
    if any(not s.strip() for s in items):
        raise SweepError(f"{where}: empty item in the list {spec!r}")
    if len(items) > MAX_VALUES:
        raise SweepError(f"{where}: at most {MAX_VALUES} values, got {len(items)}")
    values = tuple(_check_value(parse_value(s.strip()), where) for s in items)
    return Axis(key, "list", values=values)


def parse_axes(texts: list[str], *, option: str = "--vary") -> list[Axis]:
    axes = [parse_axis(t, option=option) for t in texts]
    seen: set[str] = set()
    for a in axes:
        if a.key in seen:
            raise SweepError(f"{option} {a.key}: given twice; one SPEC per key")
        seen.add(a.key)
    return axes


def format_value(v: Any) -> str:
    """A value as a `--set` literal that parses back to the same value."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)  # the shortest text that reads back as the same float (TOML reads it)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(format_value(x) for x in v) + "]"
    raise SweepError(f"cannot write {v!r} as a --set value")
