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

import mujoco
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

    def nearest(self, p_m: np.ndarray, hint: int) -> int:
        """Index of the map cell nearest to p, searched around `hint`: the cutter moves at most
        0.4 mm per 4 ms period at 100 mm/s, two cells, so ±`_SEARCH_CELLS` find it (the whole
        map is searched when the nearest lies at the window's edge: a first call, or a jump)."""
        lo, hi = max(0, hint - _SEARCH_CELLS), min(len(self.s_m), hint + _SEARCH_CELLS + 1)
        d2 = np.sum((self.points_m[lo:hi] - p_m) ** 2, axis=1)
        i = lo + int(np.argmin(d2))
        if i in (lo, hi - 1) and (lo > 0 or hi < len(self.s_m)):  # at the window's edge: search all
            i = int(np.argmin(np.sum((self.points_m - p_m) ** 2, axis=1)))
        return i


class CuttingProcess:
    """Per control period: cut the burr under the cutter at the rate its thrust allows, return
    the cutting force on the tool, and place the uncut burr's support for the next period."""

    def __init__(self, burr: BurrMap, params: CuttingParams, cutter_radius_m: float) -> None:
        self.burr = burr
        self.params = params
        self.radius_m = cutter_radius_m
        self._k_force = params.specific_energy_j_m3 / (params.omega_rad_s * cutter_radius_m)
        self.kappa_m3_per_n_s = params.removal_m3_per_n_s * cutter_radius_m  # κ = ω r/(k_n u)
        self._half_cells = math.ceil(cutter_radius_m / burr.spacing_m) + 1
        self._cell_volume = burr.spacing_m * params.burr_width_m  # m³ per m of height
        self.reset()

    def reset(self) -> None:
        self.burr.reset()
        self._hint, self._p_prev, self.removed_volume_m3 = 0, None, 0.0
        self.support_pose: tuple[np.ndarray, np.ndarray] | None = None
        self.thrust_n = 0.0  # the thrust applied as a force (beyond the burr contact's)

    def _footprint(self, p: np.ndarray):
        """(index, c_n, along offset, a², cell slice) of the cutter at p, or None when it passes
        beside the burr (across the edge farther than r beyond the burr's half-width)."""
        b = self.burr
        i = self._hint = b.nearest(p, self._hint)
        rel = p - b.points_m[i]
        n, t = b.normals[i], b.tangents[i]
        c_n = float(rel @ n)
        along = float(rel @ t)
        across = math.sqrt(max(float(rel @ rel) - c_n * c_n - along * along, 0.0))
        a = max(across - 0.5 * self.params.burr_width_m, 0.0)
        if a >= self.radius_m:
            return None
        lo, hi = max(0, i - self._half_cells), min(len(b.s_m), i + self._half_cells + 1)
        return i, c_n, along, a * a, slice(lo, hi)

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
        and sets `support_pose` for the next period."""
        p_prev, self._p_prev = self._p_prev, p_mount_wp_m.copy()
        thrust_prev, self.thrust_n = self.thrust_n, 0.0
        fp = self._footprint(p_cutter_wp_m)
        if fp is None:
            self.support_pose = None
            return np.zeros(3)
        i, c_n, along, a2, sl = fp
        b, r = self.burr, self.radius_m
        t, n = b.tangents[i], b.normals[i]
        ds = b.s_m[sl] - (b.s_m[i] + along)
        chord2 = r * r - a2 - ds * ds
        inside = chord2 > 0.0
        lowest = c_n - math.sqrt(r * r - a2)  # the cutter's lowest point above the nominal edge
        v_along = 0.0 if p_prev is None else float((p_mount_wp_m - p_prev) @ t) / dt_s
        # the section the cutter is engaging: the burr just ahead of it down to its lowest point
        # (read before this period's cut)
        ahead = (ds > 0.0) if v_along >= 0.0 else (ds < 0.0)
        section = float(np.max(b.height_m[sl][ahead & inside], initial=0.0)) - max(lowest, 0.0)
        # the normal force it presses on the part with (on the edge it could all go into the burr)
        f_press = max(float(f_contact_wp_n @ n), 0.0) + thrust_prev
        if f_press > 0.0 and inside.any():
            self._cut(sl, inside, c_n - np.sqrt(chord2[inside]), lowest,
                      self.kappa_m3_per_n_s * f_press * dt_s)  # fmt: skip
        self.support_pose = self._support(i, along, a2, sl)
        if p_prev is None or section <= 0.0:
            return np.zeros(3)
        f_t = self._k_force * section * self.params.burr_width_m * abs(v_along)  # u·A·v/(ω r)
        # the thrust k_n·F_t: what the burr's contact does not already carry
        f_b = max(float(f_burr_wp_n @ n), 0.0)
        self.thrust_n = max(self.params.normal_ratio * f_t - f_b, 0.0)
        feed_dir = t if v_along >= 0.0 else -t
        return -f_t * feed_dir + self.thrust_n * n

    def _cut(
        self, sl: slice, inside: np.ndarray, reach: np.ndarray, lowest: float, dv: float
    ) -> float:
        """Sink the cutter's surface (`reach` along n per cell inside its footprint) by the depth
        that removes dv [m³], at most until its lowest point (`lowest` above the nominal edge)
        reaches the edge; returns the volume removed."""
        h_all = self.burr.height_m[sl]
        h = h_all[inside]
        if not (h > 0.0).any():
            return 0.0
        eps_max = max(lowest, 0.0)
        # removed height per cell at sinking depth ε: clip(h − reach + ε, 0, h), piecewise linear
        eps = np.concatenate([reach - h, reach, [eps_max]])
        eps = np.unique(np.minimum(eps, eps_max))
        vol = np.clip(h[None, :] - reach[None, :] + eps[:, None], 0.0, h[None, :]).sum(axis=1)
        vol *= self._cell_volume
        e = float(np.interp(min(dv, vol[-1]), vol, eps))
        new = np.minimum(h, np.maximum(reach - e, 0.0))
        removed = float((h - new).sum()) * self._cell_volume
        h_all[inside] = new
        self.burr.height_m[sl] = h_all
        self.removed_volume_m3 += removed
        return removed

    def _support(self, i: int, along: float, a2: float, sl: slice):
        """The uncut burr's top under the cutter: the pose (origin, R = [t n t×n]) of the burr
        body, workpiece frame, whose top face is the lowest the cutter's lowest point can be
        without entering the burr, or None when there is no burr there (the edge carries it)."""
        b, r = self.burr, self.radius_m
        h = b.height_m[sl]
        ds = b.s_m[sl] - (b.s_m[i] + along)
        chord2 = r * r - a2 - ds * ds
        ok = (chord2 > 0.0) & (h > 0.0)
        if not ok.any():
            return None
        top = float(np.max(h[ok] + np.sqrt(chord2[ok]))) - math.sqrt(r * r - a2)
        if top <= 0.0:
            return None
        t, n = b.tangents[i], b.normals[i]
        origin = b.points_m[i] + along * t + top * n
        axes = np.empty((3, 3))  # rows t, n, t × n (mju_cross: np.cross costs ~30× more here)
        axes[0], axes[1] = t, n
        mujoco.mju_cross(axes[2], t, n)
        return origin, axes.T

    def ripple(self, t_s: np.ndarray) -> np.ndarray:
        """Tooth-passing factor 1 + a·sin(2π f_z t) at the physics steps' times."""
        p = self.params
        return 1.0 + p.ripple_fraction * np.sin(2.0 * math.pi * p.tooth_frequency_hz * t_s)
