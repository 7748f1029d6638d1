"""Numba kernel of the truth's grain weights. Private: used by granflow.synthetic.weights.

Each step is the operation numpy and scipy did (np.arange's fill, scipy.ndimage's symmetric
correlate1d with mode "nearest", np.gradient, numpy's pairwise sum, np.interp) in their order
of floating-point operations, so that the weights come out the same to the bit, without a
few dozen array calls per grain. Arrays are filled and copied element by element, never
by slice assignment or array arithmetic: numba compiles those through its generic
broadcasting code, and the kernel's compilation (a fresh clone's first synth pays it) took
10.0-12.0 CPU-s with them, 5.7-6.3 without (a small scene's first build, numba's cache
empty, interleaved runs on one loaded machine).
"""

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _arange(start, stop, step):
    """np.arange(start, stop, step) for floats: start + i * (first step as stored)."""
    n = max(int(math.ceil((stop - start) / step)), 0)
    out = np.empty(n)
    if n > 0:
        out[0] = start
    if n > 1:
        out[1] = start + step
        delta = out[1] - start
        for i in range(2, n):
            out[i] = start + i * delta
    return out


@njit(cache=True, nogil=True)
def _correlate_nearest(line, out, lo, hi, taps, buffer):
    """out[lo:hi] of scipy.ndimage.correlate1d of `line` with the symmetric odd `taps`,
    mode "nearest" (its order of operations: centre tap, then the pairs outside in)."""
    n = line.shape[0]
    half = taps.shape[0] // 2
    for k in range(half):
        buffer[k] = line[0]
        buffer[half + n + k] = line[n - 1]
    for k in range(n):
        buffer[half + k] = line[k]
    for i in range(lo, hi):
        c = half + i
        acc = buffer[c] * taps[half]
        for j in range(-half, 0):
            acc += (buffer[c + j] + buffer[c - j]) * taps[half + j]
        out[i] = acc


@njit(cache=True, nogil=True)
def _flat(level, taps):
    """What the correlation makes of a line that is `level` throughout."""
    half = taps.shape[0] // 2
    acc = level * taps[half]
    for j in range(-half, 0):
        acc += (level + level) * taps[half + j]
    return acc


@njit(cache=True, nogil=True)
def _block_sum(a, lo, n):
    """numpy's pairwise sum of a[lo:lo + n] for n <= 128: eight accumulators."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r = np.empty(8)
    for k in range(8):
        r[k] = a[lo + k]
    i = 8
    while i < n - (n % 8):
        for k in range(8):
            r[k] += a[lo + i + k]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def _halves(n):
    n2 = n // 2
    return n2 - n2 % 8


@njit(cache=True, nogil=True)
def _pairwise_sum(a, n):
    """numpy's pairwise summation of a[:n] (blocks of 128 halved), written out to two
    levels for n <= 256 (a bead's image is at most about 140 samples across: sigma is at
    least d_bulk / 18); numba's cache cannot hold a recursive function."""
    if n <= 128:
        return _block_sum(a, 0, n)
    if n > 256:
        raise ValueError("more than 256 samples across a bead")
    parts = 0.0
    h = _halves(n)
    for lo, m in ((0, h), (h, n - h)):
        if m <= 128:
            s = _block_sum(a, lo, m)
        else:
            h2 = _halves(m)
            s = _block_sum(a, lo, h2) + _block_sum(a, lo + h2, m - h2)
        if lo == 0:
            parts = s
        else:
            parts = parts + s
    return parts


@njit(cache=True, nogil=True)
def _energy(radius, squared_radius, value, sigma, gap, depth, taps):
    """(grid, energy): the gradient energy along the circle of one bead's image at radial
    offsets `grid` from its centre (tests/test_synth_weight.py keeps the numpy reference)."""
    y = _arange(-radius - 4 * sigma, radius + 4 * sigma + sigma / 4, sigma / 4)
    n = y.shape[0]
    img = np.empty((n, n))
    first = np.empty(n, np.int64)  # the rows of column j with bead in them: first[j]:last[j]
    last = np.empty(n, np.int64)
    for j in range(n):
        first[j] = n
        last[j] = 0
    for i in range(n):
        for j in range(n):
            rho2 = (y[i] * y[i] + y[j] * y[j]) / squared_radius
            if rho2 < 1:
                q = 1 - rho2
                img[i, j] = value * (1 - depth * (1 - math.sqrt(q if q > 0 else 0.0)))
                first[j] = min(first[j], i)
                last[j] = i + 1
            else:
                img[i, j] = gap
    # the Gaussian along axis 0, then along axis 1. Where a window holds only the gaps'
    # level, the result is that of a flat line, the same operations on the same numbers:
    # computed once. `reach` is each column's span of rows that see the bead after axis 0
    half = taps.shape[0] // 2
    flat0, flat1 = _flat(gap, taps), _flat(_flat(gap, taps), taps)
    buffer = np.empty(n + taps.shape[0])
    line = np.empty(n)
    out = np.empty(n)
    reach_lo = np.empty(n, np.int64)
    reach_hi = np.empty(n, np.int64)
    for j in range(n):
        reach_lo[j] = n
        reach_hi[j] = 0
    for j in range(n):
        if first[j] == n:
            for i in range(n):
                img[i, j] = flat0
            continue
        lo, hi = max(first[j] - half, 0), min(last[j] + half, n)
        reach_lo[j], reach_hi[j] = lo, hi
        for i in range(n):
            line[i] = img[i, j]
        _correlate_nearest(line, out, lo, hi, taps, buffer)
        for i in range(n):
            img[i, j] = out[i] if lo <= i < hi else flat0
    for i in range(n):
        j_lo, j_hi = n, 0  # the columns of row i that are not flat0
        for j in range(n):
            if reach_lo[j] <= i < reach_hi[j]:
                j_lo = min(j_lo, j)
                j_hi = j + 1
        if j_lo == n:
            for j in range(n):
                img[i, j] = flat1
            continue
        lo, hi = max(j_lo - half, 0), min(j_hi + half, n)
        for j in range(n):
            line[j] = img[i, j]
        _correlate_nearest(line, out, lo, hi, taps, buffer)
        for j in range(n):
            img[i, j] = out[j] if lo <= j < hi else flat1
    # np.gradient along axis 1 with coordinates y: one spacing if all are equal
    dx = np.empty(n - 1)
    for j in range(n - 1):
        dx[j] = y[j + 1] - y[j]
    uniform = True
    for j in range(n - 1):
        if dx[j] != dx[0]:
            uniform = False
    energy = np.empty(n)
    grad2 = np.empty(n)
    for i in range(n):
        f = img[i]
        for j in range(1, n - 1):
            if uniform:
                g = (f[j + 1] - f[j - 1]) / (2. * dx[0])
            else:
                d1, d2 = dx[j - 1], dx[j]
                a = -(d2) / (d1 * (d1 + d2))
                b = (d2 - d1) / (d1 * d2)
                c = d1 / (d2 * (d1 + d2))
                g = a * f[j - 1] + b * f[j] + c * f[j + 1]
            grad2[j] = g * g
        g0 = (f[1] - f[0]) / dx[0]
        gn = (f[n - 1] - f[n - 2]) / dx[n - 2]
        grad2[0] = g0 * g0
        grad2[n - 1] = gn * gn
        energy[i] = _pairwise_sum(grad2, n) * (y[1] - y[0])
    return y, energy


@njit(cache=True, nogil=True)
def _interp_zero(x, xp, fp, out, at):
    """np.interp(x, xp, fp, left=0.0, right=0.0) for increasing xp, into out[at:]."""
    m = xp.shape[0]
    for k in range(x.shape[0]):
        v = x[k]
        if v < xp[0] or v > xp[m - 1]:
            out[at + k] = 0.0
            continue
        lo, hi = 0, m - 1  # xp[lo] <= v, the last index with that
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if xp[mid] <= v:
                lo = mid
            else:
                hi = mid
        if xp[hi] <= v:
            lo = hi
        if lo == m - 1 or xp[lo] == v:
            out[at + k] = fp[lo]
        else:
            slope = (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo])
            out[at + k] = slope * (v - xp[lo]) + fp[lo]


@njit(cache=True, nogil=True)
def weights(grid, lo, hi, r, radius, squared_radius, value, sigma, gap, depth, taps, start,
            out):
    """Every grain's weight over grid[lo[g]:hi[g]], into out[start[g]:start[g] + hi[g] - lo[g]]."""
    for g in range(r.shape[0]):
        xp, fp = _energy(radius[g], squared_radius[g], value[g], sigma, gap, depth, taps)
        x = np.empty(hi[g] - lo[g])
        for k in range(x.shape[0]):
            x[k] = grid[lo[g] + k] - r[g]
        _interp_zero(x, xp, fp, out, start[g])
