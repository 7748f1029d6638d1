"""Ensemble angular cross-correlation: accumulate cross-spectra of frame pairs, then find
each ring's displacement.

For every new frame t and every candidate lag L, the cross-spectrum of the pair (t - L, t)
is added to its ring's sum (ensemble correlation: correlations are averaged before the
peak is sought, which is far more robust than averaging displacements). The pairs are
split by time into independent subsets, for the error, and optionally into half-window
blocks for a time series.

The displacement is the maximum of the band-limited correlation
c(s) = sum_m 2 Re(S_m exp(2 pi i m s / N)), found on the integer grid and refined by Newton
steps on c itself. Interpolating the exact band-limited function, rather than fitting a
parabola or Gaussian to three samples, has no peak locking (measured in the tests).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from granflow.piv import _kernels
from granflow.piv.polar import PolarSampler

FLAG_NO_TEXTURE = 1
FLAG_OUT_OF_RANGE = 2
FLAG_BAD_PEAK = 4
FLAG_HIDDEN = 8
FLAG_STATIC = 16
FLAG_NAMES = {FLAG_NO_TEXTURE: "no texture", FLAG_OUT_OF_RANGE: "beyond search range",
              FLAG_BAD_PEAK: "peak failed validation",
              FLAG_HIDDEN: "too little of the ring in view (piv.min_visible)",
              FLAG_STATIC: "texture static: grains at rest, or marks (piv.background "
                           "took it away)"}


class Overlap:
    """A ring's window overlap A(s) = sum over its rows of sum_theta w(theta) w(theta + s),
    over A(0), with its first two derivatives, sampled on the n_theta grid: a correlation
    over visible arcs is divided by it, so that it is normalised over the valid overlap
    (otherwise the overlap's fall with |s| pulls the peak towards zero shift)."""

    def __init__(self, a: np.ndarray):
        self.a = a
        d1 = (np.roll(a, -1) - np.roll(a, 1)) / 2
        d2 = np.roll(a, -1) - 2 * a + np.roll(a, 1)
        # closed over the circle (sample n is sample 0), for interpolation at any s
        self._closed = [np.append(v, v[0]) for v in (a, d1, d2)]
        self._grid = np.arange(a.size + 1)

    def at(self, s: float) -> tuple[float, float, float]:
        x = s % self.a.size
        return tuple(float(np.interp(x, self._grid, v)) for v in self._closed)


def refine_peak(spectrum: np.ndarray, modes: np.ndarray, n_theta: int, s0: float,
                iterations: int = 6, overlap: Overlap | None = None) -> float:
    """Newton iterations for the maximum of the band-limited correlation c(s) near s0; with
    an overlap A(s), of c(s) / A(s) (the root of c' A - c A')."""
    k = 2 * math.pi * modes / n_theta
    s = s0
    for _ in range(iterations):
        z = spectrum * np.exp(1j * k * s)
        d1 = -np.sum(k * z.imag)
        d2 = -np.sum(k * k * z.real)
        if overlap is not None:
            c = np.sum(z.real)
            a, a1, a2 = overlap.at(s)
            d1, d2 = d1 * a - c * a1, d2 * a - c * a2
        if d2 >= 0:  # not at a maximum: keep the grid estimate
            return s0
        step = -d1 / d2
        s += float(np.clip(step, -0.5, 0.5))
        if abs(step) < 1e-7:
            break
    return s if abs(s - s0) <= 1.0 else s0


@dataclass
class Peak:
    shift: float  # samples along theta
    ratio: float  # primary / secondary peak
    at_edge: bool  # the maximum lies on the edge of the search window
    strength: float  # correlation at the peak / zero-lag auto-correlation


def _circular(d, n: int):
    """Signed distance along a circle of n samples, in [-n/2, n/2)."""
    return (d + n / 2) % n - n / 2


def find_peak(spectrum: np.ndarray, power: float, mode_lo: int, mode_hi: int, n_theta: int,
              centre: float, half_width: float, exclusion: float,
              overlap: Overlap | None = None) -> Peak:
    """The correlation peak within centre +- half_width samples (circular); over visible
    arcs, of the correlation normalised by the window overlap (shifts whose overlap is
    below a fifth of the full one are not looked at)."""
    band = np.zeros(spectrum.shape[0], dtype=np.complex128)
    band[mode_lo:mode_hi + 1] = spectrum[mode_lo:mode_hi + 1]
    corr = np.fft.irfft(band, n=n_theta)
    if overlap is not None:
        corr = np.where(overlap.a > 0.2, corr / np.maximum(overlap.a, 0.2), -np.inf)
    lags = _circular(np.arange(n_theta), n_theta)  # signed samples
    window = np.abs(_circular(lags - centre, n_theta)) <= half_width
    idx = np.flatnonzero(window)
    best = idx[np.argmax(corr[idx])]
    s_int = float(lags[best])
    at_edge = abs(_circular(s_int - centre, n_theta)) >= half_width - 1
    modes = np.arange(mode_lo, mode_hi + 1)
    shift = refine_peak(2 * spectrum[mode_lo:mode_hi + 1], modes, n_theta, s_int,
                        overlap=overlap)
    far = (np.abs(_circular(lags - s_int, n_theta)) > exclusion) & np.isfinite(corr)
    second = corr[far].max() if far.any() else 0.0
    ratio = corr[best] / second if second > 0 else math.inf
    strength = corr[best] * n_theta / power if power > 0 else 0.0
    return Peak(shift, float(ratio), bool(at_edge), float(strength))


class CorrelationAccumulator:
    """Streams frames; keeps only the last max(lags) spectra and fixed-size sums."""

    def __init__(self, sampler: PolarSampler, lags: list[int], n_frames: int | None,
                 subsets: int, series_window: int, workers: int,
                 window_estimate: Callable[[CorrelationAccumulator, np.ndarray, np.ndarray],
                                           np.ndarray] | None = None):
        self.sampler = sampler
        self.lags = lags
        self.n_frames = n_frames
        self.subsets = subsets
        self.workers = workers
        shape = (sampler.n_rings, sampler.n_modes)
        self.cross = np.zeros((subsets, len(lags)) + shape, dtype=np.complex128)
        self.pairs = np.zeros((subsets, len(lags)), dtype=np.int64)
        self.power = np.zeros(shape)
        self.mean = np.zeros(sampler.n_rings)
        self.frames = 0
        self.history = np.zeros((max(lags) + 1, sampler.n_rows, sampler.n_modes),
                                dtype=np.complex64)
        self.half = series_window // 2 if series_window else 0
        self.block = (np.zeros((1, len(lags)) + shape, dtype=np.complex128) if self.half
                      else None)
        self.block_pairs = np.zeros(len(lags), dtype=np.int64)
        self.previous_block = None
        self.previous_pairs = None
        # each closed window is reduced at once to its shifts, so memory stays flat
        self.window_estimate = window_estimate
        self.series: list[tuple[int, np.ndarray]] = []  # (first frame, shift per ring)

    def _subset(self, t: int, lag: int) -> int:
        """Pairs go to contiguous time chunks by their midpoint (interleaved blocks of 16
        frames when the recording's length is unknown)."""
        mid = t - lag / 2
        if self.n_frames:
            return min(int(self.subsets * mid / self.n_frames), self.subsets - 1)
        return int(mid // 16) % self.subsets

    def add(self, frame: np.ndarray) -> None:
        self.add_spectrum(self.sampler.spectrum(frame, self.workers))

    def add_spectrum(self, spec: np.ndarray) -> None:
        """Accumulate the next frame, given its angular spectrum (PolarSampler.spectrum)."""
        t = self.frames
        start = self.sampler.ring_start
        _kernels.accumulate_power(self.power, self.mean, spec, start)
        n_used = sum(1 for lag in self.lags if lag <= t)
        if n_used:
            size = self.history.shape[0]
            slot = np.array([(t - lag) % size for lag in self.lags[:n_used]], dtype=np.int64)
            target = np.array([self._subset(t, lag) for lag in self.lags[:n_used]],
                              dtype=np.int64)
            _kernels.accumulate_lags(self.cross, spec, self.history, slot, target, start)
            self.pairs[target, np.arange(n_used)] += 1
            if self.block is not None:
                _kernels.accumulate_lags(self.block, spec, self.history, slot,
                                         np.zeros(n_used, dtype=np.int64), start)
                self.block_pairs[:n_used] += 1
        self.history[t % self.history.shape[0]] = spec
        self.frames += 1
        if self.half and self.frames % self.half == 0:
            if self.previous_block is not None and self.window_estimate is not None:
                window = (self.previous_block + self.block)[0]
                pairs = self.previous_pairs + self.block_pairs
                self.series.append((self.frames - 2 * self.half,
                                    self.window_estimate(self, window, pairs)))
            self.previous_block, self.previous_pairs = self.block, self.block_pairs
            self.block = np.zeros_like(self.previous_block)
            self.block_pairs = np.zeros_like(self.previous_pairs)

    def contrast(self) -> np.ndarray:
        """rms of each ring's band-passed texture / its mean intensity."""
        s = self.sampler
        n = s.n_theta
        rows = np.diff(s.ring_start) * max(self.frames, 1)
        band_power = np.array([2 * self.power[k, s.mode_lo[k]:s.mode_hi[k] + 1].sum()
                               for k in range(s.n_rings)])
        with np.errstate(invalid="ignore", divide="ignore"):  # a window's power: its share
            band_power = np.where(s.visible > 0, band_power / s.visible, 0.0)
        rms = np.sqrt(band_power / rows) / n
        mean = self.mean / rows / n
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(mean > 0, rms / mean, 0.0)

    def band_power(self, k: int) -> float:
        s = self.sampler
        return 2 * float(self.power[k, s.mode_lo[k]:s.mode_hi[k] + 1].sum()) / max(self.frames, 1)


@dataclass
class RingEstimate:
    shift: np.ndarray  # samples per frame (signed), NaN where flagged
    shift_err: np.ndarray  # samples per frame, from independent subsets of frame pairs
    lag: np.ndarray  # chosen lag, frames (0 where none)
    ratio: np.ndarray
    strength: np.ndarray
    flag: np.ndarray
    subset_shift: np.ndarray | None = None  # (subsets, rings) at the chosen lag, NaN if none


@dataclass(frozen=True)
class PeakRules:
    """What a ring's displacement must satisfy (config section [piv]): the displacement per
    frame a lag may reach (target_shift), the first lag's search range (max_shift), the
    peak's ratio to the next (min_ratio) and the texture's contrast (min_contrast)."""

    target_shift: float
    max_shift: float
    min_ratio: float
    min_contrast: float

    @classmethod
    def from_config(cls, piv) -> PeakRules:
        """From a Config's [piv] section."""
        return cls(piv.target_shift, piv.max_shift, piv.min_peak_ratio, piv.min_contrast)


# a ring's lag is kept short enough that its rows, sheared apart by the flow's gradient,
# move apart by at most this share of a bead over it: beyond, the ring's correlation
# peak is that of whichever beads dominate it rather than their mean (granflow's scenes
# at 120 frames: rings of a steep zone at lag 27, 0.1-0.2 bead of shear, 0.007-0.012
# Omega off where lag 9 had them within 0.0044; docs/piv.md)
SHEAR_MAX_BEADS = 0.1


def estimate_all(acc: CorrelationAccumulator, rules: PeakRules) -> RingEstimate:
    """estimate_rings over everything the accumulator summed, with its subsets' errors;
    again with each ring's lags capped (shear_lag_cap) where it chose a longer one."""
    def estimate(cap=None):
        return estimate_rings(acc, acc.cross.sum(axis=0), acc.pairs.sum(axis=0), rules,
                              acc.contrast(), subset_cross=acc.cross,
                              subset_pairs=acc.pairs, lag_cap=cap)

    est = estimate()
    cap = shear_lag_cap(acc.sampler, est.shift)
    return estimate(cap) if np.any(est.lag > cap) else est


def shear_lag_cap(sampler: PolarSampler, shift: np.ndarray) -> np.ndarray:
    """Per ring, the longest lag (frames) over which its rows move apart by at most
    SHEAR_MAX_BEADS of a bead: the gradient of the shift per frame across the rings times
    the ring's width, against a bead in samples (inf where it cannot be told)."""
    cap = np.full(shift.shape, np.inf)
    ok = np.isfinite(shift)
    if ok.sum() < 2:
        return cap
    width = np.diff(sampler.ring_edges)
    shear = np.abs(np.gradient(shift[ok], sampler.ring_r[ok])) * width[ok]
    with np.errstate(divide="ignore"):
        cap[ok] = SHEAR_MAX_BEADS * sampler.grain_samples[ok] / shear
    return cap


def estimate_rings(acc: CorrelationAccumulator, cross: np.ndarray, pairs: np.ndarray,
                   rules: PeakRules, contrast: np.ndarray, *,
                   subset_cross: np.ndarray | None = None,
                   subset_pairs: np.ndarray | None = None,
                   lag_cap: np.ndarray | None = None) -> RingEstimate:
    """Each ring's displacement per frame, from cross-spectrum sums cross[lag, ring, mode].

    Lags are tried from the shortest: each next lag is tried while the displacement it
    predicts stays within target_shift and its peak (sought around that prediction) passes
    validation; the first lag may search +-max_shift. Of the lags tried, the longest whose
    error from the subsets is within twice the smallest is kept, so that a texture that
    decorrelates (beads renewed at the surface, jitter) keeps the ring on short lags.
    `lag_cap`: per ring, no lag beyond it after the first.
    """
    target_shift, max_shift = rules.target_shift, rules.max_shift
    min_ratio, min_contrast = rules.min_ratio, rules.min_contrast
    s = acc.sampler
    n = s.n_rings
    out = RingEstimate(np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, int),
                       np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, int))
    if subset_cross is not None:
        out.subset_shift = np.full((subset_cross.shape[0], n), np.nan)
    usable = [li for li, lag in enumerate(acc.lags) if pairs[li] > 0
              and (acc.frames == 0 or lag <= max(1, acc.frames // 3))]
    for k in range(n):
        if s.visible[k] < s.min_visible:
            out.flag[k] = FLAG_HIDDEN
            continue
        if contrast[k] < min_contrast:
            out.flag[k] = FLAG_NO_TEXTURE
            continue
        power = acc.band_power(k)
        excl = max(2.0, s.grain_samples[k])
        band = slice(s.mode_lo[k], s.mode_hi[k] + 1)
        modes = np.arange(s.mode_lo[k], s.mode_hi[k] + 1)
        overlap = None if s.overlap is None else Overlap(s.overlap[k])
        candidates = []  # (error per frame, lag, peak)
        for li in usable:
            lag = acc.lags[li]
            if not candidates:
                centre, half = 0.0, max_shift * 1.0
            elif lag_cap is not None and lag > lag_cap[k]:
                break
            else:
                last_lag, last = candidates[-1][1], candidates[-1][2]
                centre = last.shift * lag / last_lag
                if abs(centre) > target_shift:
                    break
                half = max(2.0, 0.25 * abs(centre), excl / 2)
            peak = find_peak(cross[li, k], power * pairs[li], s.mode_lo[k], s.mode_hi[k],
                             s.n_theta, centre, half, excl, overlap)
            if peak.ratio < min_ratio or peak.at_edge:
                if not candidates:
                    out.flag[k] = FLAG_OUT_OF_RANGE if peak.at_edge else FLAG_BAD_PEAK
                    out.ratio[k] = peak.ratio
                break
            err = math.nan
            shifts = None
            if subset_cross is not None:
                shifts = np.array([refine_peak(2 * subset_cross[j, li, k, band], modes,
                                               s.n_theta, peak.shift, overlap=overlap)
                                   if subset_pairs[j, li] > 0 else np.nan
                                   for j in range(subset_cross.shape[0])])
                if np.count_nonzero(np.isfinite(shifts)) >= 2:
                    err = (np.nanstd(shifts, ddof=1)
                           / math.sqrt(np.count_nonzero(np.isfinite(shifts))) / lag)
            candidates.append((err, lag, peak, shifts))
        if not candidates:
            continue
        # the longest lag whose error is within twice the smallest: statistically as good,
        # and biases fixed in samples (interpolation) shrink as 1/lag
        errors = np.array([c[0] for c in candidates])
        best = len(candidates) - 1
        if np.isfinite(errors).any():
            best = int(np.flatnonzero(errors <= 2 * np.nanmin(errors))[-1])
        err, lag, peak, shifts = candidates[best]
        out.shift[k] = peak.shift / lag
        if shifts is not None:
            out.subset_shift[:, k] = shifts / lag
        out.shift_err[k] = err
        out.lag[k] = lag
        out.ratio[k] = peak.ratio
        out.strength[k] = peak.strength
    return out
