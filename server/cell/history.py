"""MuJoCo's history buffers as the servo's per-step controls and the sensors' per-step samples.

The servo's position control changes at every physics step of a control period, and the F/T
filter and the contact truth need every step's sensor values. Set and read from Python, each of
the N steps costs its own `mj_step` call plus a control write and a sensor copy — together
about as much as the controller's tick. MuJoCo keeps both per step itself when the model asks:

- an actuator with `nsample` slots and a `delay` reads its control from its ring buffer at
  `time − delay` instead of from `ctrl` (zero-order hold). With N + 1 slots and a delay of
  (N − ½) steps, the step at `t₀ + k·dt` reads the sample stamped `t₀ + (k − N)·dt`: one of the
  N samples MuJoCo pushed during the previous period. `schedule_controls` overwrites those N
  values with the period's controls (their time stamps stay MuJoCo's own), so the period runs
  as MuJoCo's own loop with the same control at each step as a per-step write would give.
- a sensor with `nsample` = N slots and no delay only records: after the period its ring holds
  the N steps' values (`gather_samples`).

One buffer's layout in `mjData.history` (from `actuator_historyadr` / `sensor_historyadr`):
[user, cursor, time stamps (nsample), values (nsample × dim)]; `cursor` is the newest slot and
the slot after it (mod nsample) the oldest. `restamp` re-times a buffer to the clock after the
cell resets its time, so that the next pushes land in order.
"""

from __future__ import annotations

import numba
import numpy as np

_CURSOR, _TIMES = 1, 2  # offsets in one buffer; the values follow the nsample time stamps


@numba.njit(cache=True)
def schedule_controls(history, adr, nsample, rows, ctrl):
    """The period's controls rows (N, nu), step by step, into the N newest samples of each
    actuator's ring (1-wide, at history[adr[j]:]), and the last step's into `ctrl` (so that
    MuJoCo's own pushes, which a copy of the data would replay, hold it)."""
    n = rows.shape[0]
    for j in range(adr.shape[0]):
        a = adr[j]
        newest = int(history[a + _CURSOR])
        values = a + _TIMES + nsample
        for k in range(n):
            history[values + (newest - (n - 1) + k) % nsample] = rows[k, j]
        ctrl[j] = rows[n - 1, j]


@numba.njit(cache=True)
def gather_samples(history, adr, dims, columns, nsample, rows):
    """Each sensor's nsample samples, oldest first, into rows (nsample, W): sensor s (at
    history[adr[s]:], dims[s] wide) fills the columns from columns[s] on."""
    for s in range(adr.shape[0]):
        a = adr[s]
        dim = dims[s]
        oldest = int(history[a + _CURSOR]) + 1
        values = a + _TIMES + nsample
        for k in range(nsample):
            slot = values + ((oldest + k) % nsample) * dim
            for c in range(dim):
                rows[k, columns[s] + c] = history[slot + c]


@numba.njit(cache=True)
def restamp(history, adr, nsample, time_s, dt_s):
    """Each buffer's samples stamped one step apart up to one step before `time_s` (as
    `mj_resetData` stamps them at time 0), newest in the last slot; the values stay."""
    for j in range(adr.shape[0]):
        a = adr[j]
        history[a + _CURSOR] = nsample - 1
        for i in range(nsample):
            history[a + _TIMES + i] = time_s - (nsample - i) * dt_s


@numba.njit(cache=True)
def fill_controls(history, adr, nsample, ctrl):
    """Every sample of actuator j's ring ← ctrl[j] (a control held since before the buffer)."""
    for j in range(adr.shape[0]):
        values = adr[j] + _TIMES + nsample
        for i in range(nsample):
            history[values + i] = ctrl[j]


def buffer_addresses(
    history_adr: np.ndarray, history_shape: np.ndarray, ids: np.ndarray, nsample: int, what: str
) -> np.ndarray:
    """The buffers' addresses of the objects `ids`, checked to have `nsample` slots each
    (`what` names them in the error)."""
    adr = np.asarray(history_adr)[ids].astype(np.int64)
    slots = np.asarray(history_shape)[ids, 0]
    if (adr < 0).any() or (slots != nsample).any():
        raise RuntimeError(f"the {what} need history buffers of {nsample} samples, got {slots}")
    return adr
