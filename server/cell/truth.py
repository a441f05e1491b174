"""Simulation ground truth of one control period, in one buffer (metrics and drawing only, never
fed to the controller).

The cell writes it in one compiled pass (`truth_into`); `Truth` reads it by name, and telemetry
copies it into its row whole. MuJoCo-free, so that telemetry and the views can name its fields.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

# the layout, the start of each block: the actual tool point (compliance deflection included),
# world [m]; the workpiece's 4 × 4 pose (row-major); the tip touching the workpiece (1.0); the
# tip's force on it: magnitude [N], world axes; the compliance's slide positions, sensor frame
# [m]; the cutting force on the tool, world axes (period mean); the clearance per kind of pair
# (`clearance.KIND_NAMES`, ≤ the margin) [m], to the end
TOOL_POINT, T_WORKPIECE, CONTACT, FORCE_N, FORCE_WORLD, DEFLECTION, CUTTING, CLEARANCE = (
    0, 3, 19, 20, 21, 24, 27, 30
)  # fmt: skip
# the kinds of pair whose clearance is scanned (`clearance.KIND_NAMES`, which imports MuJoCo; a
# test holds the two equal), and the whole buffer's width
N_CLEARANCE_KINDS = 6
WIDTH = CLEARANCE + N_CLEARANCE_KINDS


class Truth(NamedTuple):
    values: np.ndarray  # (CLEARANCE + K,) the period's truth, laid out as above

    tool_point_world_m = property(lambda self: self.values[TOOL_POINT : TOOL_POINT + 3])
    T_world_workpiece = property(lambda self: self.values[T_WORKPIECE:CONTACT].reshape(4, 4))
    contact = property(lambda self: bool(self.values[CONTACT]))
    contact_force_n = property(lambda self: float(self.values[FORCE_N]))
    contact_force_world_n = property(lambda self: self.values[FORCE_WORLD:DEFLECTION])
    compliance_deflection_m = property(lambda self: self.values[DEFLECTION:CUTTING])
    cutting_force_world_n = property(lambda self: self.values[CUTTING:CLEARANCE])
    clearance_m = property(lambda self: self.values[CLEARANCE:])


@numba.njit(cache=True)
def truth_into(out, tip, wp_R, wp_p, contact, force, qpos, compliance_qadr, cut, clearance):
    """out: the layout above from the tool point (3), the workpiece's rotation and position, the
    contact flag, the contact force (3), the joint positions with the compliance's addresses, the
    cutting force (3) and the clearances (K)."""
    out[TOOL_POINT : TOOL_POINT + 3] = tip
    T = out[T_WORKPIECE:CONTACT]
    for r in range(3):
        for c in range(3):
            T[4 * r + c] = wp_R[r, c]
        T[4 * r + 3] = wp_p[r]
    T[12:16] = (0.0, 0.0, 0.0, 1.0)
    out[CONTACT] = 1.0 if contact else 0.0
    out[FORCE_N] = math.sqrt(force[0] * force[0] + force[1] * force[1] + force[2] * force[2])
    out[FORCE_WORLD:DEFLECTION] = force
    for i in range(3):
        out[DEFLECTION + i] = qpos[compliance_qadr[i]]
    out[CUTTING:CLEARANCE] = cut
    out[CLEARANCE:] = clearance
