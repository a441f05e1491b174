"""Redundancy resolution: weighted damped least squares plus a null-space term.

    q̇ = J_W⁺ t + (I − J_W⁺ J) z,     J_W⁺ = W⁻¹ Jᵀ (J W⁻¹ Jᵀ + λ² I)⁻¹

W = diag(w) weighs each joint's motion (per-arm weights give the motion share: the heavier arm
moves less). λ is zero away from singularities and rises smoothly as the smallest singular value
of J W^-½ falls below a threshold (Nakamura & Hanafusa / Chiaverini): damping costs task
accuracy, so it is only paid where it buys robustness.

σ_min² is the smallest eigenvalue of the 6×6 A = J W⁻¹ Jᵀ (LAPACK dsyevd), and the solution a
Cholesky solve with A (dposv). LAPACK is called through scipy directly: numpy.linalg's wrappers
cost 5–11 µs per 6×6 call on the CI machine against 1–2.5 µs here, in a 50 µs tick budget.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dposv as _dposv
from scipy.linalg.lapack import dsyevd as _dsyevd


class Resolution(NamedTuple):
    qd: np.ndarray  # (n,) joint velocities [rad/s]
    damping: float  # λ used
    sigma_min: float  # smallest singular value of J W^-½
    task_residual: float  # ‖J q̇ − t‖, nonzero only when damped (or saturated later)


def resolve(
    J: np.ndarray,
    t: np.ndarray,
    w_inv: np.ndarray | None,
    *,
    z: np.ndarray | None = None,
    damping_max: float = 0.05,
    sigma_threshold: float = 0.05,
) -> Resolution:
    """J (6, n), t (6,), w_inv (n,) inverse joint weights (None: all 1), z (n,) null-space
    velocity."""
    JWi = J if w_inv is None else J * w_inv  # (6, n): J W⁻¹
    A = JWi.dot(J.T)  # (6, 6): J W⁻¹ Jᵀ
    eig, _, _ = _dsyevd(A, compute_v=0)
    sigma_min = math.sqrt(max(float(eig[0]), 0.0))
    lam2 = 0.0
    if sigma_min < sigma_threshold:
        lam2 = damping_max**2 * (1.0 - (sigma_min / sigma_threshold) ** 2)
        A = A + lam2 * np.eye(6)
    # J_W⁺ x = W⁻¹ Jᵀ A⁻¹ x; one solve serves the task and the null-space term
    rhs = t if z is None else t - J.dot(z)
    _, y, info = _dposv(A, rhs)
    if info != 0:  # exactly singular and undamped: least-squares fallback
        y = np.linalg.lstsq(A, rhs, rcond=None)[0]
    qd = JWi.T.dot(y) if z is None else JWi.T.dot(y) + z  # J_W⁺ t + (I − J_W⁺ J) z
    residual = float(np.linalg.norm(J.dot(qd) - t)) if lam2 > 0 else 0.0
    return Resolution(qd, math.sqrt(lam2), sigma_min, residual)
