"""The truth's grain weights (granflow.synthetic._weight) against the numpy/scipy code they
replace, bit for bit: every step of the kernel follows that code's order of operations."""

import math

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter
from scipy.ndimage._filters import _gaussian_kernel1d

from granflow import config
from granflow.synthetic import _weight, scene, weights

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


SMALL = ("camera.mm_per_px=0.5", "cell.r_outer=70.0")


def small_truth(folder, *overrides):
    """The truth arrays of a small scene, with the weight cache in `folder` ("off": none)."""
    cfg = config.load(None, (*SMALL, f'run.cache="{folder}"', *overrides))
    built = scene.build_scene(cfg)
    return built.truth_r, built.truth_omega, built.truth_weight


def entries_of(folder):
    return weights.entries_in(folder).entries()


def assert_same_truth(a, b):
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y, equal_nan=True)


def no_kernel(*args):
    raise AssertionError("the weights were computed, not read from the cache")


def test_a_truth_from_the_weight_cache_is_the_computed_one_bit_for_bit(tmp_path, monkeypatch):
    computed = small_truth("off")
    assert weights.entries_in(tmp_path).entries() == []
    kept = small_truth(tmp_path)
    assert len(weights.entries_in(tmp_path).entries()) == 1
    monkeypatch.setattr(_weight, "weights", no_kernel)
    read = small_truth(tmp_path)
    assert_same_truth(computed, kept)
    assert_same_truth(computed, read)
    assert np.nanmax(computed[1]) > 0


def test_another_flow_reads_the_layouts_weights_another_layout_does_not(tmp_path,
                                                                          monkeypatch):
    small_truth(tmp_path)
    other_flow = small_truth("off", "synth.r_w=60.0")
    entries = weights.entries_in(tmp_path)
    with monkeypatch.context() as m:  # the flow is not in the key: read, not computed
        m.setattr(_weight, "weights", no_kernel)
        assert_same_truth(other_flow, small_truth(tmp_path, "synth.r_w=60.0"))
    assert len(entries.entries()) == 1
    assert not np.array_equal(other_flow[1], small_truth(tmp_path)[1], equal_nan=True)
    for layout in ("synth.seed=9", "synth.contrast=0.5", "camera.mm_per_px=0.4"):
        assert_same_truth(small_truth("off", layout), small_truth(tmp_path, layout))
    assert len(entries.entries()) == 4


@pytest.mark.parametrize("damage", ["truncated", "other key", "wrong length"])
def test_a_damaged_weight_entry_is_computed_again(tmp_path, damage):
    computed = small_truth(tmp_path)
    entries = weights.entries_in(tmp_path)
    path = entries_of(tmp_path)[0]
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:1000])
    elif damage == "other key":
        small_truth(tmp_path / "other", "synth.seed=9")
        path.write_bytes(entries_of(tmp_path / "other")[0].read_bytes())
    else:  # a sound entry under its own key whose array does not fit the layout
        entries.write(path, entries.key_of(path), {"weights": np.zeros(3)})
    assert_same_truth(computed, small_truth(tmp_path))
    with np.load(path) as z:  # written again, whole
        assert z["weights"].size > 1000 and entries.read(path, str(z["key"])) is not None


def test_granflow_cache_counts_and_clears_the_weight_entries(tmp_path):
    from click.testing import CliRunner

    from granflow.cli import main

    small_truth(tmp_path)
    runner = CliRunner()
    shown = runner.invoke(main, ["cache", "--set", f"run.cache={tmp_path}"])
    assert shown.exit_code == 0 and "weight entries: 1 (" in shown.output
    listed = runner.invoke(main, ["cache", "-v", "--set", f"run.cache={tmp_path}"])
    assert '"kind":"synth truth weights"' in listed.output
    cleared = runner.invoke(main, ["cache", "--clear", "--set", f"run.cache={tmp_path}"])
    assert cleared.exit_code == 0 and "1 weight entries" in cleared.output
    assert entries_of(tmp_path) == []
