"""Numba kernels of the PIV. Private: used by granflow.piv.correlation.

Rows of the unwrapped frame are sorted by ring (ring k owns rows ring_start[k] to
ring_start[k + 1] - 1). The kernels are serial on purpose: numba's parallel threads keep
spinning after a parallel region and measurably slowed OpenCV's own threads (remap 3x).
"""

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def accumulate_lags(acc, now, history, slot, target, ring_start):
    """For each lag l: acc[target[l], l, k, m] += sum over ring k's rows of
    now[row, m] * conj(history[slot[l], row, m]).

    All lags are done in one sweep over `now`, which is read once, not once per lag.
    """
    n_m = now.shape[1]
    for k in range(ring_start.shape[0] - 1):
        for row in range(ring_start[k], ring_start[k + 1]):
            for li in range(slot.shape[0]):
                past = history[slot[li], row]
                out = acc[target[li], li, k]
                for m in range(n_m):
                    out[m] += now[row, m] * np.conj(past[m])


@njit(cache=True, nogil=True)
def accumulate_power(power, mean, now, ring_start):
    """power[k, m] += sum of |now[row, m]|^2 and mean[k] += sum of the DC terms of ring k."""
    n_m = power.shape[1]
    for k in range(ring_start.shape[0] - 1):
        for row in range(ring_start[k], ring_start[k + 1]):
            mean[k] += now[row, 0].real
            for m in range(n_m):
                v = now[row, m]
                power[k, m] += v.real * v.real + v.imag * v.imag
