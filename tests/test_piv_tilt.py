"""The flow's tilt witness (granflow.piv.tilt) against synthetic truth: the harmonic
estimator on per-sector displacements of known eps, phi0 and noise, and the sector
correlations on unwrapped rows of a texture turning rigidly as a tilted camera sees it."""

import math

import numpy as np
import pytest

from granflow.piv.polar import Calibration, PolarSampler
from granflow.piv.tilt import (
    SectorCorrelation,
    combine_rings,
    harmonic_fit,
    sector_windows,
    window_harmonic,
)


def test_sector_windows_share_the_circle():
    windows, centres = sector_windows(1000, 16)
    assert np.allclose(windows.sum(axis=0), 1.0, atol=1e-6)
    assert np.allclose(np.diff(centres), 2 * math.pi / 16)
    # a window keeps a slow harmonic nearly whole, and less of a faster one
    assert 0.9 < window_harmonic(windows[0], centres[0], 2) < 1.0
    assert window_harmonic(windows[0], centres[0], 4) < window_harmonic(windows[0],
                                                                        centres[0], 2)


def synthetic_rings(rng, eps, phi0, noise, attenuation=0.97):
    """Per-sector displacements of rings r = 57-72 mm turning at s(r) = 0.5 exp(-(r - 57)
    / 6) samples per frame, as a view of ellipticity eps (major axis at phi0) shows them:
    s (1 - eps a cos 2 (phi - phi0)) less (eps a / 2) r ds/dr cos 2 (phi - phi0), a 1 phi
    term (an axis slightly off) and Gaussian noise of `noise` per sector."""
    r = np.arange(57.5, 72.0, 1.0)
    s = 0.5 * np.exp(-(r - 57) / 6)
    g = s + 0.5 * r * (-s / 6)  # s + (r / 2) ds/dr, exactly
    phi = 2 * math.pi * (np.arange(16) + 0.5) / 16
    two = np.cos(2 * (phi[None, :] - phi0))
    values = (s[:, None] - eps * attenuation * g[:, None] * two
              + 2e-3 * np.cos(phi[None, :] - 0.4) + noise * rng.standard_normal((r.size, 16)))
    fits = [harmonic_fit(phi, v, np.full(16, noise)) for v in values]
    return r, fits, s


@pytest.mark.parametrize(("eps", "phi0"), [(0.0, 0.0), (0.003, math.radians(35)),
                                           (0.005, math.radians(140))])
def test_harmonic_estimator_recovers_eps_and_its_error(eps, phi0):
    rng = np.random.default_rng(5)
    truth = eps * np.array([math.cos(2 * phi0), math.sin(2 * phi0)])
    pulls, values = [], []
    for _ in range(300):
        r, fits, s = synthetic_rings(rng, eps, phi0, noise=2e-3)
        flow = combine_rings(r, fits, s, 0.97)
        pulls.append((flow.vector - truth) / np.sqrt(np.diag(flow.cov)))
        values.append(flow.vector)
    pulls = np.array(pulls)
    # unbiased (np.gradient's slope of the rings' displacements stands in for the exact
    # one), and the stated errors cover the spread: each ring's are widened by its own
    # Birge ratio where that exceeds 1 (for the beads a sector holds all along, which the
    # time subsets miss), so with noise the errors already carry they overstate it a bit
    assert np.all(np.abs(pulls.mean(axis=0)) < 3 / math.sqrt(len(pulls)) + 0.05)
    assert np.all((pulls.std(axis=0) > 0.8) & (pulls.std(axis=0) < 1.05))
    if eps:
        mean = np.mean(values, axis=0)
        assert math.degrees(0.5 * math.atan2(mean[1], mean[0])) % 180 == pytest.approx(
            math.degrees(phi0), abs=2.0)
        assert np.hypot(*mean) == pytest.approx(eps, rel=0.05)


def test_harmonic_estimator_false_alarms_at_the_rayleigh_rate():
    # with no tilt the significance |eps| / err is Rayleigh: beyond 3, exp(-4.5) = 1.1 %
    rng = np.random.default_rng(11)
    z = np.array([combine_rings(*synthetic_rings(rng, 0.0, 0.0, 2e-3), 0.97).significance
                  for _ in range(400)])
    assert np.mean(z > 3) < 0.011 + 3 * math.sqrt(0.011 / 400)
    assert np.median(z) == pytest.approx(math.sqrt(2 * math.log(2)), rel=0.15)


def tilted_rows(sampler, eps, phi0, step, frames, seed, noise=0.01):
    """Unwrapped rows of a random band-limited texture turning rigidly by `step` rad per
    frame, seen through a view compressed by 1 - eps across the major axis at phi0: the
    sample at apparent angle phi' shows the material at the true angle phi(phi')."""
    rng = np.random.default_rng(seed)
    n = sampler.n_theta
    up = 16 * n  # the texture oversampled, then read by linear interpolation
    phi_app = 2 * math.pi * np.arange(n) / n
    u = phi_app - phi0
    phi_true = phi0 + np.arctan2(np.sin(u) / (1 - eps), np.cos(u))
    out = np.empty((frames, sampler.n_rows, n), np.float32)
    for i in range(sampler.n_rows):
        k = np.searchsorted(sampler.ring_start, i, "right") - 1
        spec = np.zeros(up // 2 + 1, complex)
        lo, hi = sampler.mode_lo[k], sampler.mode_hi[k]
        spec[lo:hi + 1] = rng.standard_normal(hi - lo + 1) + 1j * rng.standard_normal(
            hi - lo + 1)
        tex = np.fft.irfft(spec, n=up)
        tex /= tex.std()
        grid = 2 * math.pi * np.arange(up + 1) / up
        closed = np.append(tex, tex[0])
        for t in range(frames):
            at = (phi_true - step * t) % (2 * math.pi)
            out[t, i] = np.interp(at, grid, closed) + noise * rng.standard_normal(n)
    return out


@pytest.mark.parametrize(("eps", "phi0_deg"), [(0.0, 0.0), (0.004, 50.0)])
def test_sector_correlations_read_the_tilt_of_a_rigidly_turning_texture(eps, phi0_deg):
    sampler = PolarSampler((400, 400), Calibration((200.0, 200.0), 0.25, "config"), r_inner=30.0,
                           r_outer=45.0, ring_width=1.5, margin=0.0, d_bulk=2.0,
                           samples_per_grain=8.0)
    step = 2 * math.pi * 0.8 / sampler.n_theta  # 0.8 samples per frame
    frames = 24
    rows = tilted_rows(sampler, eps, math.radians(phi0_deg), step, frames, seed=3)
    shift = np.full(sampler.n_rings, 0.8)
    sec = SectorCorrelation(sampler, np.full(sampler.n_rings, 3), shift, 16, 8, frames)
    for r in rows:
        sec.add(r)
    s, err = sec.shifts()
    flow = combine_rings(sampler.ring_r, sec.ring_fits(s, err), shift, sec.attenuation)
    truth = eps * np.array([math.cos(2 * math.radians(phi0_deg)),
                            math.sin(2 * math.radians(phi0_deg))])
    assert np.all(np.abs(flow.vector - truth) < 4 * np.sqrt(np.diag(flow.cov)))
    assert flow.err < 5e-4  # a texture that turns rigidly pins its sectors well
    if eps:
        assert flow.significance > 8
        assert flow.phase_deg == pytest.approx(phi0_deg, abs=5.0)
    else:
        assert flow.significance < 4


def test_the_witness_refuses_before_reading_frames_it_has_no_memory_for():
    """The witness keeps its frames unwrapped: with too little memory it is one clear
    refusal (InputError, the keys that lower it), before a frame is read."""
    from types import SimpleNamespace

    from granflow import config
    from granflow.errors import InputError
    from granflow.piv.tilt import flow_witness

    class Unread:
        info = SimpleNamespace(shape=(400, 400))

        def __iter__(self):
            raise AssertionError("a frame was read before the memory was checked")

    cfg = config.load(None, ("run.memory_fraction=1e-9", "cell.r_inner=30",
                             "cell.r_outer=45", "camera.mm_per_px=0.25"))
    cal = Calibration((200.0, 200.0), 0.25, "config")
    with pytest.raises(InputError, match="piv.samples_per_grain"):
        flow_witness(Unread(), cal, cfg, 31.0)
