"""The contour's curvature from what the robot measures: a Kalman filter over arc length.

State over the arc length s of the ball centre's path (the tool point minus the compliance
deflection, `tracking.ContactPointFilter`), about the one axis the frame turns about:

    x = [θ, κ, κ']      θ heading of the contour [rad], κ = dθ/ds [1/m], κ' = dκ/ds [1/m²]
    x(s + Δs) = F x,    F = [[1, Δs, Δs²/2], [0, 1, Δs], [0, 0, 1]],   κ'' white (density q)

Measured each tick: θ_m = θ_frame + α, the frame's own heading (from the kinematics) plus the
tracker's angle error to the measured chord. The chord over the last c of travel points along
the tangent at its middle, c/2 back, so the measurement row is H = [1, −c/2, c²/8].

Tuning from the physics, not per shape: the measurement noise is that of a chord direction,
σ_θ = √2 σ_p / c with σ_p = `POSITION_NOISE_M` (the filtered contact-point jitter); chords
taken every tick overlap, so there is one independent heading per chord of travel and the
density over arc length is R = σ_θ² c. For this model the filter's bandwidth in arc length is
(q / R)^(1/6) [1/m]; it is set to 1/L with L = `SMOOTHING_LENGTH_M` (5 mm, at least one
chord) — curvature changes over less than that are not resolved (nor can a 5 mm ball follow
them), slower ones are:

    q = R / L⁶

The feed-forward turn rate is ω_ff = v_t · κ(s + d) with the curvature predicted d = v_t · τ
ahead, τ the delay the turn has to overcome (servo delay plus the proportional loop's 1/K_tr),
and the speed override looks at the largest |κ| it cannot exclude (prediction + 2σ) over the
distance it needs to slow down.
"""

from __future__ import annotations

import math

import numba
import numpy as np

POSITION_NOISE_M = 2e-5  # contact-point jitter after the 30 ms deflection filter [m]
# The filter's smoothing length: the 5 mm ball's radius — the ball centre's path is the contour
# offset by that radius, which already rounds off curvature changes shorter than it — and never
# under one chord (each measurement averages one). Shorter smooths less and lags less, at more
# noise in κ (which the override's 2σ answers by going slower). Measured on the generality
# suite, seeds 0-5 (44 judged runs), worst orientation error max / mean speed at 50 mm/s:
# L = 6 mm (two 3 mm chords on the rings) 6.58° / 25.0 mm/s, 3 of the 44 runs over 6°;
# 5 mm 5.29° / 22.6 mm/s; 4 mm 4.13° / 19.3 mm/s.
SMOOTHING_LENGTH_M = 5e-3
SMOOTHING_MIN_CHORDS = 1.0
CONFIDENCE_SIGMAS = 2.0  # the speed override plans for the curvature within 2σ of the estimate
MIN_STEP_M = 1e-5  # no update over less travel than this (standing still: nothing to learn)


class CurvatureEstimator:
    """The filter's state in arrays (x, P, and `_flags`: started, travel since the last update)
    that the compiled tracker (`tracking._tracker_update`) updates in place."""

    def __init__(self, chord_m: float) -> None:
        self.c = chord_m
        self.H = np.array([1.0, -0.5 * chord_m, chord_m * chord_m / 8.0])
        sigma_theta = math.sqrt(2.0) * POSITION_NOISE_M / chord_m
        # Successive chords overlap: one independent heading per chord of travel, so the
        # density is σ_θ² c [rad²·m] and a sample taken over ds has variance σ_θ² c / ds.
        self.r_density = sigma_theta * sigma_theta * chord_m
        L = max(SMOOTHING_LENGTH_M, SMOOTHING_MIN_CHORDS * chord_m)
        self.q = self.r_density / L**6
        self.x = np.zeros(3)
        self.P = np.zeros((3, 3))
        # constants and flags for the compiled update: c, R density, q; started, travel since
        self.consts = np.array([chord_m, self.r_density, self.q])
        self._flags = np.zeros(2)
        self.reset()

    @property
    def started(self) -> bool:
        return bool(self._flags[0])

    def reset(self) -> None:
        curvature_reset(self.x, self.P, self._flags)

    def update(
        self,
        theta_meas_rad: float,
        ds_m: float,
        back_m: float | None = None,
        chord_m: float | None = None,
    ) -> None:
        """Advance by the travel ds since the last update and fuse one heading measurement,
        the tangent's heading `back_m` behind the present point: the middle of the measured
        chord (default c/2, the nominal chord's). chord_m: the measured chord's length, when
        shorter than the nominal one (its direction is noisier by c / chord_m)."""
        curvature_update(
            self.x, self.P, self._flags, self.consts, theta_meas_rad, ds_m,
            0.5 * self.c if back_m is None else back_m, self.c if chord_m is None else chord_m,
        )  # fmt: skip

    @property
    def curvature_per_m(self) -> float:
        return float(self.x[1])

    def max_curvature_over(self, d_m: float) -> float:
        """Largest |κ| that cannot be excluded over the next d [1/m] (`max_curvature_over`)."""
        return max_curvature_over(self.x, self.P, d_m)


@numba.njit(cache=True)
def curvature_reset(x, P, flags):
    """Back to unknown: the next update starts the filter at its heading."""
    flags[0] = 0.0
    x[:] = 0.0
    P[:] = 0.0
    P[0, 0], P[1, 1], P[2, 2] = 1.0, 1e4, 1e8  # unknown heading, |κ| ≲ 100 /m, |κ'| ≲ 1e4 /m²


@numba.njit(cache=True)
def curvature_update(x, P, flags, consts, theta, ds_m, back_m, chord_m):
    """`CurvatureEstimator.update` on its arrays, in place. consts: c, R density, q; flags:
    started, travel since the last update."""
    if flags[0] == 0.0:
        x[0], x[1], x[2] = theta, 0.0, 0.0
        flags[0] = 1.0
        return
    flags[1] += ds_m
    if flags[1] < MIN_STEP_M:
        return
    ds = flags[1]
    flags[1] = 0.0
    c, r_density, q = consts[0], consts[1], consts[2]
    F = np.array([[1.0, ds, 0.5 * ds * ds], [0.0, 1.0, ds], [0.0, 0.0, 1.0]])
    # white κ'' over ds: the discrete process noise of a triple integrator
    Q = q * np.array([
        [ds**5 / 20, ds**4 / 8, ds**3 / 6],
        [ds**4 / 8, ds**3 / 3, ds**2 / 2],
        [ds**3 / 6, ds**2 / 2, ds],
    ])  # fmt: skip
    xp = F.dot(x)
    Pp = F.dot(P).dot(F.T) + Q
    H = np.array([1.0, -back_m, 0.5 * back_m * back_m])
    r = r_density / ds  # variance of one sample taken over ds of travel
    if chord_m < c:
        r *= (c / chord_m) ** 2
    innov = theta - (H[0] * xp[0] + H[1] * xp[1] + H[2] * xp[2])
    innov = math.atan2(math.sin(innov), math.cos(innov))
    PH = Pp.dot(H)
    k = PH / (H[0] * PH[0] + H[1] * PH[1] + H[2] * PH[2] + r)
    for i in range(3):
        x[i] = xp[i] + k[i] * innov
        for j in range(3):
            P[i, j] = Pp[i, j] - k[i] * PH[j]


@numba.njit(cache=True)
def max_curvature_over(x, P, d_m):
    """Largest |κ| that cannot be excluded over the next d [1/m]: the prediction (linear in
    d: its ends) plus `CONFIDENCE_SIGMAS` of its uncertainty. Before the filter has seen
    a smoothing length of contour that is large, and the speed override starts slow."""
    k0, k1 = x[1], x[1] + x[2] * d_m
    var1 = P[1, 1] + 2.0 * d_m * P[1, 2] + d_m * d_m * P[2, 2]
    sigma = math.sqrt(max(P[1, 1], var1, 0.0))
    return max(abs(k0), abs(k1)) + CONFIDENCE_SIGMAS * sigma
