"""A 6-axis force/torque sensor like a real one, wrapped around MuJoCo's ideal force/torque sensor.

MuJoCo's `force`/`torque` sensors give the exact wrench across the measuring plane, the payload's
weight included (so the weight seen in the sensor frame already turns with the wrist). A real
strain-gauge sensor adds, per component:

- a **bias**: a zero offset that is different every time the sensor is powered / remounted (drawn
  per run from the seed), which is why a controller tares in free air;
- a slow **drift** of that offset (warm-up, temperature), here a random walk;
- white **noise** at the resolution of the electronics;
- a finite **bandwidth**: the sensor's digital low-pass (first order, at the physics rate).

Defaults are the class of an ATI Gamma SI-130-10 with a Net F/T box, the common six-axis sensor on
arms of this size. From its published specification: range Fx, Fy ±130 N, Fz ±400 N, Tx, Ty, Tz
±10 N·m; resolution 1/40 N (Fx, Fy), 1/20 N (Fz), 1/800 N·m (torques). The noise RMS is taken
equal to one resolution count. Bias and drift are not data-sheet figures: the unloaded offset is
drawn within ±2 % of range (what a mounted, un-tared Gamma typically shows), the drift is a random
walk of 0.01 N/√s (0.5 mN·m/√s), about 0.1 N over a 100 s run. The Net F/T low-pass is
configurable; 200 Hz is used (a first-order lag of 0.8 ms).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

# ATI Gamma SI-130-10: ranges [N, N, N, N·m, N·m, N·m] and Net F/T resolution (one count)
GAMMA_RANGE = (130.0, 130.0, 400.0, 10.0, 10.0, 10.0)
GAMMA_RESOLUTION = (1 / 40, 1 / 40, 1 / 20, 1 / 800, 1 / 800, 1 / 800)
# standard normals drawn per call of the generator (rows of 6): a `normal(size=6)` call costs
# ~2.5 µs, a row served from a block ~0.5 µs; a block gives the same values in the same order
NORMAL_BLOCK_ROWS = 256


class PeriodModel(NamedTuple):
    """The sensor over one control period of N physics steps, for compiled code: the filter's
    state (6,), its decay over the N steps and the weight of each step's row (N,), the offset's
    state (6,) and its RMS drift per period (6,), the white noise's RMS (6,)."""

    filtered: np.ndarray
    decay_n: float
    weights: np.ndarray
    bias: np.ndarray
    drift_step: np.ndarray
    noise: np.ndarray


@numba.njit(cache=True)
def lowpass_drift_read(
    filtered, decay_n, weights, bias, drift_step, noise, rows, drift_normals, noise_normals, out
):  # fmt: skip
    """One period of the sensor (a `PeriodModel`'s fields first), its state edited in place: the
    low-pass over the period's rows (N, 6) in one product, f ← cᴺ f + Σₖ a cᴺ⁻¹⁻ᵏ wₖ
    (c = 1 − a); the offset's drift, bias += drift_step · n₁; the reading,
    out = f + bias + noise · n₂ (`FTSensor.sample` per row, then `advance`, then `reading`).
    The model's fields go one by one: a tuple argument costs numba's dispatch ~1.7 µs more."""
    for j in range(6):
        acc = 0.0
        for k in range(rows.shape[0]):
            acc += weights[k] * rows[k, j]
        filtered[j] = decay_n * filtered[j] + acc
        bias[j] = bias[j] + drift_step[j] * drift_normals[j]
        out[j] = filtered[j] + bias[j] + noise[j] * noise_normals[j]


@dataclass(frozen=True)
class FTSensorOptions:
    """The sensor's imperfections. `scale` multiplies every one of them (0 = the ideal sensor)."""

    noise_rms: tuple[float, ...] = GAMMA_RESOLUTION  # (6,) white noise per component
    bias_fraction_of_range: float = 0.02  # per-run offset, uniform in ± this × range
    drift_force_n_sqrt_s: float = 0.01  # random walk of the force offset
    drift_torque_nm_sqrt_s: float = 0.0005  # random walk of the torque offset
    bandwidth_hz: float = 200.0  # first-order low-pass; 0 = none
    scale: float = 1.0
    seed: int = 0

    @staticmethod
    def ideal() -> FTSensorOptions:
        return FTSensorOptions(scale=0.0)


class FTSensor:
    """Turns the exact wrench at the measuring plane into what the sensor electronics report.

    `sample(w_true, dt)` runs the filter over one physics step, `advance(dt)` lets the offset
    drift, `reading()` returns the filtered value plus offset and noise. A cell's control period
    runs all three in compiled code on `period_model` (`lowpass_drift_read`).
    """

    def __init__(self, options: FTSensorOptions) -> None:
        self.options = options
        self._range = np.array(GAMMA_RANGE)
        self.reset()

    def reset(self) -> None:
        o = self.options
        self._rng = np.random.default_rng(o.seed)
        s = o.scale
        self.bias = s * o.bias_fraction_of_range * self._range * self._rng.uniform(-1, 1, 6)
        self._drift_per_sqrt_s = s * np.array(
            [o.drift_force_n_sqrt_s] * 3 + [o.drift_torque_nm_sqrt_s] * 3
        )
        self._noise = s * np.asarray(o.noise_rms, dtype=float)
        self._filtered: np.ndarray | None = None
        self._ideal = s == 0.0
        self._drift_for: float | None = None
        self._normals = np.empty((0, 6))  # drawn lazily: the bias above comes first
        self._normal_next = 0

    def _standard_normal6(self) -> np.ndarray:
        """(6,) the generator's next six standard normals, served from a block: the stream and
        its order are those of one `normal(size=6)` per call."""
        i = self._normal_next
        if i == len(self._normals):
            self._normals = self._rng.standard_normal((NORMAL_BLOCK_ROWS, 6))
            i = 0
        self._normal_next = i + 1
        return self._normals[i]

    def sample(self, w_true: np.ndarray, dt_s: float) -> None:
        """One physics step of the low-pass on the true wrench."""
        bw = self.options.bandwidth_hz
        if self._filtered is None or self._ideal or bw <= 0:
            self._filtered = w_true.copy()
            return
        a = 1.0 - np.exp(-dt_s * 2 * np.pi * bw)  # exact discrete first-order lag
        self._filtered += a * (w_true - self._filtered)

    def advance(self, dt_s: float) -> None:
        """Let the offset drift over dt (once per control period)."""
        if not self._ideal:
            self.bias = self.bias + self._drift_step_for(dt_s) * self._standard_normal6()

    def _drift_step_for(self, dt_s: float) -> np.ndarray:
        """(6,) the offset's RMS drift over dt, computed once per period length."""
        if self._drift_for != dt_s:
            self._drift_step = self._drift_per_sqrt_s * np.sqrt(dt_s)
            self._drift_for = dt_s
        return self._drift_step

    def period_model(self, n: int, dt_s: float, period_s: float) -> PeriodModel:
        """The arrays of one control period of N physics steps in compiled code
        (`lowpass_drift_read`, which edits the state in place): the filter over the period's
        rows, the offset's drift, the reading. The ideal sensor and an unfiltered one are the
        same formula (the last row alone, no offset or noise), so a run takes one path. The
        model shares the sensor's state arrays: make it again after `reset` or `advance`."""
        if self._filtered is None:
            raise RuntimeError("the F/T sensor needs a first sample (`sample`) before a period")
        bw = self.options.bandwidth_hz
        if self._ideal or bw <= 0:
            weights, decay_n = np.zeros(n), 0.0
            weights[-1] = 1.0
        else:
            c = float(np.exp(-dt_s * 2 * np.pi * bw))  # per step, as in `sample`
            weights, decay_n = (1.0 - c) * c ** np.arange(n - 1, -1, -1), c**n
        return PeriodModel(
            self._filtered, decay_n, weights, self.bias, self._drift_step_for(period_s),
            self._noise,
        )  # fmt: skip

    def draw_normals(self) -> tuple[np.ndarray, np.ndarray]:
        """This period's standard normals for the drift and the noise, in that order."""
        return self._standard_normal6(), self._standard_normal6()

    def reading(self, w_true_now: np.ndarray) -> np.ndarray:
        """(6,) what the sensor reports: filtered wrench + offset + noise."""
        w = w_true_now if self._filtered is None else self._filtered
        if self._ideal:
            return w.copy()
        return w + self.bias + self._noise * self._standard_normal6()
