"""Contour tracking: turn the task frame onto the measured tangent and normal.

The seam is never an input. On velocity: the tangent t̂ is the direction in which the *contact
point* moves over the workpiece: the force loop adds motion along the normal when the contour
curves away, so the frame's tangent axis lags the real tangent by α = atan2(v_n, v_t). The
contact point is the arm's tool point minus the compliance deflection F/K_c (measured force over
modelled stiffness): while the force builds up the arm advances but the ball does not, and using
the arm's velocity alone would read that as a turn of the contour (measured here: ~40° false
error at the start of a 5 → 20 N transient). The direction is taken as the chord over the last
`chord_m` of travel (workpiece frame), which filters sensor noise without differentiating force;
the chord lags the tangent by κ·chord/2, i.e. by ω_ff·Δt/2 with Δt the time over the chord, plus
the contact point's own filter delay τ (ω_ff·τ), and that lead is added back (on a constant
curvature the estimate is then unbiased). On force: the normal n̂ is the direction of the
measured contact force with its tangential (friction) part removed. The rotation error is
e = x_t × t̂ (and y_n × n̂), in task axes, and

    ω = K_tr e + ω_ff,      ω̇_ff = (K_tr² / 4) e

ω_ff is the curvature feed-forward: on a contour of curvature κ it converges to κ·v_t, which
removes the steady error α = κ v_t / K_tr of a purely proportional tracker. (K_tr²/4 makes the
error dynamics α̈ + K_tr α̇ + K_tr²/4 α = 0 critically damped.) Updates happen only while the tool
moves (‖v‖ above a fraction of the tangential setpoint), otherwise the estimate is meaningless.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from server.control.curvature import CurvatureEstimator

_EYE = np.eye(3)
# The speed override looks this far ahead (time at the present speed) for the curvature to come:
# about its own time constant, the time it needs to slow the move down.
OVERRIDE_LOOKAHEAD_S = 0.2
# The first chord after a (re)start is this fraction of the move's: a chord's direction noise
# √2·σ_p/c (σ_p: the contact point's jitter, 0.02 mm) equals the turn κ·c it misses at
# c = √(√2·σ_p·r) — 1 mm for r = 35 mm, a third of the 3 mm chord.
FIRST_CHORD_FRACTION = 1.0 / 3.0


class FrameTracker:
    def __init__(
        self,
        *,
        mode: str,
        gain_per_s: float,
        feedforward: bool,
        tangent_axis: int,
        normal_axis: int | None,
        normal_sign: float,
        rotation_mask: np.ndarray,
        chord_m: float,
        min_force_n: float,
        max_rate_rad_s: float,
        lead_s: float = 0.0,
        curvature_model: bool = False,
    ) -> None:
        self.on_velocity = mode in ("velocity", "both")
        self.on_force = mode in ("force", "both") and normal_axis is not None
        self.k = gain_per_s
        self.ki = gain_per_s * gain_per_s / 4.0 if feedforward else 0.0
        self.e_t = tuple(_EYE[tangent_axis].tolist())
        self.e_n = (
            tuple((_EYE[normal_axis] * normal_sign).tolist()) if normal_axis is not None else None
        )
        self.mask = tuple(float(m) for m in rotation_mask)  # 1 where tracking may turn the frame
        self.chord2 = chord_m * chord_m
        self._trail: deque[tuple[float, float, float, float]] = deque()  # (t, x, y, z)
        self._t = 0.0
        self.min_force = min_force_n
        self.max_rate = max_rate_rad_s
        self.omega_ff = [0.0, 0.0, 0.0]
        self.angle_error_rad = 0.0
        self.rate_demand = 0.0
        self.rate_ahead = 0.0  # the rate the contour will need over the override's look-ahead
        # One turning axis on velocity: the feed-forward comes from the curvature estimate
        # (`curvature.CurvatureEstimator`); otherwise from the integral of the error (below).
        axes = [i for i in range(3) if self.mask[i]]
        use = curvature_model and feedforward and self.on_velocity and len(axes) == 1
        self.curv_axis = axes[0] if use else None
        self.curvature = CurvatureEstimator(chord_m) if self.curv_axis is not None else None
        # Until the first full chord the curvature filter takes a shorter one
        # (`FIRST_CHORD_FRACTION`), weighted by its noise: blind, the frame would miss the
        # contour's whole turn κ·c over the first chord. The integral feed-forward has no such
        # weighting and waits for the full chord (a short one, measured: `deburr_constant_feed`
        # orientation error max 1.1 → 6.3° at its feed of a few mm/s).
        short = self.curvature is not None
        self.first_chord2 = (FIRST_CHORD_FRACTION * chord_m) ** 2 if short else self.chord2
        self._had_full_chord = False
        self.lead_s = lead_s
        self.point_lag_s = 0.0  # the contact point's delay (`ContactPointFilter.lag_s`)
        self._basis: tuple[tuple[float, ...], tuple[float, ...]] | None = None
        self._heading = 0.0
        self._p_last: tuple[float, float, float] | None = None

    @property
    def curvature_per_m(self) -> float:
        """The estimated curvature of the ball centre's path (signed about the turning axis)."""
        return self.curvature.curvature_per_m if self.curvature is not None else 0.0

    def reset_trail(self) -> None:
        self._trail.clear()
        self._had_full_chord = False
        self._p_last = None
        if self.curvature is not None:
            self.curvature.reset()

    def _frame_heading(self, R_wp_task: list[list[float]]) -> float:
        """The task tangent's heading about the turning axis, in a basis fixed at the first
        call (workpiece frame), unwrapped [rad]."""
        a, t = self.curv_axis, self.e_t.index(1.0)
        x_t = (R_wp_task[0][t], R_wp_task[1][t], R_wp_task[2][t])
        if self._basis is None:
            axis = (R_wp_task[0][a], R_wp_task[1][a], R_wp_task[2][a])
            self._basis = (x_t, _cross(axis, x_t))
        e1, e2 = self._basis
        h = math.atan2(sum(x_t[i] * e2[i] for i in range(3)), sum(x_t[i] * e1[i] for i in range(3)))
        h += 2.0 * math.pi * round((self._heading - h) / (2.0 * math.pi))
        self._heading = h
        return h

    def update(
        self,
        p_contact_wp: list[float],
        R_wp_task: list[list[float]],
        f_task: list[float],
        dt: float,
        speed_m_s: float | None = None,
    ) -> list[float]:
        """ω_track [3 floats] in task axes.

        p_contact_wp: contact-point estimate in the workpiece frame [m]; R_wp_task: task axes in
        the workpiece frame (3 rows of 3 floats); f_task: measured contact force (tool on part),
        task axes [N]; speed_m_s: the commanded tangential speed (override included) the
        curvature feed-forward multiplies, else the speed over the chord (which lags it).
        Plain floats on purpose: a dozen 3-vector operations cost less than one numpy call each.
        """
        e = [0.0, 0.0, 0.0]
        active = False
        ahead = 0.0  # the curvature filter's look-ahead rate (0 without it)
        ff = self.omega_ff
        mask = self.mask
        if self.on_velocity:
            self._t += dt
            px, py, pz = p_contact_wp
            trail = self._trail
            trail.append((self._t, px, py, pz))
            while len(trail) > 2:
                _, qx, qy, qz = trail[1]
                if (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2 < self.chord2:
                    break
                trail.popleft()
            t_then, qx, qy, qz = trail[0]
            cx, cy, cz = px - qx, py - qy, pz - qz
            n2 = cx * cx + cy * cy + cz * cz
            if n2 >= self.chord2:
                self._had_full_chord = True
            if n2 >= self.chord2 or (not self._had_full_chord and n2 >= self.first_chord2):
                inv = 1.0 / math.sqrt(n2)
                (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R_wp_task
                u = (
                    (r00 * cx + r10 * cy + r20 * cz) * inv,  # chord in task axes: Rᵀ c
                    (r01 * cx + r11 * cy + r21 * cz) * inv,
                    (r02 * cx + r12 * cy + r22 * cz) * inv,
                )
                c = _cross(self.e_t, u)
                span_s = self._t - t_then
                # the chord lags the tangent by ω_ff·Δt/2, and the filtered point its own delay
                lag = span_s / 2.0 + self.point_lag_s
                for i in range(3):
                    e[i] += c[i] + ff[i] * mask[i] * lag
                active = True
                if self.curvature is not None:
                    a = self.curv_axis
                    pl = self._p_last
                    ds = 0.0 if pl is None else math.dist(pl, (px, py, pz))
                    theta = self._frame_heading(R_wp_task) + math.asin(max(-1.0, min(1.0, c[a])))
                    # the chord's direction is the tangent half its length back
                    self.curvature.update(theta, ds, 0.5 * math.sqrt(n2), math.sqrt(n2))
                    if speed_m_s is not None:
                        v_t = abs(speed_m_s)
                    else:
                        v_t = math.sqrt(n2) / span_s if span_s > 0 else 0.0
                    # the filter's present point is the ball's position point_lag_s ago
                    kappa = self.curvature.curvature_ahead(v_t * (self.lead_s + self.point_lag_s))
                    ff[a] = min(self.max_rate, max(-self.max_rate, v_t * kappa))
                    reach = v_t * (OVERRIDE_LOOKAHEAD_S + self.point_lag_s)
                    ahead = v_t * self.curvature.max_curvature_over(reach)
            if self.curvature is not None:
                self._p_last = (px, py, pz)
        if self.on_force and self.e_n is not None:
            ft = sum(f_task[i] * self.e_t[i] for i in range(3))
            fp = [f_task[i] - ft * self.e_t[i] for i in range(3)]
            fn = math.sqrt(fp[0] ** 2 + fp[1] ** 2 + fp[2] ** 2)
            if fn > self.min_force:
                c = _cross(self.e_n, (fp[0] / fn, fp[1] / fn, fp[2] / fn))
                for i in range(3):
                    e[i] += c[i]
                active = True
        if not active:
            self.angle_error_rad = 0.0
            self.rate_ahead = ahead
            return [ff[i] * mask[i] for i in range(3)]
        e = [e[i] * mask[i] for i in range(3)]
        self.angle_error_rad = math.asin(min(1.0, math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)))
        lim = self.max_rate
        out = [0.0, 0.0, 0.0]
        demand2 = 0.0
        for i in range(3):
            if i != self.curv_axis:
                ff[i] = min(lim, max(-lim, ff[i] + self.ki * e[i] * dt))
            u = self.k * e[i] + ff[i]
            demand2 += u * u
            out[i] = min(lim, max(-lim, u))
        self.rate_demand = math.sqrt(demand2)  # what it would turn at without the rate limit
        self.rate_ahead = max(ahead, self.rate_demand)
        return out


def _cross(a, b) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


class ContactPointFilter:
    """The contact point on the workpiece, for the tracker's chord: the rigid tool point minus
    the compliance deflection F / K_c (F: measured contact force, tool on workpiece). The
    deflection is low-passed (τ = `tau_s`: no sensor noise in the chord) in the workpiece frame
    (in task axes it would go stale, and jump, whenever the frame turns); with
    `filter_tool_point` the tool point goes through the same low-pass.

    Why both, for the curvature filter: while the force builds up (5 → 20 N after an approach)
    the deflection changes at dF/dt / K_c, and a filter on it alone lags the tool point's
    matching motion by τ·(dF/dt)/K_c — 0.36 mm at 60 N/s, changing within one 3 mm chord: a
    false turn of several degrees, which the curvature filter then learns as the contour's.
    Filtered together, the point is the ball's path delayed by τ (`lag_s`), which the tracker
    allows for. Why not for the integral feed-forward: that delay comes at every corner, and on
    `polygon_single` it took the orientation error from 1.19° / 5.04° to 1.42° / 5.78° (RMS /
    max, ideal cell), while its error from the false turn passes with the transient.

    The payload (carrier and tool, mass m) hangs on the compliance, so the ball also sags by its
    weight, m·g/K_c (1.18 mm for the stylus): on a part the part arm turns, that world-fixed
    offset turns in the workpiece frame and reads as a heading error a/R (−0.78° mean on
    `ring_3d_dual`, ideal cell). With `filter_tool_point` it is taken in (the weight passed to
    `update`, p_ball = p_rigid − (F − m·g)/K_c): measured on the generality suite's rings, the
    orientation error RMS at 50 mm/s 1.55° → 1.18°. For the integral feed-forward it is left out:
    there it was measured to raise `deburr_dual`'s orientation error with friction 0.2 (a feed of
    a few mm/s) from 2.7° to 3.3° RMS, and with the compliance model at half the plant's its
    cutting-force error from 0.30 to 1.49 N.

    It runs on every tick of a tracking move, in contact or not, and starts each move at its
    first value (from zero it would move the contact point over the first ticks: a false
    chord)."""

    def __init__(self, dt_s: float, tau_s: float) -> None:
        self.alpha = dt_s / (tau_s + dt_s)
        self.tau_s = tau_s
        self.filter_tool_point = False
        self.deflection_wp_m = [0.0, 0.0, 0.0]
        self.point_wp_m = [0.0, 0.0, 0.0]
        self._primed = False

    @property
    def lag_s(self) -> float:
        """How far the point lags the ball in time (a first-order low-pass delays a ramp by τ)."""
        return self.tau_s if self.filter_tool_point else 0.0

    def reset(self, *, filter_tool_point: bool = False) -> None:
        """A new move: the next update sets the filter instead of filtering towards it."""
        self.filter_tool_point = filter_tool_point
        self._primed = False

    def update(
        self,
        tool_point_wp_m: list[float],
        force_wp_n: list[float],
        compliance_m_n: float,
        weight_wp_n: list[float] | None = None,
    ) -> list[float]:
        """The contact point [m, workpiece frame]. force_wp_n: measured contact force (tool on
        workpiece), workpiece axes [N]; weight_wp_n: the weight hanging on the compliance m·g,
        workpiece axes [N] (taken in with `filter_tool_point` only)."""
        a = self.alpha if self._primed else 1.0
        self._primed = True
        d, p = self.deflection_wp_m, self.point_wp_m
        if self.filter_tool_point:
            w = weight_wp_n or (0.0, 0.0, 0.0)
            for i in range(3):
                x = tool_point_wp_m[i] - (force_wp_n[i] - w[i]) * compliance_m_n
                p[i] += a * (x - p[i])
        else:
            for i in range(3):
                d[i] += a * (force_wp_n[i] * compliance_m_n - d[i])
                p[i] = tool_point_wp_m[i] - d[i]
        return p


class SpeedOverride:
    """Slow the move down where the contour turns faster than the frame may (v·κ above the rate
    limit): the tracking error would otherwise grow without bound. The override is set so that
    the tracker's demanded rate settles at `rate_fraction` of the limit, never below `minimum`,
    and goes back to 1 where the contour straightens (like a robot's speed override). It falls
    with `tau_down_s` and rises with `tau_s`: while the move is too fast the frame falls
    behind at v·κ − ω_max, so slowing down cannot wait; speeding up can, and must not chase
    the curvature estimate while it settles."""

    def __init__(
        self,
        dt_s: float,
        *,
        tau_s: float,
        rate_fraction: float,
        minimum: float,
        tau_down_s: float | None = None,
    ) -> None:
        self.alpha = dt_s / (tau_s + dt_s)
        self.alpha_down = dt_s / ((tau_s if tau_down_s is None else tau_down_s) + dt_s)
        self.rate_fraction = rate_fraction
        self.minimum = minimum
        self.value = 1.0

    def update(self, rate_demand_rad_s: float, max_rate_rad_s: float) -> float:
        limit = self.rate_fraction * max_rate_rad_s
        if rate_demand_rad_s <= 0.0:
            target = 1.0
        else:
            target = min(1.0, self.value * limit / rate_demand_rad_s)
        target = max(self.minimum, target)
        a = self.alpha_down if target < self.value else self.alpha  # slow down faster
        self.value += a * (target - self.value)
        return self.value
