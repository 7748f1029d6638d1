"""The compiled kernels of the PIV and of the synthetic renderer against slow numpy references
(as the band kernels are)."""

import numpy as np
import pytest

from granflow.piv import _kernels


def reference_lags(acc, now, history, slot, target, ring_start):
    """acc[target[l], l, k] += sum over ring k's rows of now * conj(history[slot[l]])."""
    for li in range(slot.size):
        product = now * np.conj(history[slot[li]])
        for k in range(ring_start.size - 1):
            acc[target[li], li, k] += product[ring_start[k]:ring_start[k + 1]].sum(axis=0)


def reference_power(power, mean, now, ring_start):
    for k in range(ring_start.size - 1):
        rows = now[ring_start[k]:ring_start[k + 1]]
        power[k] += (np.abs(rows) ** 2).sum(axis=0)
        mean[k] += rows[:, 0].real.sum()


def _spectra(rng, shape):
    return (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)).astype(np.complex64)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_accumulate_lags_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    n_rows, n_m, n_hist, n_lags, n_targets = 37, 65, 5, 4, 3
    # rings of unequal height, one of them empty
    ring_start = np.array([0, 5, 5, 17, 30, n_rows], dtype=np.int64)
    now = _spectra(rng, (n_rows, n_m))
    history = _spectra(rng, (n_hist, n_rows, n_m))
    slot = rng.integers(0, n_hist, n_lags).astype(np.int64)
    target = rng.integers(0, n_targets, n_lags).astype(np.int64)
    start = _spectra(rng, (n_targets, n_lags, ring_start.size - 1, n_m)).astype(np.complex128)
    fast, slow = start.copy(), start.copy()
    _kernels.accumulate_lags(fast, now, history, slot, target, ring_start)
    reference_lags(slow, now.astype(np.complex128), history.astype(np.complex128), slot,
                   target, ring_start)
    # complex64 products summed in complex128: agreement to float32 rounding of the terms
    scale = np.abs(slow - start).max()
    assert np.abs(fast - slow).max() <= 1e-6 * scale * n_rows
    assert np.array_equal(fast[:, :, 1], start[:, :, 1])  # the empty ring is untouched


@pytest.mark.parametrize("seed", [0, 1])
def test_accumulate_power_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    ring_start = np.array([0, 3, 11, 11, 24], dtype=np.int64)
    now = _spectra(rng, (24, 33))
    power, mean = rng.random((4, 33)), rng.random(4)
    p_fast, m_fast, p_slow, m_slow = power.copy(), mean.copy(), power.copy(), mean.copy()
    _kernels.accumulate_power(p_fast, m_fast, now, ring_start)
    reference_power(p_slow, m_slow, now.astype(np.complex128), ring_start)
    assert np.allclose(p_fast, p_slow, rtol=1e-6, atol=0)
    assert np.allclose(m_fast, m_slow, rtol=1e-6, atol=1e-6)
    assert p_fast[2].tolist() == power[2].tolist() and m_fast[2] == mean[2]


def reference_discs(image, xs, ys, radii, values, shaded, shade_depth):
    """The renderer's compositing, one disc at a time over the whole image in numpy."""
    ny, nx = image.shape
    jj, ii = np.meshgrid(np.arange(nx), np.arange(ny))
    for x0, y0, rad, val, sh in zip(xs, ys, radii, values, shaded, strict=True):
        rho2 = (jj - x0) ** 2 + (ii - y0) ** 2
        alpha = np.clip(rad + 0.5 - np.sqrt(rho2), 0.0, 1.0)
        if sh:
            q = np.clip(1.0 - rho2 / rad**2, 0.0, None)
            level = val * (1.0 - shade_depth * (1.0 - np.sqrt(q)))
        else:
            level = np.full(image.shape, val)
        image[:] = np.where(alpha > 0, image * (1.0 - alpha) + alpha * level, image)


@pytest.mark.parametrize("seed", [0, 1])
def test_draw_discs_matches_numpy(seed):
    from granflow.synthetic import _render

    rng = np.random.default_rng(seed)
    n = 40
    # discs inside, across the edges and outside the frame, overlapping each other
    xs, ys = rng.uniform(-5, 69, n), rng.uniform(-5, 53, n)
    radii, values = rng.uniform(0.6, 6.0, n), rng.uniform(0.1, 1.0, n)
    shaded = rng.random(n) < 0.6
    start = rng.random((48, 64)).astype(np.float32)
    fast, slow = start.copy(), start.astype(np.float64)
    _render.draw_discs(fast, xs, ys, radii, values, shaded, 0.4)
    reference_discs(slow, xs, ys, radii, values, shaded, 0.4)
    assert np.abs(fast - slow).max() < 1e-5  # float32 image, float64 arithmetic
    assert not np.array_equal(fast, start)
