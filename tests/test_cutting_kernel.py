"""The cutting process's compiled period (`cutting.cut_period`) against the numpy model it
replaced, kept here as the reference: the same burr map, forces, support poses and removed
volume, bit for bit, along randomised passes over a seam (riding, cutting, lifting off, passing
beside the burr, jumping along the edge)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from scenes.workpiece import Seam
from scenes.workpieces import build_workpiece
from server.cell.cutting import _SEARCH_CELLS, BurrMap, CuttingParams, CuttingProcess

CUTTER_R = 0.006
DT = 0.004


def _dot3(a: np.ndarray, b: np.ndarray) -> float:
    """a · b summed left to right, as the kernel does. Not `a @ b`: numpy hands that to BLAS,
    whose kernel is chosen for the CPU at run time (OpenBLAS's AVX-512 one fuses the multiply and
    the add), so its last bit differs between machines: here on a third of random 3-vectors."""
    return float(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


class NumpyCuttingProcess:
    """`CuttingProcess` as numpy array code, one call per step of the model (the reference)."""

    def __init__(self, burr: BurrMap, params: CuttingParams, cutter_radius_m: float) -> None:
        self.burr, self.params, self.radius_m = burr, params, cutter_radius_m
        self._k_force = params.specific_energy_j_m3 / (params.omega_rad_s * cutter_radius_m)
        self.kappa_m3_per_n_s = params.removal_m3_per_n_s * cutter_radius_m
        self._half_cells = math.ceil(cutter_radius_m / burr.spacing_m) + 1
        self._cell_volume = burr.spacing_m * params.burr_width_m
        self._hint, self._p_prev, self.removed_volume_m3 = 0, None, 0.0
        self.support_pose = None
        self.thrust_n = 0.0

    def _nearest(self, p_m, hint):
        b = self.burr
        lo, hi = max(0, hint - _SEARCH_CELLS), min(len(b.s_m), hint + _SEARCH_CELLS + 1)
        i = lo + int(np.argmin(np.sum((b.points_m[lo:hi] - p_m) ** 2, axis=1)))
        if i in (lo, hi - 1) and (lo > 0 or hi < len(b.s_m)):
            i = int(np.argmin(np.sum((b.points_m - p_m) ** 2, axis=1)))
        return i

    def _footprint(self, p):
        b = self.burr
        i = self._hint = self._nearest(p, self._hint)
        rel = p - b.points_m[i]
        n, t = b.normals[i], b.tangents[i]
        c_n, along = _dot3(rel, n), _dot3(rel, t)
        across = math.sqrt(max(_dot3(rel, rel) - c_n * c_n - along * along, 0.0))
        a = max(across - 0.5 * self.params.burr_width_m, 0.0)
        if a >= self.radius_m:
            return None
        lo, hi = max(0, i - self._half_cells), min(len(b.s_m), i + self._half_cells + 1)
        return i, c_n, along, a * a, slice(lo, hi)

    def update(self, p_cutter, p_mount, f_contact, f_burr, dt_s):
        p_prev, self._p_prev = self._p_prev, p_mount.copy()
        thrust_prev, self.thrust_n = self.thrust_n, 0.0
        fp = self._footprint(p_cutter)
        if fp is None:
            self.support_pose = None
            return np.zeros(3)
        i, c_n, along, a2, sl = fp
        b, r = self.burr, self.radius_m
        t, n = b.tangents[i], b.normals[i]
        ds = b.s_m[sl] - (b.s_m[i] + along)
        chord2 = r * r - a2 - ds * ds
        inside = chord2 > 0.0
        lowest = c_n - math.sqrt(r * r - a2)
        v_along = 0.0 if p_prev is None else _dot3(p_mount - p_prev, t) / dt_s
        ahead = (ds > 0.0) if v_along >= 0.0 else (ds < 0.0)
        section = float(np.max(b.height_m[sl][ahead & inside], initial=0.0)) - max(lowest, 0.0)
        f_press = max(_dot3(f_contact, n), 0.0) + thrust_prev
        if f_press > 0.0 and inside.any():
            self._cut(sl, inside, c_n - np.sqrt(chord2[inside]), lowest,
                      self.kappa_m3_per_n_s * f_press * dt_s)  # fmt: skip
        self.support_pose = self._support(i, along, a2, sl)
        if p_prev is None or section <= 0.0:
            return np.zeros(3)
        f_t = self._k_force * section * self.params.burr_width_m * abs(v_along)
        f_b = max(_dot3(f_burr, n), 0.0)
        self.thrust_n = max(self.params.normal_ratio * f_t - f_b, 0.0)
        feed_dir = t if v_along >= 0.0 else -t
        return -f_t * feed_dir + self.thrust_n * n

    def _cut(self, sl, inside, reach, lowest, dv):
        h_all = self.burr.height_m[sl]
        h = h_all[inside]
        if not (h > 0.0).any():
            return
        eps_max = max(lowest, 0.0)
        eps = np.unique(np.minimum(np.concatenate([reach - h, reach, [eps_max]]), eps_max))
        vol = np.clip(h[None, :] - reach[None, :] + eps[:, None], 0.0, h[None, :]).sum(axis=1)
        vol *= self._cell_volume
        e = float(np.interp(min(dv, vol[-1]), vol, eps))
        new = np.minimum(h, np.maximum(reach - e, 0.0))
        self.removed_volume_m3 += float((h - new).sum()) * self._cell_volume
        h_all[inside] = new
        self.burr.height_m[sl] = h_all

    def _support(self, i, along, a2, sl):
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
        axes = np.empty((3, 3))
        axes[0], axes[1] = t, n
        mujoco.mju_cross(axes[2], t, n)
        return b.points_m[i] + along * t + top * n, axes.T


def _arc_seam() -> Seam:
    """A burred arc of 80 mm radius over 120°, tilted out of the plane: tangents and normals
    that turn along the seam (the shipped edge is straight)."""
    u = np.linspace(0.0, 2.0 * np.pi / 3.0, 400)
    tilt = 0.2
    p = np.column_stack([0.08 * np.cos(u), 0.08 * np.sin(u), 0.01 * np.sin(3.0 * u)])
    t = np.gradient(p, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    radial = np.column_stack([np.cos(u), np.sin(u), np.full_like(u, tilt)])
    n = radial - np.sum(radial * t, axis=1, keepdims=True) * t
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    h = 0.0005 + 0.0015 * np.sin(np.pi * u / u[-1]) ** 2
    return Seam(p, t, n, False, h)


@pytest.mark.parametrize("seam_of", ["deburr_edge", "tilted_arc"])
def test_the_compiled_period_is_the_numpy_model_bit_for_bit(seam_of):
    seam = build_workpiece("deburr_edge").seam if seam_of == "deburr_edge" else _arc_seam()
    params = CuttingParams()
    compiled = CuttingProcess(BurrMap(seam), params, CUTTER_R)
    reference = NumpyCuttingProcess(BurrMap(seam), params, CUTTER_R)
    seam = reference.burr
    rng = np.random.default_rng(7)
    k, cut_any, beside_any, supported_any = 0, False, False, False
    for _ in range(1500):
        if rng.random() < 0.01:  # a jump along the edge (the whole map searched)
            k = int(rng.integers(0, len(seam.s_m)))
        k = int(np.clip(k + rng.integers(-1, 4), 0, len(seam.s_m) - 1))
        lift = rng.choice([-0.0005, 0.0, 0.0008, 0.0015, 0.004])  # into the burr … off it
        aside = rng.choice([0.0, 0.0, 0.002, 0.009])  # across the edge: beside the burr at 9 mm
        across = np.cross(seam.tangents[k], seam.normals[k])
        p = seam.points_m[k] + (CUTTER_R + lift) * seam.normals[k] + aside * across
        mount = p + rng.normal(0.0, 2e-5, 3)
        f_contact = rng.normal(0.0, 5.0, 3) + 12.0 * seam.normals[k]
        f_burr = rng.choice([0.0, 1.0]) * rng.normal(0.0, 3.0, 3)
        f_a = compiled.update(p, mount, f_contact, f_burr, DT)
        f_b = reference.update(p, mount, f_contact, f_burr, DT)
        np.testing.assert_array_equal(f_a, f_b)
        np.testing.assert_array_equal(compiled.burr.height_m, reference.burr.height_m)
        assert compiled.removed_volume_m3 == reference.removed_volume_m3
        assert compiled.thrust_n == reference.thrust_n
        assert (compiled.support_pose is None) == (reference.support_pose is None)
        if reference.support_pose is not None:
            supported_any = True
            for x, y in zip(compiled.support_pose, reference.support_pose, strict=True):
                np.testing.assert_array_equal(x, y)
        cut_any |= bool(f_b.any())
        beside_any |= aside > 0.008
    assert cut_any and beside_any and supported_any  # every branch of the model was taken
    assert reference.removed_volume_m3 > 0.0
