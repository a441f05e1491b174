"""The cell's geometry as plain data: what a viewer draws, without importing MuJoCo."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["GeomInfo"]


@dataclass(frozen=True)
class GeomInfo:
    """A geom in its body's frame. kind: sphere, capsule, cylinder, box, plane or mesh; size is
    MuJoCo's (radius / half-lengths); mesh vertices and faces in the geom frame."""

    name: str
    body: str
    kind: str
    size: np.ndarray
    pos: np.ndarray
    quat_wxyz: np.ndarray
    rgba: np.ndarray
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None
