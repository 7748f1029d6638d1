"""The truth's grain weights (granflow.synthetic._weight) against the numpy/scipy code they
replace, bit for bit: every step of the kernel follows that code's order of operations."""

import math

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter
from scipy.ndimage._filters import _gaussian_kernel1d

from granflow import config
from granflow.synthetic import _weight, scene

TAPS = np.ascontiguousarray(_gaussian_kernel1d(4.0, 0, 16)[::-1])


def reference_weight(x, radius, value, sigma, contrast):
    """The weight as synth computed it before the kernel, one bead at a time."""
    y = np.arange(-radius - 4 * sigma, radius + 4 * sigma + sigma / 4, sigma / 4)
    xx = np.arange(-radius - 4 * sigma, radius + 4 * sigma + sigma / 4, sigma / 4)
    rho2 = (xx[:, None] ** 2 + y[None, :] ** 2) / radius**2
    inside = rho2 < 1
    gap, depth = scene._contrast_levels(contrast)
    shade = value * (1 - depth * (1 - np.sqrt(np.clip(1 - rho2, 0, None))))
    img = np.where(inside, shade, gap)
    img = gaussian_filter(img, 4.0, mode="nearest")
    energy = (np.gradient(img, y, axis=1) ** 2).sum(axis=1) * (y[1] - y[0])
    return np.interp(x, xx, energy, left=0.0, right=0.0)


def reference_truth(cfg, r, radius, value, omega):
    """num and den of the truth as synth summed them, grain after grain."""
    d = cfg.cell.d_bulk
    step = d / 40
    grid = np.arange(cfg.cell.r_inner, cfg.cell.r_outer + step / 2, step)
    num, den = np.zeros_like(grid), np.zeros_like(grid)
    sigma = math.hypot(d / 18, 0.5 * cfg.camera.mm_per_px)
    reach = radius + 4 * sigma
    for g in range(r.size):
        lo, hi = np.searchsorted(grid, [r[g] - reach[g], r[g] + reach[g]])
        w = reference_weight(grid[lo:hi] - r[g], radius[g], value[g], sigma,
                             cfg.synth.contrast)
        num[lo:hi] += w * omega[g]
        den[lo:hi] += w
    return num, den


@pytest.mark.parametrize("overrides", [
    ("camera.mm_per_px=0.25",),  # make all's series
    ("camera.mm_per_px=0.07", "synth.contrast=0.4"),  # the paper's camera, finest sigma
    ("camera.mm_per_px=0.5", "cell.r_inner=0.0", "cell.d_bulk=3.0"),  # classic cell
])
def test_truth_identical_to_the_per_bead_reference(overrides):
    cfg = config.load(None, overrides)
    rng = np.random.default_rng(cfg.synth.seed)
    r, _, radius, value, omega = scene._grain_rings(cfg, rng,
                                                     scene.omega_norm_function(cfg, None))
    pick = np.random.default_rng(4).choice(r.size, 150, replace=False)  # a sample: speed
    r, radius, value, omega = r[pick], radius[pick], value[pick], omega[pick]
    grid, truth, den, _ = scene._truth(cfg, r, radius, value, omega,
                                       scene.omega_norm_function(cfg, None))
    ref_num, ref_den = reference_truth(cfg, r, radius, value, omega)
    assert np.array_equal(den, ref_den)
    with np.errstate(invalid="ignore", divide="ignore"):
        assert np.array_equal(truth, np.where(ref_den > 0, ref_num / ref_den, np.nan),
                              equal_nan=True)
    assert (den > 0).sum() > 100  # the sample covers part of the grid


def test_energy_of_extreme_beads_identical():
    """The clipped extremes of the bead sizes, both contrasts' ends, both sigma ends."""
    for radius, value, sigma, contrast in [(0.6, 0.6, 2 / 18, 1.0), (1.4, 1.0, 0.26, 0.05),
                                           (1.01, 0.83, 0.15, 0.7), (2.1, 0.9, 0.3, 1.0)]:
        gap, depth = scene._contrast_levels(contrast)
        y, energy = _weight._energy(radius, radius ** 2, value, sigma, gap, depth, TAPS)
        assert np.array_equal(y, np.arange(-radius - 4 * sigma,
                                           radius + 4 * sigma + sigma / 4, sigma / 4))
        assert np.array_equal(energy, reference_weight(y, radius, value, sigma, contrast))
        assert energy.max() > 0


def test_pairwise_sum_is_numpys():
    rng = np.random.default_rng(3)
    for n in range(1, 257):
        a = rng.standard_normal(n) * 10 ** rng.uniform(-3, 3)
        assert _weight._pairwise_sum(a, n) == np.stack([a, a]).sum(axis=1)[0]
    with pytest.raises(ValueError):
        _weight._pairwise_sum(np.ones(300), 300)
