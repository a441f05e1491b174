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
from collections.abc import Callable
from typing import ClassVar, NamedTuple

import numpy as np

from scenes.arms import ArmSpec

_EPS2 = 1e-4  # keeps the log barriers finite exactly at a singularity
_BARRIER_START = 0.7  # fraction of the half-range where the joint-limit barrier starts
_POSTURE_MASK = (1.0, 1.0, 1.0, 0.0, 1.0, 0.0)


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
        self._mid, self._half = self.mid.tolist(), self.half.tolist()

    def condition(
        self, q3: float, q5: float, wc_xy: tuple[float, float], margin: float
    ) -> ArmCondition:
        """From A3, A5 [rad], the wrist centre's (x, y) in the arm base [m] and the arm's smallest
        joint margin (computed by the caller for all joints at once)."""
        s5 = abs(math.sin(q5))
        e = abs(math.sin(q3 + self.beta))
        r = math.hypot(wc_xy[0], wc_xy[1])
        return ArmCondition(s5, e, r, self.det_scale * s5 * e * r, margin)

    # Each ∇H as 6 plain floats: on 6-vectors a Python float op costs ~0.05 µs, a numpy call
    # ~1 µs, and the null space is recomputed in the control tick.
    def _g_wrist(self, q: list[float], _ctx) -> list[float]:
        s5, c5 = math.sin(q[4]), math.cos(q[4])
        return [0.0, 0.0, 0.0, 0.0, -s5 * c5 / (s5 * s5 + _EPS2), 0.0]  # H = −½ log(sin² q5 + ε)

    def _g_elbow(self, q: list[float], _ctx) -> list[float]:
        se, ce = math.sin(q[2] + self.beta), math.cos(q[2] + self.beta)
        return [0.0, 0.0, -se * ce / (se * se + _EPS2), 0.0, 0.0, 0.0]

    def _g_shoulder(self, _q, ctx) -> list[float]:
        # H = −½ log(r² + ε): ∇H = −(x ∇x + y ∇y) / (r² + ε)
        (x, y), (jx, jy), _ = ctx
        c = -1.0 / (x * x + y * y + _EPS2)
        return [c * (x * a + y * b) for a, b in zip(jx, jy, strict=True)]

    def _g_joint_limits(self, q: list[float], _ctx) -> list[float]:
        # H = Σ a³/3, a = (|u| − 0.7)/0.3 beyond 70 % of the half-range: zero in the middle, C²
        # where it starts, steepening towards the limit
        out = []
        for qi, mid, half in zip(q, self._mid, self._half, strict=True):
            u = (qi - mid) / half
            a = (abs(u) - _BARRIER_START) / (1.0 - _BARRIER_START)
            out.append(math.copysign(a * a / ((1.0 - _BARRIER_START) * half), u) if a > 0 else 0.0)
        return out

    def _g_posture(self, q: list[float], ctx) -> list[float]:
        # H = ½ Σ (q − q_ref)² over A1, A2, A3, A5; A4 and A6 (±350°) may wind freely
        q_ref = ctx[2]
        if q_ref is None:
            return [0.0] * 6
        return [(a - b) * m for a, b, m in zip(q, q_ref, _POSTURE_MASK, strict=True)]

    def _g_manipulability(self, q: list[float], ctx) -> list[float]:
        # −log |det J| = the three singularity potentials together
        w, e, sh = self._g_wrist(q, ctx), self._g_elbow(q, ctx), self._g_shoulder(q, ctx)
        return [a + b + c for a, b, c in zip(w, e, sh, strict=True)]

    _GRADIENTS: ClassVar[dict[str, Callable]] = {
        "joint_limits": _g_joint_limits,
        "posture": _g_posture,
        "wrist": _g_wrist,
        "elbow": _g_elbow,
        "shoulder": _g_shoulder,
        "manipulability": _g_manipulability,
    }

    @staticmethod
    def _context(wc_in_base_m, J_wc_base, q_posture):
        x, y = np.asarray(wc_in_base_m, dtype=float)[:2].tolist()
        return (
            (x, y),
            tuple(np.asarray(J_wc_base)[:2].tolist()),
            q_posture
            if q_posture is None or isinstance(q_posture, list)
            else np.asarray(q_posture, dtype=float).tolist(),
        )

    def gradients(
        self,
        q: np.ndarray,
        wc_in_base_m: np.ndarray,
        J_wc_base: np.ndarray,
        q_posture: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """∇H (6,) for each objective. J_wc_base: (3, 6) wrist-centre position Jacobian, base axes."""
        ctx = self._context(wc_in_base_m, J_wc_base, q_posture)
        ql = list(map(float, q))
        return {name: np.array(g(self, ql, ctx)) for name, g in self._GRADIENTS.items()}

    def weighted_gradient(
        self,
        q: list[float],
        wc_in_base_m: np.ndarray,
        J_wc_base: np.ndarray,
        q_posture: np.ndarray | None,
        gains: dict[str, float],
    ) -> list[float]:
        """Σ kᵢ ∇Hᵢ over the objectives in `gains` (name → k, the ones switched on)."""
        ctx = self._context(wc_in_base_m, J_wc_base, q_posture)
        total = [0.0] * 6
        for name, k in gains.items():
            for i, gi in enumerate(self._GRADIENTS[name](self, q, ctx)):
                if gi:  # most gradients are sparse (wrist: A5 only; limits: mostly 0)
                    total[i] += k * gi
        return total
