"""Small spatial-algebra helpers: skew matrices, twist/wrench reference-point changes.

Twists are [v; ω], wrenches [f; m]. A Jacobian row block [Jv; Jω] gives the twist at its reference
point; `shift_jacobian` moves that point. The `*_into` forms are compiled: the control tick's stages run them.
"""

from __future__ import annotations

import numba
import numpy as np


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for 3-vectors; ~20× cheaper than np.cross, which handles general broadcasting."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def skew(p: np.ndarray) -> np.ndarray:
    """[p]× such that skew(p) @ x == cross(p, x)."""
    x, y, z = p.tolist() if isinstance(p, np.ndarray) else p  # floats: no numpy scalars
    return np.array(((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0)))


def rotate_back(R: list[list[float]], v) -> list[float]:
    """Rᵀ v for R as 3 rows of 3 floats, v 3 floats."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    a, b, c = v
    return [r00 * a + r10 * b + r20 * c, r01 * a + r11 * b + r21 * c, r02 * a + r12 * b + r22 * c]


def shift_jacobian(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Jacobian (6, n) at point a → at point b = a + r (same axes): v_b = v_a + ω × r."""
    out = np.empty_like(J, dtype=float)
    shift_jacobian_into(np.asarray(J, float), np.asarray(r, float), out)
    return out


def wrench_to_frame(wrench_s: np.ndarray, R_t_s: np.ndarray, p_t_s: np.ndarray) -> np.ndarray:
    """Wrench [f; m] given at the origin of frame s, in s axes → at the origin of frame t, t axes.

    R_t_s rotates s axes into t axes; p_t_s is the origin of s in t. f_t = R f_s,
    m_t = R m_s + p × (R f_s).
    """
    out = np.empty(6)
    wrench_to_frame_into(
        np.asarray(wrench_s, float), np.asarray(R_t_s, float), np.asarray(p_t_s, float), out
    )
    return out


# the compiled forms (numba; arrays in, `out` written): the control tick's stages call these
@numba.njit(cache=True)
def shift_jacobian_into(J, r, out):
    """out = `shift_jacobian`(J, r)."""
    for j in range(J.shape[1]):
        w0, w1, w2 = J[3, j], J[4, j], J[5, j]
        out[0, j] = J[0, j] + (w1 * r[2] - w2 * r[1])
        out[1, j] = J[1, j] + (w2 * r[0] - w0 * r[2])
        out[2, j] = J[2, j] + (w0 * r[1] - w1 * r[0])
        out[3, j], out[4, j], out[5, j] = w0, w1, w2


@numba.njit(cache=True)
def frame_jacobian_into(J_world, columns, p, out):
    """out (6, n): the Jacobian at point p (world axes) of a frame moved by the joints in
    columns (first, end) — the joints' twists at the world origin, J_world (6, n), shifted to
    p; the other columns zero."""
    out[:] = 0.0
    c0, c1 = columns
    shift_jacobian_into(J_world[:, c0:c1], p, out[:, c0:c1])


@numba.njit(cache=True)
def wrench_to_frame_into(w_s, R_t_s, p_t_s, out):
    """out = `wrench_to_frame`(w_s, R_t_s, p_t_s)."""
    R, p = R_t_s, p_t_s
    for i in range(3):
        out[i] = R[i, 0] * w_s[0] + R[i, 1] * w_s[1] + R[i, 2] * w_s[2]
    f0, f1, f2 = out[0], out[1], out[2]
    out[3] = R[0, 0] * w_s[3] + R[0, 1] * w_s[4] + R[0, 2] * w_s[5] + (p[1] * f2 - p[2] * f1)
    out[4] = R[1, 0] * w_s[3] + R[1, 1] * w_s[4] + R[1, 2] * w_s[5] + (p[2] * f0 - p[0] * f2)
    out[5] = R[2, 0] * w_s[3] + R[2, 1] * w_s[4] + R[2, 2] * w_s[5] + (p[0] * f1 - p[1] * f0)
