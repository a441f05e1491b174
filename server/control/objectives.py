"""Secondary objectives for the null space, and the arm-condition figures they act on.

For a 6R arm with a spherical wrist (both arms here) the Jacobian determinant factorises exactly:

    |det J| = a2·L · |sin q5| · |sin(q3 + β)| · r,     β = atan2(d4, a3), L = hypot(d4, a3)

— wrist (A4 ∥ A6), elbow (arm stretched) and shoulder (wrist centre on axis A1, r its distance
from that axis). `tests/test_control_math.py` checks the identity. So the manipulability
sqrt(det(J Jᵀ)) = |det J| needs no SVD, and the gradient of −log(manipulability) is the sum of the
three singularity gradients, all closed form: no finite differences in the control tick.

Every objective is a potential H(q) ≥ 0; the null-space velocity is z = −Σ kᵢ ∇Hᵢ.
Joint limits use a barrier that is zero in the middle 70 % of each range: a quadratic mid-range
potential would pull A5 towards 0, which is the wrist singularity.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from scenes.arms import ArmSpec

_EPS2 = 1e-4  # keeps the log barriers finite exactly at a singularity
_BARRIER_START = 0.7  # fraction of the half-range where the joint-limit barrier starts
# the objectives, in the order of their gains (`task_library.schema.ObjectivesSpec`)
OBJECTIVES = ("joint_limits", "posture", "shoulder", "elbow", "wrist", "manipulability")


class ArmCondition(NamedTuple):
    """How far one arm is from trouble (all dimensionless except r_m)."""

    wrist: float  # |sin q5|
    elbow: float  # |sin(q3 + β)|
    shoulder_m: float  # distance of the wrist centre from axis A1 [m]
    manipulability: float  # |det J| of the flange Jacobian [m³]
    min_joint_margin: float  # smallest distance to a limit as a fraction of the range


class ArmObjectives:
    """Closed-form condition figures and objective gradients for one arm."""

    def __init__(self, arm: ArmSpec) -> None:
        self.beta = float(np.arctan2(arm.d4, arm.a3))
        self.det_scale = float(arm.a2 * np.hypot(arm.d4, arm.a3))
        self.lower = arm.lower_rad
        self.upper = arm.upper_rad
        self.mid = (self.lower + self.upper) / 2
        self.half = (self.upper - self.lower) / 2

    def condition(
        self, q3: float, q5: float, wc_xy: tuple[float, float], margin: float
    ) -> ArmCondition:
        """From A3, A5 [rad], the wrist centre's (x, y) in the arm base [m] and the arm's smallest
        joint margin (computed by the caller for all joints at once)."""
        s5, e, r, det = condition_figures(q3, q5, wc_xy[0], wc_xy[1], self.beta, self.det_scale)
        return ArmCondition(s5, e, r, det, margin)

    def gradients(
        self,
        q: np.ndarray,
        wc_in_base_m: np.ndarray,
        J_wc_base: np.ndarray,
        q_posture: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """∇H (6,) for each objective. J_wc_base: (3, 6) wrist-centre position Jacobian, base axes."""
        out = {}
        for i, name in enumerate(OBJECTIVES):
            gains = np.zeros(len(OBJECTIVES))
            gains[i] = 1.0
            out[name] = self.weighted_gradient(q, wc_in_base_m, J_wc_base, q_posture, gains)
        return out

    def weighted_gradient(
        self,
        q: np.ndarray,
        wc_in_base_m: np.ndarray,
        J_wc_base: np.ndarray,
        q_posture: np.ndarray | None,
        gains: np.ndarray,
    ) -> np.ndarray:
        """(6,) Σ kᵢ ∇Hᵢ; gains (6,): kᵢ in `OBJECTIVES` order (0: off). q_posture None: the
        posture objective pulls nowhere."""
        out = np.empty(6)
        weighted_gradient_into(
            np.asarray(q, dtype=float), np.asarray(wc_in_base_m, dtype=float),
            np.asarray(J_wc_base, dtype=float), _NO_POSTURE if q_posture is None else q_posture,
            self.mid, self.half, self.beta, gains, out,
        )  # fmt: skip
        return out


_NO_POSTURE = np.full(6, np.nan)


@numba.njit(cache=True)
def condition_figures(q3, q5, x, y, beta, det_scale):
    """(|sin q5|, |sin(q3 + β)|, r = hypot(x, y), |det J| = det_scale · the three): the wrist,
    elbow and shoulder figures from A3, A5 and the wrist centre's (x, y) in the arm's base."""
    s5 = abs(math.sin(q5))
    e = abs(math.sin(q3 + beta))
    r = math.hypot(x, y)
    return s5, e, r, det_scale * s5 * e * r  # (NaN: no posture reference)


@numba.njit(cache=True)
def weighted_gradient_into(q, wc, J_wc, q_ref, mid, half, beta, gains, out):
    """out (6,) = Σ kᵢ ∇Hᵢ over the objectives with kᵢ ≠ 0, in `OBJECTIVES` order. wc (3,) the
    wrist centre and J_wc (3, 6) its position Jacobian, both in the arm's base axes; q_ref (6,)
    the posture reference (NaN: none)."""
    k_limits, k_posture, k_shoulder, k_elbow, k_wrist, k_manip = gains
    for i in range(6):
        out[i] = 0.0
    if k_limits != 0.0:
        # H = Σ a³/3, a = (|u| − 0.7)/0.3 beyond 70 % of the half-range: zero in the middle, C²
        # where it starts, steepening towards the limit
        for i in range(6):
            u = (q[i] - mid[i]) / half[i]
            a = (abs(u) - _BARRIER_START) / (1.0 - _BARRIER_START)
            if a > 0.0:
                out[i] += k_limits * math.copysign(a * a / ((1.0 - _BARRIER_START) * half[i]), u)
    if k_posture != 0.0 and not math.isnan(q_ref[0]):
        # H = ½ Σ (q − q_ref)² over A1, A2, A3, A5; A4 and A6 (±350°) may wind freely
        for i in (0, 1, 2, 4):
            out[i] += k_posture * (q[i] - q_ref[i])
    # the three singularity potentials (manipulability: −log |det J| is their sum)
    # shoulder: H = −½ log(r² + ε): ∇H = −(x ∇x + y ∇y) / (r² + ε)
    x, y = wc[0], wc[1]
    c = -1.0 / (x * x + y * y + _EPS2)
    se, ce = math.sin(q[2] + beta), math.cos(q[2] + beta)
    g_elbow = -se * ce / (se * se + _EPS2)  # H = −½ log(sin²(q3 + β) + ε), on A3
    s5, c5 = math.sin(q[4]), math.cos(q[4])
    g_wrist = -s5 * c5 / (s5 * s5 + _EPS2)  # H = −½ log(sin² q5 + ε), on A5
    for i in range(6):
        g_shoulder = c * (x * J_wc[0, i] + y * J_wc[1, i])
        if k_shoulder != 0.0:
            out[i] += k_shoulder * g_shoulder
        g_e = g_elbow if i == 2 else 0.0
        g_w = g_wrist if i == 4 else 0.0
        if k_elbow != 0.0:
            out[i] += k_elbow * g_e
        if k_wrist != 0.0:
            out[i] += k_wrist * g_w
        if k_manip != 0.0:
            out[i] += k_manip * (g_w + g_e + g_shoulder)
