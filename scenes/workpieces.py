"""The registry of built-in workpieces: every generator by name, checked and built by name.

The generators live in `scenes.generators` (the parametric parts) and `scenes.families` (the
generality suite's seeded families); what they are built with in `scenes.generator_kit`, the
collision helpers in `scenes.collision`. The errors are `scenes.workpiece`'s, named here too
because callers that build by name catch them.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

from scenes.families import FAMILIES, ON_SIDE, OPEN_WALLS, WITH_HOLES
from scenes.generator_kit import run_checks_only
from scenes.generators import GENERATORS
from scenes.workpiece import UnknownWorkpieceError, Workpiece, WorkpieceError

__all__ = [
    "WORKPIECES",
    "UnknownWorkpieceError",
    "WorkpieceError",
    "build_workpiece",
    "check_params",
]

WORKPIECES: dict[str, Callable[..., Workpiece]] = {
    **GENERATORS,
    **FAMILIES,
    **OPEN_WALLS,
    **WITH_HOLES,
    **ON_SIDE,
}


def check_params(name: str, params: dict[str, Any]) -> None:
    """Check `params` for the built-in workpiece `name` without building it (milliseconds): the
    same errors `build_workpiece` would raise for them."""
    generator = _generator(name)
    _bind(name, generator, params)
    run_checks_only(name, generator, params)


def _generator(name: str) -> Callable[..., Workpiece]:
    try:
        return WORKPIECES[name]
    except KeyError:
        raise UnknownWorkpieceError(
            f"unknown workpiece {name!r}; valid names: {', '.join(sorted(WORKPIECES))}"
        ) from None


def _bind(name: str, generator: Callable[..., Workpiece], params: dict[str, Any]) -> None:
    signature = inspect.signature(generator)
    try:
        signature.bind(**params)
    except TypeError as exc:
        raise WorkpieceError(
            f"{name}: {exc}; accepted parameters: {', '.join(signature.parameters)}"
        ) from None


def build_workpiece(name: str, **params: Any) -> Workpiece:
    """Build the built-in workpiece `name` with `params` overriding its defaults.

    Raises UnknownWorkpieceError (listing the valid names) for an unknown name, and WorkpieceError
    for parameters the generator does not take or rejects.
    """
    generator = _generator(name)
    _bind(name, generator, params)
    return generator(**params)
