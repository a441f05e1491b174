"""Payload and sensor-offset identification from static F/T readings (pure least squares).

In free air and at rest the sensor reads the payload's weight plus its own offset. With g_s = Rᵀ g
the gravity vector in sensor axes (R = R_world_sensor) and c the payload's centre of mass in the
sensor frame:

    f = −m g_s + b_f
    τ = c × (−m g_s) + b_τ = [g_s]× (m c) + b_τ

which is linear in θ = [m, b_f (3), m c (3), b_τ (3)]: each pose adds six rows of A θ = w. Poses
must turn gravity about at least two independent axes in the sensor frame for θ to be
determined (the fit reports the condition number). The 1σ of θ comes from the residual variance
σ² = ‖r‖² / (n − 10) as σ² (AᵀA)⁻¹, and c = (m c) / m is propagated to first order.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from scenes.errors import DuetError
from server.control.wrench import GRAVITY_WORLD


class PayloadIdentificationError(DuetError, ValueError):
    """Too few or too similar poses: the payload cannot be determined from them."""


class PayloadEstimate(NamedTuple):
    mass_kg: float
    com_in_sensor_m: np.ndarray  # (3,)
    bias_wrench: np.ndarray  # (6,) sensor offset [N, N·m] at the time of the readings
    mass_sigma_kg: float  # 1σ
    com_sigma_m: np.ndarray  # (3,) 1σ per component
    bias_sigma: np.ndarray  # (6,) 1σ
    residual_rms_n: float  # force rows
    residual_rms_nm: float  # torque rows
    residuals: np.ndarray  # (n, 6) per pose
    condition: float  # of the scaled regressor


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def regressor(R_world_sensor: np.ndarray) -> np.ndarray:
    """(6, 10) rows of one pose: [f; τ] = A θ with θ = [m, b_f, m c, b_τ]."""
    g_s = GRAVITY_WORLD @ R_world_sensor  # Rᵀ g, (3,)
    A = np.zeros((6, 10))
    A[:3, 0] = -g_s
    A[:3, 1:4] = np.eye(3)
    A[3:, 4:7] = _skew(g_s)
    A[3:, 7:10] = np.eye(3)
    return A


def identify_payload(
    R_world_sensor: list[np.ndarray], wrenches: list[np.ndarray]
) -> PayloadEstimate:
    """Least-squares payload and offset from static poses (rotation (3, 3) + wrench (6,) each)."""
    n = len(R_world_sensor)
    if n != len(wrenches):
        raise PayloadIdentificationError(f"{n} rotations but {len(wrenches)} wrenches")
    if n < 3:
        raise PayloadIdentificationError(f"need at least 3 static poses, got {n}")
    A = np.vstack([regressor(np.asarray(R, dtype=float)) for R in R_world_sensor])  # (6n, 10)
    w = np.concatenate([np.asarray(x, dtype=float) for x in wrenches])  # (6n,)
    # rows in N and N·m differ by ~1/0.1 m: scale torque rows so both weigh alike
    scale = np.tile(np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0]), n)
    As, ws = A * scale[:, None], w * scale
    sv = np.linalg.svd(As, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    if not np.isfinite(cond) or cond > 1e6:
        raise PayloadIdentificationError(
            f"the poses do not turn gravity enough in the sensor frame (condition {cond:.3g}); "
            "use poses that tilt the tool about two different axes"
        )
    theta, *_ = np.linalg.lstsq(As, ws, rcond=None)
    r = (w - A @ theta).reshape(n, 6)
    dof = max(1, 6 * n - 10)
    sigma2 = float(np.sum((ws - As @ theta) ** 2)) / dof
    cov = sigma2 * np.linalg.inv(As.T @ As)  # (10, 10)
    m = float(theta[0])
    if m <= 0:
        raise PayloadIdentificationError(f"identified mass {m:.4g} kg is not positive")
    mc = theta[4:7]
    c = mc / m
    # c = mc / m: ∂c/∂m = −mc/m², ∂c/∂mc = I/m
    J = np.zeros((3, 10))
    J[:, 0] = -mc / m**2
    J[:, 4:7] = np.eye(3) / m
    cov_c = J @ cov @ J.T
    bias = np.concatenate([theta[1:4], theta[7:10]])
    bias_sigma = np.sqrt(np.diag(cov)[[1, 2, 3, 7, 8, 9]])
    return PayloadEstimate(
        mass_kg=m,
        com_in_sensor_m=c,
        bias_wrench=bias,
        mass_sigma_kg=float(np.sqrt(cov[0, 0])),
        com_sigma_m=np.sqrt(np.diag(cov_c)),
        bias_sigma=bias_sigma,
        residual_rms_n=float(np.sqrt(np.mean(r[:, :3] ** 2))),
        residual_rms_nm=float(np.sqrt(np.mean(r[:, 3:] ** 2))),
        residuals=r,
        condition=cond,
    )
