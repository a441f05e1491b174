"""Small spatial-algebra helpers: skew matrices, twist/wrench reference-point changes.

Twists are [v; ω], wrenches [f; m]. A Jacobian row block [Jv; Jω] gives the twist at its reference
point; `shift_jacobian` moves that point. Kept allocation-light: these run every control tick.
"""

from __future__ import annotations

import math

import numpy as np


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for 3-vectors; ~20× cheaper than np.cross, which handles general broadcasting."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def norm3(v: np.ndarray) -> float:
    """Euclidean norm of a small vector (np.linalg.norm has a large fixed overhead)."""
    return math.sqrt(float(v.dot(v)))


def skew(p: np.ndarray) -> np.ndarray:
    """[p]× such that skew(p) @ x == cross(p, x)."""
    x, y, z = p.tolist() if isinstance(p, np.ndarray) else p  # floats: no numpy scalars
    return np.array(((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0)))


def rotate(R: list[list[float]], v) -> list[float]:
    """R v for R as 3 rows of 3 floats, v 3 floats (the tick's form: no numpy call)."""
    a, b, c = v
    return [r0 * a + r1 * b + r2 * c for r0, r1, r2 in R]


def rotate_back(R: list[list[float]], v) -> list[float]:
    """Rᵀ v for R as 3 rows of 3 floats, v 3 floats."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    a, b, c = v
    return [r00 * a + r10 * b + r20 * c, r01 * a + r11 * b + r21 * c, r02 * a + r12 * b + r22 * c]


def relative_rotation(R_a: list[list[float]], R_b: list[list[float]]) -> list[list[float]]:
    """R_aᵀ R_b (both 3 rows of 3 floats): frame b's axes in frame a."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = R_a
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = R_b
    return [
        [a00 * b00 + a10 * b10 + a20 * b20, a00 * b01 + a10 * b11 + a20 * b21,
         a00 * b02 + a10 * b12 + a20 * b22],
        [a01 * b00 + a11 * b10 + a21 * b20, a01 * b01 + a11 * b11 + a21 * b21,
         a01 * b02 + a11 * b12 + a21 * b22],
        [a02 * b00 + a12 * b10 + a22 * b20, a02 * b01 + a12 * b11 + a22 * b21,
         a02 * b02 + a12 * b12 + a22 * b22],
    ]  # fmt: skip


def shift_jacobian(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Jacobian (6, n) at point a → at point b = a + r (same axes): v_b = v_a + ω × r."""
    out = J.copy()
    out[:3] -= skew(r).dot(J[3:])  # ω × r = −r × ω
    return out


def wrench_to_frame(wrench_s: np.ndarray, R_t_s: np.ndarray, p_t_s: np.ndarray) -> np.ndarray:
    """Wrench [f; m] given at the origin of frame s, in s axes → at the origin of frame t, t axes.

    R_t_s rotates s axes into t axes; p_t_s is the origin of s in t. f_t = R f_s,
    m_t = R m_s + p × (R f_s).
    """
    return np.array(wrench_to_frame_floats(wrench_s.tolist(), R_t_s.tolist(), p_t_s.tolist()))


def wrench_to_frame_floats(
    wrench_s: list[float], R_t_s: list[list[float]], p_t_s: list[float]
) -> list[float]:
    """`wrench_to_frame` on plain floats (6, 3 rows of 3, 3): it runs every control tick, where
    ~40 float operations cost less than the six numpy calls of the matrix form."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R_t_s
    a0, a1, a2, b0, b1, b2 = wrench_s
    x, y, z = p_t_s
    f0 = r00 * a0 + r01 * a1 + r02 * a2
    f1 = r10 * a0 + r11 * a1 + r12 * a2
    f2 = r20 * a0 + r21 * a1 + r22 * a2
    return [
        f0,
        f1,
        f2,
        r00 * b0 + r01 * b1 + r02 * b2 + (y * f2 - z * f1),
        r10 * b0 + r11 * b1 + r12 * b2 + (z * f0 - x * f2),
        r20 * b0 + r21 * b1 + r22 * b2 + (x * f1 - y * f0),
    ]
