"""Redundancy resolution: weighted damped least squares plus a null-space term.

    q̇ = J_W⁺ t + (I − J_W⁺ J) z,     J_W⁺ = W⁻¹ Jᵀ (J W⁻¹ Jᵀ + λ² I)⁻¹

W = diag(w) weighs each joint's motion (per-arm weights give the motion share: the heavier arm
moves less). λ is zero away from singularities and rises smoothly as the smallest singular value
of J W^-½ falls below a threshold (Nakamura & Hanafusa / Chiaverini): damping costs task
accuracy, so it is only paid where it buys robustness.

σ_min² is the smallest eigenvalue of the 6×6 A = J W⁻¹ Jᵀ (cyclic Jacobi), the solution a
Cholesky solve with A. Both are written out and compiled (`resolve_into`): on 6×6 a LAPACK call
through any Python wrapper costs more than the whole compiled solve.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

_JACOBI_SWEEPS = 30  # cyclic sweeps at most; a 6×6 converges in 5–8
_EPS = float(np.finfo(np.float64).eps)


class Resolution(NamedTuple):
    qd: np.ndarray  # (n,) joint velocities [rad/s]
    damping: float  # λ used
    sigma_min: float  # smallest singular value of J W^-½
    task_residual: float  # ‖J q̇ − t‖, nonzero only when damped (or saturated later)


@numba.njit(cache=True)
def smallest_eigenvalue(A):
    """Smallest eigenvalue of the symmetric matrix A (m, m) by cyclic Jacobi rotations (A is not
    changed)."""
    m = A.shape[0]
    a = A.copy()
    for _ in range(_JACOBI_SWEEPS):
        off = 0.0
        for i in range(m):
            for j in range(i + 1, m):
                off += a[i, j] * a[i, j]
        if off == 0.0:
            break
        for p in range(m):
            for r in range(p + 1, m):
                apr = a[p, r]
                if apr == 0.0:
                    continue
                theta = (a[r, r] - a[p, p]) / (2.0 * apr)
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(m):  # columns p, r
                    akp, akr = a[k, p], a[k, r]
                    a[k, p] = c * akp - s * akr
                    a[k, r] = s * akp + c * akr
                for k in range(m):  # rows p, r
                    apk, ark = a[p, k], a[r, k]
                    a[p, k] = c * apk - s * ark
                    a[r, k] = s * apk + c * ark
                a[p, r] = a[r, p] = 0.0
    low = a[0, 0]
    for i in range(1, m):
        low = min(low, a[i, i])
    return low


@numba.njit(cache=True)
def cholesky_solve(A, b, x):
    """x = A⁻¹ b for a symmetric positive definite A (m, m); False (x untouched) when A is not
    positive definite."""
    m = A.shape[0]
    L = np.zeros((m, m))
    for j in range(m):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, m):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    y = np.empty(m)
    for i in range(m):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, m):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return True


@numba.njit(cache=True)
def resolve_into(J, t, w_inv, z, damping_max, sigma_threshold, qd):
    """The law above into qd (n,); returns (λ², σ_min, ‖J q̇ − t‖ (0 undamped)). w_inv (n,),
    z (n,) (zeros: no null-space term). A exactly singular and undamped (no damping allowed):
    y by least squares (the minimum-norm solution, numpy's default cut-off)."""
    m, n = J.shape
    JWi = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            JWi[i, j] = J[i, j] * w_inv[j]
    A = np.empty((m, m))
    for i in range(m):
        for k in range(i, m):
            s = 0.0
            for j in range(n):
                s += JWi[i, j] * J[k, j]
            A[i, k] = A[k, i] = s
    sigma_min = math.sqrt(max(smallest_eigenvalue(A), 0.0))
    lam2 = 0.0
    if sigma_min < sigma_threshold:
        lam2 = damping_max**2 * (1.0 - (sigma_min / sigma_threshold) ** 2)
        for i in range(m):
            A[i, i] += lam2
    # J_W⁺ x = W⁻¹ Jᵀ A⁻¹ x; one solve serves the task and the null-space term
    rhs = np.empty(m)
    for i in range(m):
        s = t[i]
        for j in range(n):
            s -= J[i, j] * z[j]
        rhs[i] = s
    y = np.empty(m)
    if not cholesky_solve(A, rhs, y):
        y = np.linalg.lstsq(A, rhs, rcond=_EPS * m)[0]
    for j in range(n):
        s = z[j]
        for i in range(m):
            s += JWi[i, j] * y[i]
        qd[j] = s
    residual = 0.0
    if lam2 > 0.0:
        for i in range(m):
            s = -t[i]
            for j in range(n):
                s += J[i, j] * qd[j]
            residual += s * s
    return lam2, sigma_min, math.sqrt(residual)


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
    J, t = np.ascontiguousarray(J, dtype=float), np.ascontiguousarray(t, dtype=float)
    n = J.shape[1]  # (contiguous: one compiled specialisation serves every caller)
    w = np.ones(n) if w_inv is None else w_inv
    zz = np.zeros(n) if z is None else z
    qd = np.empty(n)
    lam2, sigma_min, residual = resolve_into(J, t, w, zz, damping_max, sigma_threshold, qd)
    return Resolution(qd, math.sqrt(lam2), sigma_min, residual)
