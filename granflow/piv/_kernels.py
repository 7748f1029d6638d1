"""Numba kernels of the PIV. Private: used by granflow.piv.correlation.

Rows of the unwrapped frame are sorted by ring (ring k owns rows ring_start[k] to
ring_start[k + 1] - 1). Each ring is summed sequentially by one thread, so results do not
depend on the number of threads.
"""

import numpy as np
from numba import njit, prange


@njit(cache=True, parallel=True)
def accumulate_cross(acc, now, past, ring_start):
    """acc[k, m] += sum over ring k's rows of now[row, m] * conj(past[row, m])."""
    n_m = acc.shape[1]
    for k in prange(ring_start.shape[0] - 1):
        for row in range(ring_start[k], ring_start[k + 1]):
            for m in range(n_m):
                acc[k, m] += now[row, m] * np.conj(past[row, m])


@njit(cache=True, parallel=True)
def accumulate_power(power, mean, now, ring_start):
    """power[k, m] += sum of |now[row, m]|^2 and mean[k] += sum of the DC terms of ring k."""
    n_m = power.shape[1]
    for k in prange(ring_start.shape[0] - 1):
        for row in range(ring_start[k], ring_start[k + 1]):
            mean[k] += now[row, 0].real
            for m in range(n_m):
                v = now[row, m]
                power[k, m] += v.real * v.real + v.imag * v.imag
