"""The deburring process: a ball burr cutter removing a burr along an edge (plant side only).

Geometry. The burr stands out of the nominal edge along its outward normal n with height h(s)
over the arc length s of the edge, and a width b (`burr_width_m`) across it: a height map, one
cell per 0.2 mm. The cutter is a sphere of radius r at the tool point; at an along-edge offset
Δs from its centre its surface reaches down to c_n − √(r² − a² − Δs²) along n, where c_n is the
centre's distance from the nominal edge and a its offset across the edge beyond the burr's width.

The burr is material in contact: it carries the cutter until it is cut.
* Contact. The uncut burr is a MuJoCo body (`scenes/cell_mjcf.py: burr_contact_xml`, a box only
  the tool tip touches) that this process puts under the cutter every control period, its top at
  the burr's *support*: the lowest the cutter's lowest point can be without entering the uncut
  burr at its current place. So the burr pushes back with a stiff contact force F_b along n
  (MuJoCo's soft contact with the part edge's stiffness, the cell's friction µ), and the normal
  force the controller regulates is carried by the burr and the nominal edge together — by the
  burr alone while the cutter rides on it.
* Cutting force (power balance). Cutting a section A at feed v_f removes Q = A·v_f of material
  per second; the spindle delivers the power u·Q (u the specific cutting energy) at the cutter's
  surface speed ω·r, so the tangential force is F_t = u·A·v_f/(ω·r), the textbook model, against
  the feed. A is the burr just ahead of the cutter down to its lowest point; v_f the speed along
  the edge at which the robot carries the cutter (its mount: the cutter's own µm jitter on the
  compliance is not feed — taken per control period it would act as a delayed damper and
  oscillate, as would a force taken from the volume removed per period). Plunging without feed
  gives no net force (the spindle's torque). The cut's thrust is F_n = k_n·F_t along n (k_n the
  process's normal/tangential force ratio): the burr contact carries it where the cutter rides;
  what it does not carry is applied as a force. The tooth-passing ripple multiplies both by
  1 + a·sin(2π f_z t) with f_z = teeth · spindle speed.
* Removal (the thrust limits the rate). The same balance read backwards: a thrust F_n cuts
  Q = F_n·ω·r/(k_n·u). So in a period dt the cutter removes at most
      ΔV = κ·F·dt,   κ = ω·r / (k_n·u)   [m³ per N·s],
  F the normal force it presses on the part with (the part's contact, the burr's and the thrust
  applied: on the edge all of it can go into the burr before the cutter lifts off). It sinks into
  the burr by the depth ε whose shell between its surface and the surface ε deeper holds ΔV:
  cells are cut to the sunk surface, never below the nominal edge and never deeper than the
  cutter's lowest point above it (it cannot sink through the part).

Consequence (the residual burr). Feeding at v_f along a burr of height h while pressed with the
normal force F_N, the cutter can take the depth a = κ·F_N / (b·v_f) when it rides on the burr;
where a ≥ h it cuts down to the nominal edge (then the edge carries F_N − k_n·F_t),
elsewhere it rides up and leaves the residual h − κ·F_N/(b·v_f): more at a higher feed or a lower
force. With the preset's steel (u = 2 J/mm³), 12 000 rpm, r = 6 mm, k_n = 0.5: κ = 7.5 mm³/(N·s),
so 15 N removes 113 mm³/s, a 2 × 2 mm burr section at up to 28 mm/s. While riding, F_t = F_N/k_n
whatever the feed. Cutting-force setpoint: the feed law regulates the force resisting the feed
that the tool exerts on the part — F_t *plus* the contact friction on the edge and on the burr
(µ·F_N); the normal setpoint is the whole normal contact force, the burr's push-back included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from scenes.workpiece import Seam

_MAP_SPACING_M = 0.2e-3  # burr map resolution along the edge
_SEARCH_CELLS = 10  # half-width of the nearest-cell search around the last one (2 mm)


@dataclass(frozen=True)
class CuttingParams:
    specific_energy_j_m3: float = 2.0e9  # u: steel ≈ 2–3 J/mm³, aluminium ≈ 0.7 J/mm³
    spindle_rpm: float = 12000.0
    normal_ratio: float = 0.5  # k_n: thrust / tangential cutting force (milling K_r/K_t ≈ 0.3–0.6)
    teeth: int = 6
    ripple_fraction: float = 0.1  # amplitude of the tooth-passing force ripple
    burr_width_m: float = 0.002  # burr extent across the edge (the cutter covers it)

    @property
    def omega_rad_s(self) -> float:
        return self.spindle_rpm * 2.0 * math.pi / 60.0

    @property
    def tooth_frequency_hz(self) -> float:
        return self.teeth * self.spindle_rpm / 60.0

    @property
    def removal_m3_per_n_s(self) -> float:
        """κ = ω·r/(k_n·u) per metre of cutter radius: times r, the volume a newton of thrust
        removes per second."""
        if self.normal_ratio <= 0.0:
            return math.inf  # no thrust: nothing limits the rate (the cut is geometric)
        return self.omega_rad_s / (self.normal_ratio * self.specific_energy_j_m3)


class BurrMap:
    """The burr height along an edge: arc length s [m] → h [m], plus the edge's local frame."""

    def __init__(self, seam: Seam) -> None:
        p = np.asarray(seam.points_m)
        s_seam = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        n = max(2, math.ceil(s_seam[-1] / _MAP_SPACING_M) + 1)
        self.s_m = np.linspace(0.0, s_seam[-1], n)
        self.spacing_m = float(self.s_m[1] - self.s_m[0])
        interp = lambda a: np.column_stack(  # noqa: E731
            [np.interp(self.s_m, s_seam, a[:, k]) for k in range(a.shape[1])]
        )
        self.points_m = interp(p)
        t = interp(np.asarray(seam.tangents))
        self.tangents = t / np.linalg.norm(t, axis=1, keepdims=True)
        nrm = interp(np.asarray(seam.normals))
        self.normals = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
        self.initial_m = np.interp(self.s_m, s_seam, np.asarray(seam.burr_height_m))
        self.initial_m.setflags(write=False)
        self.height_m = self.initial_m.copy()

    def reset(self) -> None:
        self.height_m[:] = self.initial_m


class CuttingProcess:
    """Per control period: cut the burr under the cutter at the rate its thrust allows, return
    the cutting force on the tool, and place the uncut burr's support for the next period. The
    period is one compiled pass (`cut_period`) over the burr map's arrays and the process's
    state array; this class holds them and names their values."""

    def __init__(self, burr: BurrMap, params: CuttingParams, cutter_radius_m: float) -> None:
        self.burr = burr
        self.params = params
        self.radius_m = cutter_radius_m
        k_force = params.specific_energy_j_m3 / (params.omega_rad_s * cutter_radius_m)
        self.kappa_m3_per_n_s = params.removal_m3_per_n_s * cutter_radius_m  # κ = ω r/(k_n u)
        # (the constants of `cut_period`, in its order)
        self._constants = np.array(
            [
                cutter_radius_m, params.burr_width_m, k_force, self.kappa_m3_per_n_s,
                params.normal_ratio, burr.spacing_m * params.burr_width_m,  # m³ per m of height
                math.ceil(cutter_radius_m / burr.spacing_m) + 1, _SEARCH_CELLS,
            ]
        )  # fmt: skip
        self._state = np.zeros(_STATE_WIDTH)
        self._force = np.zeros(3)
        self._support_origin = np.zeros(3)
        self._support_axes = np.zeros((3, 3))  # rows t, n, t × n
        self.reset()

    def reset(self) -> None:
        self.burr.reset()
        self._state[:] = 0.0
        self.support_pose: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def removed_volume_m3(self) -> float:
        return float(self._state[_REMOVED])

    @property
    def thrust_n(self) -> float:
        """The thrust applied as a force (beyond the burr contact's) [N]."""
        return float(self._state[_THRUST])

    def update(
        self,
        p_cutter_wp_m: np.ndarray,
        p_mount_wp_m: np.ndarray,
        f_contact_wp_n: np.ndarray,
        f_burr_wp_n: np.ndarray,
        dt_s: float,
    ) -> np.ndarray:
        """Cutter centre and where the robot holds it (the tool point without the compliance's
        deflection), workpiece frame; the mean contact force on the cutter over the period that
        just ended — all of it (part and burr) and the burr's alone, workpiece axes → the cutting
        force on the tool (3,), workpiece axes, without ripple. Removes what it cut from the map
        and sets `support_pose` for the next period (the pose (origin, R = [t n t×n]) of the burr
        body, workpiece frame, or None when there is no burr under the cutter)."""
        b = self.burr
        supported = cut_period(
            b.points_m, b.tangents, b.normals, b.s_m, b.height_m, self._constants, self._state,
            _vector(p_cutter_wp_m), _vector(p_mount_wp_m), _vector(f_contact_wp_n),
            _vector(f_burr_wp_n), float(dt_s), self._force, self._support_origin,
            self._support_axes,
        )  # fmt: skip
        self.support_pose = (
            (self._support_origin.copy(), self._support_axes.T.copy()) if supported else None
        )
        return self._force.copy()

    def ripple(self, t_s: np.ndarray) -> np.ndarray:
        """Tooth-passing factor 1 + a·sin(2π f_z t) at the physics steps' times."""
        p = self.params
        return 1.0 + p.ripple_fraction * np.sin(2.0 * math.pi * p.tooth_frequency_hz * t_s)


# the process's state array: the robot's last mount point is known (1.0) and where it was; the
# thrust applied as a force [N]; the volume removed so far [m³]; the map cell nearest the cutter
_HAS_PREV, _P_PREV, _THRUST, _REMOVED, _HINT = 0, 1, 4, 5, 6
_STATE_WIDTH = 7


def _vector(v) -> np.ndarray:
    """(3,) float64, contiguous (one compiled signature)."""
    return np.ascontiguousarray(v, dtype=np.float64)


@numba.njit(cache=True)
def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@numba.njit(cache=True)
def _sum(a):
    """numpy's own (pairwise) summation, so that the compiled period adds up as `ndarray.sum`."""
    n = a.shape[0]
    if n < 8:
        res = 0.0
        for v in a:
            res += v
        return res
    if n <= 128:
        r = a[:8].copy()
        m = n - n % 8
        for i in range(8, m, 8):
            for j in range(8):
                r[j] += a[i + j]
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for i in range(m, n):
            res += a[i]
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _sum(a[:n2]) + _sum(a[n2:])


@numba.njit(cache=True)
def _nearest_in(points, p, lo, hi):
    best, best_d2 = lo, np.inf
    for k in range(lo, hi):
        dx, dy, dz = points[k, 0] - p[0], points[k, 1] - p[1], points[k, 2] - p[2]
        d2 = dx * dx + dy * dy + dz * dz
        if d2 < best_d2:
            best, best_d2 = k, d2
    return best


@numba.njit(cache=True)
def nearest_cell(points, p, hint, search):
    """The map cell nearest to p, searched within ±search of hint: the cutter moves at most
    0.4 mm per 4 ms period at 100 mm/s, two cells, so ±`_SEARCH_CELLS` find it (the whole map is
    searched when the nearest lies at the window's edge: a first call, or a jump)."""
    n = points.shape[0]
    lo, hi = max(0, hint - search), min(n, hint + search + 1)
    i = _nearest_in(points, p, lo, hi)
    if (i == lo or i == hi - 1) and (lo > 0 or hi < n):
        i = _nearest_in(points, p, 0, n)
    return i


@numba.njit(cache=True)
def _interp(x, xp, fp):
    """numpy's `interp` at one x (xp increasing)."""
    n = xp.shape[0]
    if x > xp[n - 1]:
        return fp[n - 1]
    if x < xp[0]:
        return fp[0]
    j = np.searchsorted(xp, x, side="right") - 1  # xp[j] ≤ x < xp[j + 1], as numpy finds it
    if j == n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    y = slope * (x - xp[j]) + fp[j]
    if math.isnan(y):
        y = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(y) and fp[j] == fp[j + 1]:
            y = fp[j]
    return y


@numba.njit(cache=True)
def _cut(height, lo, inside, reach, lowest, dv, cell_volume):
    """Sink the cutter's surface (`reach` along n per cell inside its footprint, which starts at
    cell lo) by the depth that removes dv [m³], at most until its lowest point (`lowest` above
    the nominal edge) reaches the edge; returns the volume removed."""
    k = reach.shape[0]
    h = np.empty(k)
    j = 0
    for c in range(inside.shape[0]):
        if inside[c]:
            h[j] = height[lo + c]
            j += 1
    if not (h > 0.0).any():
        return 0.0
    eps_max = max(lowest, 0.0)
    # removed height per cell at sinking depth ε: clip(h − reach + ε, 0, h), piecewise linear
    eps = np.unique(np.minimum(np.concatenate((reach - h, reach, np.array([eps_max]))), eps_max))
    vol = np.empty(eps.shape[0])
    row = np.empty(k)
    for e in range(eps.shape[0]):
        for c in range(k):
            row[c] = min(max(h[c] - reach[c] + eps[e], 0.0), h[c])
        vol[e] = _sum(row) * cell_volume
    e = _interp(min(dv, vol[-1]), vol, eps)
    new = np.minimum(h, np.maximum(reach - e, 0.0))
    removed = _sum(h - new) * cell_volume
    j = 0
    for c in range(inside.shape[0]):
        if inside[c]:
            height[lo + c] = new[j]
            j += 1
    return removed


@numba.njit(cache=True)
def _support(height, lo, chord2, points, t, n, i, along, a2, r, origin, axes):
    """The uncut burr's top under the cutter: the burr body's pose (origin, axes rows t, n,
    t × n), workpiece frame, whose top face is the lowest the cutter's lowest point can be
    without entering the burr; False when there is no burr there (the edge carries it).
    chord2: r² − a² − Δs² per cell of the footprint, which starts at cell lo."""
    top = -np.inf
    for c in range(chord2.shape[0]):
        if chord2[c] > 0.0 and height[lo + c] > 0.0:
            top = max(top, height[lo + c] + math.sqrt(chord2[c]))
    if top == -np.inf:
        return False
    top -= math.sqrt(r * r - a2)
    if top <= 0.0:
        return False
    for k in range(3):
        origin[k] = points[i, k] + along * t[k] + top * n[k]
        axes[0, k], axes[1, k] = t[k], n[k]
    axes[2, 0] = t[1] * n[2] - t[2] * n[1]
    axes[2, 1] = t[2] * n[0] - t[0] * n[2]
    axes[2, 2] = t[0] * n[1] - t[1] * n[0]
    return True


@numba.njit(cache=True)
def cut_period(
    points, tangents, normals, s_m, height, constants, state, p_cutter, p_mount, f_contact,
    f_burr, dt, force, origin, axes,
):  # fmt: skip
    """One period of `CuttingProcess.update` (the module's docstring has the model): the
    cutter's footprint on the map, the section it engages, the cut its thrust allows (height
    edited in place), the burr's support for the next period (origin, axes; returns whether
    there is one) and the cutting force on the tool (force, workpiece axes)."""
    r, width, k_force, kappa, normal_ratio, cell_volume = constants[:6]
    half_cells, search = int(constants[6]), int(constants[7])
    has_prev = state[_HAS_PREV] > 0.0
    p_prev = state[_P_PREV : _P_PREV + 3].copy()
    state[_P_PREV : _P_PREV + 3] = p_mount
    state[_HAS_PREV] = 1.0
    thrust_prev = state[_THRUST]
    state[_THRUST] = 0.0
    force[:] = 0.0
    # the footprint: nearest cell, the cutter's centre off the nominal edge (c_n), along it and
    # across it beyond the burr's half-width (a); none when it passes beside the burr
    i = nearest_cell(points, p_cutter, int(state[_HINT]), search)
    state[_HINT] = i
    rel = p_cutter - points[i]
    t, n = tangents[i], normals[i]
    c_n = _dot3(rel, n)
    along = _dot3(rel, t)
    across = math.sqrt(max(_dot3(rel, rel) - c_n * c_n - along * along, 0.0))
    a = max(across - 0.5 * width, 0.0)
    if a >= r:
        return False
    a2 = a * a
    lo, hi = max(0, i - half_cells), min(s_m.shape[0], i + half_cells + 1)
    ds = s_m[lo:hi] - (s_m[i] + along)
    chord2 = r * r - a2 - ds * ds
    inside = chord2 > 0.0
    lowest = c_n - math.sqrt(r * r - a2)  # the cutter's lowest point above the nominal edge
    v_along = 0.0
    if has_prev:
        v_along = _dot3(p_mount - p_prev, t) / dt
    # the section the cutter is engaging: the burr just ahead of it down to its lowest point
    # (read before this period's cut)
    peak = 0.0
    for c in range(hi - lo):
        if inside[c] and ((ds[c] > 0.0) if v_along >= 0.0 else (ds[c] < 0.0)):
            peak = max(peak, height[lo + c])
    section = peak - max(lowest, 0.0)
    # the normal force it presses on the part with (on the edge it could all go into the burr)
    f_press = max(_dot3(f_contact, n), 0.0) + thrust_prev
    if f_press > 0.0 and inside.any():
        reach = c_n - np.sqrt(chord2[inside])
        state[_REMOVED] += _cut(
            height, lo, inside, reach, lowest, kappa * f_press * dt, cell_volume
        )  # fmt: skip
    supported = _support(height, lo, chord2, points, t, n, i, along, a2, r, origin, axes)
    if not has_prev or section <= 0.0:
        return supported
    f_t = k_force * section * width * abs(v_along)  # u·A·v/(ω r)
    # the thrust k_n·F_t: what the burr's contact does not already carry
    f_b = max(_dot3(f_burr, n), 0.0)
    thrust = max(normal_ratio * f_t - f_b, 0.0)
    state[_THRUST] = thrust
    sign = 1.0 if v_along >= 0.0 else -1.0
    for k in range(3):
        force[k] = -f_t * (sign * t[k]) + thrust * n[k]
    return supported
