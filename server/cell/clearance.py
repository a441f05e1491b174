"""Clearances and unplanned contacts between the arms, the tool, the part and the table.

The arm geoms carry a contact margin (`scenes/cell_mjcf.py`), so MuJoCo's own collision detection
lists every pair of them closer than the margin as a contact with its signed distance `dist`
(inactive while dist > 0). One vectorised pass over that list per control period gives the
minimum clearance per kind of pair; any dist < 0 outside the one planned contact (tool tip ↔
workpiece) is a collision, named by its two bodies.
"""

from __future__ import annotations

import mujoco
import numba
import numpy as np

from scenes.cell_mjcf import PART_ARM_BIT, TABLE_BIT, TIP_BIT, TOOL_ARM_BIT, WORKPIECE_BIT
from server.cell.robot_cell import Collision

# geom classes
_NONE, _TIP, _TOOL_LINK, _TOOL, _PART_ARM, _TABLE, _WORKPIECE = range(7)
# the clearances reported, by the classes they pair (either order)
CLEARANCE_KINDS: dict[str, tuple[tuple[int, int], ...]] = {
    "tool_arm_to_part_arm": ((_TOOL_LINK, _PART_ARM), (_TOOL, _PART_ARM), (_TIP, _PART_ARM)),
    "tool_arm_to_workpiece": ((_TOOL_LINK, _WORKPIECE),),
    "tool_arm_to_table": ((_TOOL_LINK, _TABLE), (_TOOL, _TABLE), (_TIP, _TABLE)),
    # sensor housing, compliance carrier and stem: close to the part by design, reported apart
    "tool_to_workpiece": ((_TOOL, _WORKPIECE),),
    "part_arm_to_table": ((_PART_ARM, _TABLE),),
    "part_arm_to_workpiece": ((_PART_ARM, _WORKPIECE),),
}
KIND_NAMES = tuple(CLEARANCE_KINDS)
# an arm's clearance: to the other arm, the part and the table (the tool's own stem is apart)
ARM_KINDS = {
    "tool_arm": ("tool_arm_to_part_arm", "tool_arm_to_workpiece", "tool_arm_to_table"),
    "part_arm": ("tool_arm_to_part_arm", "part_arm_to_table", "part_arm_to_workpiece"),
}


def arm_clearances(per_kind: np.ndarray) -> tuple[float, float]:
    """(tool_arm, part_arm) clearance from a (K,) array in KIND_NAMES order (any unit)."""
    idx = {k: i for i, k in enumerate(KIND_NAMES)}
    return tuple(float(min(per_kind[idx[k]] for k in ARM_KINDS[a])) for a in ARM_KINDS)


@numba.njit(cache=True)
def scan_contacts(geom, dist, cls, kind, margin, now, least):
    """Per kind of pair the smallest `dist` of the contact list (capped at the margin) into
    `now`, and the smallest since the reset into `least`; returns the index of the deepest
    contact with dist < 0 between classified geoms (a collision), or −1. geom (ncon, 2), dist
    (ncon,): MuJoCo's contact list."""
    now[:] = margin
    hit, hit_dist = -1, 0.0
    for i in range(dist.shape[0]):
        k = kind[cls[geom[i, 0]], cls[geom[i, 1]]]
        if k < 0:
            continue
        if dist[i] < now[k]:
            now[k] = dist[i]
        if dist[i] < hit_dist:
            hit, hit_dist = i, dist[i]
    for k in range(now.shape[0]):
        least[k] = min(least[k], now[k])
    return hit


def _geom_classes(m: mujoco.MjModel) -> np.ndarray:
    cls = np.full(m.ngeom, _NONE, dtype=np.int64)
    for g in range(m.ngeom):
        ct = int(m.geom_contype[g])
        body = m.body(m.geom_bodyid[g]).name
        if ct == TIP_BIT:
            cls[g] = _TIP
        elif ct == TOOL_ARM_BIT:
            cls[g] = _TOOL_LINK if body.startswith("tool_arm/link") else _TOOL
        elif ct == PART_ARM_BIT:
            cls[g] = _PART_ARM
        elif ct == TABLE_BIT:
            cls[g] = _TABLE
        elif ct == WORKPIECE_BIT:
            cls[g] = _WORKPIECE
    return cls


class ClearanceMonitor:
    """Minimum clearance per pair kind since `reset`, and the first collision."""

    def __init__(self, m: mujoco.MjModel, *, margin_m: float) -> None:
        self.model = m
        self.margin_m = margin_m
        self.geom_class = _geom_classes(m)  # (ngeom,) the class of each geom
        self.pair_kind = np.full((7, 7), -1, dtype=np.int64)  # (class, class) → kind index
        for k, pairs in enumerate(CLEARANCE_KINDS.values()):
            for a, b in pairs:
                self.pair_kind[a, b] = self.pair_kind[b, a] = k
        # (K,) capped at the margin, edited in place, never replaced: the cell's compiled
        # period holds these very arrays (and its truth copies `now_m`)
        self.min_m = np.empty(len(KIND_NAMES))
        self.now_m = np.empty(len(KIND_NAMES))
        self.reset()

    def reset(self) -> None:
        self.min_m[:] = self.margin_m
        self.now_m[:] = self.margin_m
        self.collision: Collision | None = None

    def scan(self, d: mujoco.MjData) -> bool:
        """Update from the contact list; True when this scan found the first collision.

        One compiled pass over the list (`scan_contacts`)."""
        con = d.contact
        hit = scan_contacts(
            con.geom, con.dist, self.geom_class, self.pair_kind, self.margin_m, self.now_m,
            self.min_m,
        )  # fmt: skip
        return self.note_collision(d, hit)

    def note_collision(self, d: mujoco.MjData, hit: int) -> bool:
        """The scan's verdict (`scan_contacts`: the deepest collision's index in the contact list,
        or −1) taken; True when it is the first collision since the reset."""
        if hit < 0 or self.collision is not None:
            return False
        m = self.model
        ga, gb = (int(g) for g in d.contact.geom[hit])
        self.collision = Collision(
            m.body(m.geom_bodyid[ga]).name,
            m.body(m.geom_bodyid[gb]).name,
            m.geom(ga).name,
            m.geom(gb).name,
            float(d.time),
        )
        return True

    def minimum_mm(self) -> dict[str, float]:
        return {k: float(v) * 1e3 for k, v in zip(KIND_NAMES, self.min_m, strict=True)}

    def now_mm(self) -> dict[str, float]:
        return {k: float(v) * 1e3 for k, v in zip(KIND_NAMES, self.now_m, strict=True)}
