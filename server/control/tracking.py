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

import numba
import numpy as np

from server.control.curvature import (
    CurvatureEstimator,
    curvature_reset,
    curvature_update,
    max_curvature_over,
)
from server.control.stall import stall_update

_EYE = np.eye(3)
# The speed override looks this far ahead (time at the present speed) for the curvature to come:
# about its own time constant, the time it needs to slow the move down.
OVERRIDE_LOOKAHEAD_S = 0.2


# FrameTracker's constants (`_cfg`) and scalar state (`_st`), by index, for the compiled update
_K, _KI, _CHORD2, _MIN_FORCE, _MAX_RATE, _LEAD, _POINT_LAG = range(7)
_ON_VELOCITY, _ON_FORCE, _CURV_AXIS, _TANGENT = range(7, 11)
_TIME, _UNUSED, _HAS_P_LAST, _HEADING, _HAS_BASIS = range(5)  # _UNUSED: free slot
ANGLE_ERROR, _RATE_DEMAND, _RATE_AHEAD, _TRAIL_HEAD, _TRAIL_COUNT = range(5, 10)
ARRAYS_STATE = 4  # `FrameTracker.arrays[ARRAYS_STATE]`: the state vector (ANGLE_ERROR, …)
_TRAIL_ROWS = 256  # (t, x, y, z) rows of the chord's trail; doubled when full (standing still)


class FrameTracker:
    """The tracker's state lives in arrays that one compiled pass (`_tracker_update`) updates
    in place each tick; the attributes below read them."""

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
        on_velocity = mode in ("velocity", "both")
        on_force = mode in ("force", "both") and normal_axis is not None
        self.mask = np.array([float(m) for m in rotation_mask])  # 1 where it may turn the frame
        # One turning axis on velocity: the feed-forward comes from the curvature estimate
        # (`curvature.CurvatureEstimator`); otherwise from the integral of the error (below).
        axes = [i for i in range(3) if self.mask[i]]
        use = curvature_model and feedforward and on_velocity and len(axes) == 1
        self.curv_axis = axes[0] if use else None
        self.curvature = CurvatureEstimator(chord_m) if self.curv_axis is not None else None
        # No turn before the first full chord after a (re)start, with either feed-forward: the
        # start of a contact holds the ball settling into it (the force rising, the 30 ms
        # deflection filter catching up), whose path is not the contour's; a shorter first
        # chord fed that to the curvature filter as a heading (measured, a third of the chord:
        # orientation error max 10.5° on disc_single's ideal cell in the move's first 0.1 s,
        # 2.2° with the full chord; saddle_dual 13.4 → 6.1°, ring_3d_dual 9.7 → 2.9°).
        self._cfg = np.array([
            gain_per_s, gain_per_s * gain_per_s / 4.0 if feedforward else 0.0, chord_m * chord_m,
            min_force_n, max_rate_rad_s, lead_s, 0.0, float(on_velocity),
            float(on_force), -1.0 if self.curv_axis is None else float(self.curv_axis),
            float(tangent_axis),
        ])  # fmt: skip
        self.e_t = _EYE[tangent_axis].copy()
        self.e_n = _EYE[normal_axis] * normal_sign if normal_axis is not None else np.zeros(3)
        self._st = np.zeros(10)
        self.omega_ff = np.zeros(3)
        self._p_last = np.zeros(3)
        self._basis = np.zeros((2, 3))
        self._trail = np.zeros((_TRAIL_ROWS, 4))
        # the curvature filter's arrays (placeholders without it: the compiled pass skips them)
        cv = self.curvature or CurvatureEstimator(chord_m)
        self._curv = (cv.x, cv.P, cv._flags, cv.consts)
        self._arrays()

    def _arrays(self) -> None:
        """`arrays`: the state the compiled passes take, in their argument order (the tracker's
        state vector at `ARRAYS_STATE`)."""
        self.arrays = (
            self._cfg, self.e_t, self.e_n, self.mask, self._st, self.omega_ff, self._p_last,
            self._basis, self._trail, *self._curv,
        )  # fmt: skip

    def make_room(self) -> bool:
        """Before an update: a full trail (the tool standing still) doubles; True when it did
        (`arrays` is new)."""
        if self._st[_TRAIL_COUNT] != len(self._trail):
            return False
        head = int(self._st[_TRAIL_HEAD])
        self._trail = np.vstack([np.roll(self._trail, -head, axis=0), self._trail])
        self._st[_TRAIL_HEAD] = 0.0
        self._arrays()
        return True

    on_velocity = property(lambda self: bool(self._cfg[_ON_VELOCITY]))
    on_force = property(lambda self: bool(self._cfg[_ON_FORCE]))
    angle_error_rad = property(
        lambda self: float(self._st[ANGLE_ERROR]),
        lambda self, v: self._st.__setitem__(ANGLE_ERROR, v),
    )
    rate_demand = property(lambda self: float(self._st[_RATE_DEMAND]))  # unlimited turn rate
    # the rate the contour will need over the override's look-ahead
    rate_ahead = property(lambda self: float(self._st[_RATE_AHEAD]))
    # the contact point's delay (`ContactPointFilter.lag_s`)
    point_lag_s = property(
        lambda self: float(self._cfg[_POINT_LAG]),
        lambda self, v: self._cfg.__setitem__(_POINT_LAG, v),
    )

    @property
    def curvature_per_m(self) -> float:
        """The estimated curvature of the ball centre's path (signed about the turning axis)."""
        return self.curvature.curvature_per_m if self.curvature is not None else 0.0

    def reset_trail(self) -> None:
        _reset_trail(self._cfg, self._st, *self._curv[:3])

    def update(
        self,
        p_contact_wp: np.ndarray,
        R_wp_task: np.ndarray,
        f_task: np.ndarray,
        dt: float,
        speed_m_s: float | None = None,
    ) -> np.ndarray:
        """ω_track (3,) in task axes.

        p_contact_wp: contact-point estimate in the workpiece frame [m]; R_wp_task: task axes in
        the workpiece frame (3, 3); f_task: measured contact force (tool on part), task axes [N];
        speed_m_s: the commanded tangential speed (override included) the curvature
        feed-forward multiplies, else the speed over the chord (which lags it)."""
        self.make_room()
        out = np.empty(3)
        _tracker_update(
            *self.arrays, np.asarray(p_contact_wp, dtype=float),
            np.asarray(R_wp_task, dtype=float), np.asarray(f_task, dtype=float), dt,
            math.nan if speed_m_s is None else speed_m_s, out,
        )  # fmt: skip
        return out


@numba.njit(cache=True)
def _reset_trail(cfg, st, cx, cP, cflags):
    st[_TRAIL_HEAD] = st[_TRAIL_COUNT] = st[_HAS_P_LAST] = 0.0
    if cfg[_CURV_AXIS] >= 0:
        curvature_reset(cx, cP, cflags)


@numba.njit(cache=True)
def _cross_into(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@numba.njit(cache=True)
def _frame_heading(R, cfg, st, basis):
    """The task tangent's heading about the turning axis, in a basis fixed at the first call
    (workpiece frame), unwrapped [rad]."""
    a, t = int(cfg[_CURV_AXIS]), int(cfg[_TANGENT])
    x_t = np.array([R[0, t], R[1, t], R[2, t]])
    if st[_HAS_BASIS] == 0.0:
        basis[0] = x_t
        _cross_into(np.array([R[0, a], R[1, a], R[2, a]]), x_t, basis[1])
        st[_HAS_BASIS] = 1.0
    e1, e2 = basis[0], basis[1]
    h = math.atan2(
        x_t[0] * e2[0] + x_t[1] * e2[1] + x_t[2] * e2[2],
        x_t[0] * e1[0] + x_t[1] * e1[1] + x_t[2] * e1[2],
    )
    h += 2.0 * math.pi * round((st[_HEADING] - h) / (2.0 * math.pi))
    st[_HEADING] = h
    return h


@numba.njit(cache=True)
def _tracker_update(
    cfg, e_t, e_n, mask, st, ff, p_last, basis, trail, cx, cP, cflags, cconsts, p, R, f, dt,
    speed, out,
):  # fmt: skip
    """`FrameTracker.update`: the chord over the trail, the errors on velocity and on force,
    the curvature feed-forward or the integral one, the rate limit; the state in place."""
    e = np.zeros(3)
    c = np.empty(3)
    active = False
    ahead = 0.0  # the curvature filter's look-ahead rate (0 without it)
    curv_axis = int(cfg[_CURV_AXIS])
    max_rate = cfg[_MAX_RATE]
    point_lag = cfg[_POINT_LAG]
    if cfg[_ON_VELOCITY] != 0.0:
        st[_TIME] += dt
        px, py, pz = p[0], p[1], p[2]
        cap = trail.shape[0]
        head, count = int(st[_TRAIL_HEAD]), int(st[_TRAIL_COUNT])
        j = (head + count) % cap
        trail[j, 0], trail[j, 1], trail[j, 2], trail[j, 3] = st[_TIME], px, py, pz
        count += 1
        chord2 = cfg[_CHORD2]
        while count > 2:  # keep the oldest point within a chord of the present one
            k = (head + 1) % cap
            dx, dy, dz = px - trail[k, 1], py - trail[k, 2], pz - trail[k, 3]
            if dx * dx + dy * dy + dz * dz < chord2:
                break
            head = k
            count -= 1
        st[_TRAIL_HEAD], st[_TRAIL_COUNT] = head, count
        t_then = trail[head, 0]
        cx_, cy_, cz_ = px - trail[head, 1], py - trail[head, 2], pz - trail[head, 3]
        n2 = cx_ * cx_ + cy_ * cy_ + cz_ * cz_
        if n2 >= chord2:
            inv = 1.0 / math.sqrt(n2)
            u = np.empty(3)
            for i in range(3):  # the chord in task axes: Rᵀ c
                u[i] = (R[0, i] * cx_ + R[1, i] * cy_ + R[2, i] * cz_) * inv
            _cross_into(e_t, u, c)
            span_s = st[_TIME] - t_then
            # the chord lags the tangent by ω_ff·Δt/2, and the filtered point its own delay
            lag = span_s / 2.0 + point_lag
            for i in range(3):
                e[i] += c[i] + ff[i] * mask[i] * lag
            active = True
            if curv_axis >= 0:
                a = curv_axis
                ds = 0.0
                if st[_HAS_P_LAST] != 0.0:
                    dx, dy, dz = px - p_last[0], py - p_last[1], pz - p_last[2]
                    ds = math.sqrt(dx * dx + dy * dy + dz * dz)
                theta = _frame_heading(R, cfg, st, basis) + math.asin(max(-1.0, min(1.0, c[a])))
                # the chord's direction is the tangent half its length back
                chord = math.sqrt(n2)
                curvature_update(cx, cP, cflags, cconsts, theta, ds, 0.5 * chord, chord)
                if not math.isnan(speed):
                    v_t = abs(speed)
                else:
                    v_t = chord / span_s if span_s > 0 else 0.0
                # the filter's present point is the ball's position point_lag_s ago
                kappa = cx[1] + cx[2] * (v_t * (cfg[_LEAD] + point_lag))
                ff[a] = min(max_rate, max(-max_rate, v_t * kappa))
                reach = v_t * (OVERRIDE_LOOKAHEAD_S + point_lag)
                ahead = v_t * max_curvature_over(cx, cP, reach)
        if curv_axis >= 0:
            p_last[0], p_last[1], p_last[2] = px, py, pz
            st[_HAS_P_LAST] = 1.0
    if cfg[_ON_FORCE] != 0.0:
        ft = f[0] * e_t[0] + f[1] * e_t[1] + f[2] * e_t[2]
        fp = np.array([f[0] - ft * e_t[0], f[1] - ft * e_t[1], f[2] - ft * e_t[2]])
        fn = math.sqrt(fp[0] ** 2 + fp[1] ** 2 + fp[2] ** 2)
        if fn > cfg[_MIN_FORCE]:
            _cross_into(e_n, fp / fn, c)
            for i in range(3):
                e[i] += c[i]
            active = True
    if not active:
        st[ANGLE_ERROR] = 0.0
        st[_RATE_AHEAD] = ahead
        for i in range(3):
            out[i] = ff[i] * mask[i]
        return
    for i in range(3):
        e[i] *= mask[i]
    st[ANGLE_ERROR] = math.asin(min(1.0, math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)))
    demand2 = 0.0
    for i in range(3):
        if i != curv_axis:
            ff[i] = min(max_rate, max(-max_rate, ff[i] + cfg[_KI] * e[i] * dt))
        u_i = cfg[_K] * e[i] + ff[i]
        demand2 += u_i * u_i
        out[i] = min(max_rate, max(-max_rate, u_i))
    st[_RATE_DEMAND] = math.sqrt(demand2)  # what it would turn at without the rate limit
    st[_RATE_AHEAD] = max(ahead, st[_RATE_DEMAND])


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
        self.tau_s = tau_s
        self.deflection_wp_m = np.zeros(3)
        self.point_wp_m = np.zeros(3)
        # the low-pass gain, primed (the next update filters), the tool point filtered too
        self.flags = np.array([dt_s / (tau_s + dt_s), 0.0, 0.0])

    alpha = property(lambda self: float(self.flags[0]))
    filter_tool_point = property(lambda self: bool(self.flags[2]))

    @property
    def lag_s(self) -> float:
        """How far the point lags the ball in time (a first-order low-pass delays a ramp by τ)."""
        return self.tau_s if self.filter_tool_point else 0.0

    def reset(self, *, filter_tool_point: bool = False) -> None:
        """A new move: the next update sets the filter instead of filtering towards it."""
        self.flags[1], self.flags[2] = 0.0, float(filter_tool_point)

    def update(
        self,
        tool_point_wp_m: np.ndarray,
        force_wp_n: np.ndarray,
        compliance_m_n: float,
        weight_wp_n: np.ndarray | None = None,
    ) -> np.ndarray:
        """The contact point (3,) [m, workpiece frame]. force_wp_n: measured contact force (tool
        on workpiece), workpiece axes [N]; weight_wp_n: the weight hanging on the compliance
        m·g, workpiece axes [N] (taken in with `filter_tool_point` only)."""
        out = np.empty(3)
        _contact_point_into(
            self.flags, np.asarray(tool_point_wp_m, dtype=float),
            np.asarray(force_wp_n, dtype=float), compliance_m_n,
            _NO_WEIGHT if weight_wp_n is None else np.asarray(weight_wp_n, dtype=float),
            self.deflection_wp_m, self.point_wp_m, out,
        )  # fmt: skip
        return out


_NO_WEIGHT = np.zeros(3)


@numba.njit(cache=True)
def _contact_point_into(flags, tool_point, force, c, weight, d, p, out):
    """`ContactPointFilter.update`: its state d, p (and `flags`' primed) in place."""
    a = flags[0] if flags[1] != 0.0 else 1.0
    flags[1] = 1.0
    filter_tool_point = flags[2] != 0.0
    for i in range(3):
        if filter_tool_point:
            p[i] += a * (tool_point[i] - (force[i] - weight[i]) * c - p[i])
        else:
            d[i] += a * (force[i] * c - d[i])
            p[i] = tool_point[i] - d[i]
        out[i] = p[i]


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
        alpha = dt_s / (tau_s + dt_s)
        alpha_down = dt_s / ((tau_s if tau_down_s is None else tau_down_s) + dt_s)
        # the value, then its constants (the compiled update reads them)
        self.state = np.array([1.0, alpha, alpha_down, rate_fraction, minimum])

    value = property(lambda self: float(self.state[0]))
    alpha = property(lambda self: float(self.state[1]))

    def update(self, rate_demand_rad_s: float, max_rate_rad_s: float) -> float:
        return override_update(self.state, rate_demand_rad_s, max_rate_rad_s)


@numba.njit(cache=True)
def override_update(state, rate_demand_rad_s, max_rate_rad_s):
    """`SpeedOverride.update` on its state (value, α up, α down, rate fraction, minimum)."""
    value, alpha, alpha_down, rate_fraction, minimum = state
    limit = rate_fraction * max_rate_rad_s
    if rate_demand_rad_s <= 0.0:
        target = 1.0
    else:
        target = min(1.0, value * limit / rate_demand_rad_s)
    target = max(minimum, target)
    a = alpha_down if target < value else alpha  # slow down faster
    state[0] = value + a * (target - value)
    return state[0]


# --- the stage in one compiled pass (the controller's tick) -----------------------------------
TRACK_NO_CONTACT, TRACK_STALLED, TRACK_TURNED = 0, 1, 2


@numba.njit(cache=True)
def track_stage(
    cp_flags, cp_d, cp_p, has_stall, stall_trail, stall_state, stall_consts, cfg, e_t, e_n, mask,
    st, ff, p_last, basis, trail, cx, cP, cflags, cconsts, override, R_w_wp, R, wrench, p_tp_wp,
    contact, force_n, v_tan, compliance, weight_n, max_rate, dt, w, stall_out,
):  # fmt: skip
    """The tracking stage of one tick: the contact point (`ContactPointFilter`) from the tool
    point in the workpiece frame and the force, the stall watch (`stall.stall_update`, out:
    stalled, blocked, speed), the tracker's turn added to w (3,) in place and the speed
    override (`override_update`). weight_n: the weight hanging on the compliance (−m g) [N].
    Returns TRACK_NO_CONTACT (the trails reset), TRACK_STALLED (the frame held) or
    TRACK_TURNED. The states are the objects' arrays (`FrameTracker.arrays`, …), in place."""
    R_wp_task = np.empty((3, 3))  # task axes in the workpiece frame: R_w_wpᵀ R
    for i in range(3):
        for j in range(3):
            R_wp_task[i, j] = (
                R_w_wp[0, i] * R[0, j] + R_w_wp[1, i] * R[1, j] + R_w_wp[2, i] * R[2, j]
            )
    f_task = wrench[:3]
    f_wp = np.empty(3)  # the force in workpiece axes (the deflection F / K_c there)
    for i in range(3):
        f_wp[i] = (
            R_wp_task[i, 0] * f_task[0] + R_wp_task[i, 1] * f_task[1] + R_wp_task[i, 2] * f_task[2]
        )
    weight = np.zeros(3)
    if cp_flags[2] != 0.0:  # m·g in workpiece axes: −9.81 m × R_w_wpᵀ e_z
        for i in range(3):
            weight[i] = weight_n * R_w_wp[2, i]
    p_contact = np.empty(3)
    _contact_point_into(cp_flags, p_tp_wp, f_wp, compliance, weight, cp_d, cp_p, p_contact)
    if not contact:
        _reset_trail(cfg, st, cx, cP, cflags)
        stall_state[:] = 0.0
        return TRACK_NO_CONTACT
    if has_stall:
        stall_update(stall_trail, stall_state, stall_consts, p_contact, v_tan, force_n, stall_out)
        if stall_out[0] != 0.0:  # the measured tangent is noise now: hold the frame
            _reset_trail(cfg, st, cx, cP, cflags)
            st[ANGLE_ERROR] = 0.0
            return TRACK_STALLED
    turn = np.empty(3)
    _tracker_update(
        cfg, e_t, e_n, mask, st, ff, p_last, basis, trail, cx, cP, cflags, cconsts, p_contact,
        R_wp_task, f_task, dt, v_tan, turn,
    )  # fmt: skip
    override_update(override, st[_RATE_AHEAD], max_rate)
    for i in range(3):
        w[i] += turn[i]
    return TRACK_TURNED
