"""The correlation peak estimator against exactly known shifts."""

import math

import numpy as np
import pytest

from granflow.piv.correlation import find_peak, refine_peak


def _shifted_pair(rng, n, shift, lo, hi):
    """A random band-limited periodic signal and its copy moved by `shift` samples."""
    spec = np.zeros(n // 2 + 1, complex)
    spec[lo:hi + 1] = rng.normal(size=hi - lo + 1) + 1j * rng.normal(size=hi - lo + 1)
    m = np.arange(n // 2 + 1)
    moved = spec * np.exp(-2j * math.pi * m * shift / n)
    return np.fft.irfft(spec, n), np.fft.irfft(moved, n)


@pytest.mark.parametrize("whole", [0, 3, -7])
def test_no_peak_locking_over_sub_sample_shifts(rng, whole):
    n, lo, hi = 2048, 20, 400
    errors = []
    for frac in np.linspace(0, 1, 21):
        a, b = _shifted_pair(rng, n, whole + frac, lo, hi)
        cross = np.fft.rfft(b) * np.conj(np.fft.rfft(a))
        power = float(np.sum(2 * np.abs(np.fft.rfft(a)[lo:hi + 1]) ** 2))
        peak = find_peak(cross, power, lo, hi, n, centre=0.0, half_width=20, exclusion=4)
        errors.append(peak.shift - (whole + frac))
    # a three-point fit locks by ~0.05 samples; the band-limited maximum has none
    assert max(abs(e) for e in errors) < 1e-6


def test_refine_peak_keeps_the_grid_value_where_there_is_no_maximum():
    spectrum = np.ones(10, complex)
    modes = np.arange(10)
    assert refine_peak(-spectrum, modes, 64, 0.0) == 0.0  # a minimum at 0, not a maximum


def test_peak_ratio_separates_texture_from_noise(rng):
    n, lo, hi = 2048, 20, 400
    a, b = _shifted_pair(rng, n, 2.3, lo, hi)
    cross = np.fft.rfft(b) * np.conj(np.fft.rfft(a))
    good = find_peak(cross, 1.0, lo, hi, n, 0.0, 20, 4)
    noise = np.fft.rfft(rng.normal(size=n)) * np.conj(np.fft.rfft(rng.normal(size=n)))
    bad = find_peak(noise, 1.0, lo, hi, n, 0.0, 20, 4)
    assert good.ratio > 3 and bad.ratio < 1.5

