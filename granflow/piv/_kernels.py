"""Numba kernels of the PIV. Private: used by granflow.piv.correlation and .polar.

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


@njit(cache=True, nogil=True)
def block_mean(frame, scale, out):
    """out[i, j] = mean of frame[scale * i : scale * (i + 1), scale * j : scale * (j + 1)]
    (the frame's last rows and columns beyond a whole block are left out), as float32.

    What cv2.resize(INTER_AREA) does at an integer factor, but from any grey dtype directly
    (no float copy of the whole frame first) and without its general path, which OpenCV
    takes wherever the frame is not a whole number of blocks (2830 = 3 * 943 + 1), and
    which both costs 3x and stretches the working frame by that remainder.
    """
    ny, nx = out.shape
    width = nx * scale
    rows = np.zeros(width, np.float32)  # exact for 8- and 16-bit frames (sums < 2^24)
    inv = np.float32(1.0 / (scale * scale))
    for i in range(ny):
        rows[:] = 0.0
        for di in range(scale):
            src = frame[scale * i + di]
            for j in range(width):
                rows[j] += src[j]
        for j in range(nx):
            total = np.float32(0.0)
            for dj in range(scale):
                total += rows[scale * j + dj]
            out[i, j] = total * inv
