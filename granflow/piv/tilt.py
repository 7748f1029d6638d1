"""A tilted camera and the cell's axis witnessed by the flow: the 2 phi and 1 phi harmonics
of the grains' apparent angular displacement around the axis the rings are drawn about.

A camera tilted by theta about an axis at phi0 compresses the cell's plane across that axis
by cos theta (affine to first order): a point turning at omega about the axis appears to turn
at omega (1 - eps cos 2(phi' - phi0)), eps = 1 - cos theta, and the ring of apparent radius
r' samples true radii r' (1 + (eps / 2)(1 - cos 2(phi' - phi0))), which adds
-(eps / 2) r domega/dr cos 2(phi' - phi0). So each ring's displacement per frame s(phi), read
sector by sector, has a 2 phi harmonic -eps g cos 2(phi - phi0) with g = s + (r / 2) ds/dr,
the ring's mean displacement and its slope, both measured. Radial lens distortion adds none.
Unlike a wall's ellipticity, this does not depend on how the walls look.

Rings drawn about a point delta off the surface's axis (delta in the plane, x right and y up
as displayed, so that phi runs counter-clockwise) see, at apparent radius r and angle phi,
grains of true radius r + delta . e_r(phi) whose apparent angular rate is omega (1 +
delta . e_r / r) (exactly, for a rigid turn): to first order s(phi) = s + (delta . e_r(phi))
h with h = s / r + ds/dr = (1 / r) d(r s)/dr. The 1 phi harmonic (c1 cos phi + s1 sin phi)
of each ring over h is delta: the axis of the surface the grains turn on, whatever the walls
look like. Second-order terms (delta^2 / r) go into the 0 and 2 phi harmonics, not the 1 phi.
Grains lit from one side show their look's lit shift off it, and a tilted camera's
keystone (perspective) moves it too (granflow.piv.geometry; docs/piv.md).

Sector displacements are the peaks of ensemble correlations of each sector's samples
(a tapered window over the sector) of frame t - L against frame t, summed over the ring's
rows and the recording's pairs, split by time into independent subsets for their errors, as
granflow.piv.correlation does for whole rings. Measured on both scene families and their
tilted views in benchmarks/tilt_flow.py (docs/piv.md).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft

from granflow.context import check_memory
from granflow.piv.correlation import CorrelationAccumulator, PeakRules, estimate_all
from granflow.piv.polar import Calibration, PolarSampler

# the sector window's tapers at each end, as a share of the sector's width
SECTOR_TAPER = 0.25
# the witness reads the recording's first frames (the threshold's scenes had 30) in this
# many sectors (32 gave errors 1.5x as large on 4 camera scenes: each sector's peak
# noisier, the beads the same)
WITNESS_FRAMES = 60
WITNESS_SECTORS = 16


def sector_windows(n_theta: int, n_sectors: int) -> tuple[np.ndarray, np.ndarray]:
    """(windows (n_sectors, n_theta) float32, their centres in rad): each sector's samples
    weighted 1 over its middle, falling as sin^2 over SECTOR_TAPER of its width at both
    ends, so that neighbouring windows sum to 1 everywhere."""
    width = 2 * math.pi / n_sectors
    theta = 2 * math.pi * np.arange(n_theta) / n_theta  # as PolarSampler samples
    centres = width * (np.arange(n_sectors) + 0.5)
    taper = SECTOR_TAPER * width
    out = np.empty((n_sectors, n_theta), np.float32)
    for j, c in enumerate(centres):
        d = np.abs((theta - c + math.pi) % (2 * math.pi) - math.pi)  # distance to the centre
        edge = (0.5 * width + 0.5 * taper - d) / taper  # 1 inside, 0 beyond the taper
        out[j] = np.sin(0.5 * math.pi * np.clip(edge, 0, 1)) ** 2
    return out, centres


def window_harmonic(window: np.ndarray, centre: float, m: int) -> float:
    """How much of a harmonic cos(m (theta - centre)) a sector's window keeps at its
    centre: the window's weighted mean of it."""
    n = window.size
    theta = 2 * math.pi * np.arange(n) / n
    return float(np.sum(window * np.cos(m * (theta - centre))) / np.sum(window))


@dataclass
class HarmonicFit:
    """s(phi) = c0 + c1 cos phi + s1 sin phi + c2 cos 2 phi + s2 sin 2 phi, by weighted
    least squares: coefficients (5,), their covariance (5, 5), chi^2 and its degrees of
    freedom."""

    coef: np.ndarray
    cov: np.ndarray
    chi2: float
    dof: int


def harmonic_fit(phi: np.ndarray, value: np.ndarray, err: np.ndarray) -> HarmonicFit | None:
    """The 0, 1 and 2 phi harmonics of `value` at angles `phi` (rad) with standard errors
    `err`; None with fewer than 7 finite points."""
    ok = np.isfinite(value) & np.isfinite(err) & (err > 0)
    if ok.sum() < 7:
        return None
    p, v, e = phi[ok], value[ok], err[ok]
    a = np.stack([np.ones_like(p), np.cos(p), np.sin(p), np.cos(2 * p), np.sin(2 * p)], axis=1)
    aw = a / e[:, None]
    cov = np.linalg.inv(aw.T @ aw)
    coef = cov @ (aw.T @ (v / e))
    chi2 = float(np.sum(((v - a @ coef) / e) ** 2))
    return HarmonicFit(coef, cov, chi2, int(ok.sum()) - 5)


def refine_peaks(spectra: np.ndarray, modes: np.ndarray, n_theta: int,
                 s0: np.ndarray, iterations: int = 6) -> np.ndarray:
    """granflow.piv.correlation.refine_peak over many spectra (..., modes) at once: Newton
    steps (at most half a sample each) for the maximum of each band-limited correlation
    near s0 (...); NaN where one is not at a maximum or ends more than a sample away."""
    k = 2 * math.pi * modes / n_theta
    s = np.array(s0, float)
    bad = np.zeros(s.shape, bool)
    for _ in range(iterations):
        z = spectra * np.exp(1j * k * s[..., None])
        d1 = -np.sum(k * z.imag, axis=-1)
        d2 = -np.sum(k * k * z.real, axis=-1)
        bad |= d2 >= 0
        step = np.where(bad, 0.0, -d1 / np.where(d2 < 0, d2, -1.0))
        s += np.clip(step, -0.5, 0.5)
        if np.all(np.abs(step) < 1e-7):
            break
    return np.where(bad | (np.abs(s - s0) > 1.0), np.nan, s)


@dataclass
class FlowTilt:
    """The flow's ellipticity eps (1 - minor / major of the map from the cell's plane to the
    image) with its standard error, the major axis's angle phi0 (degrees, counter-clockwise
    as displayed, modulo 180), eps's two components eps (cos 2 phi0, sin 2 phi0) with their
    covariance, the significance sqrt(v C^-1 v) of the vector v against round, the rings
    that carried it and their Birge ratio."""

    eps: float
    err: float
    phase_deg: float
    vector: np.ndarray
    cov: np.ndarray
    significance: float
    rings: int
    birge: float


def ring_slope(ring_r: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """ds/dr of the rings' displacements `shift` over the measured rings (NaN where not
    measured, and everywhere with fewer than two)."""
    slope = np.full(shift.shape, np.nan)
    ok = np.isfinite(shift)
    if ok.sum() >= 2:
        slope[ok] = np.gradient(shift[ok], ring_r[ok], edge_order=2 if ok.sum() > 2 else 1)
    return slope


def tilt_gain(ring_r: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """g = s + (r / 2) ds/dr of the rings' displacements `shift` (NaN where not measured):
    how much 2 phi displacement a ring shows per unit of eps."""
    return shift + 0.5 * ring_r * ring_slope(ring_r, shift)


def rings_mean(vectors: list[np.ndarray], covs: list[np.ndarray]
               ) -> tuple[np.ndarray, np.ndarray, float]:
    """(mean, covariance, Birge ratio) of the rings' 2-vectors averaged by their covariances,
    the covariance widened by the rings' scatter (Birge ratio) where that is larger than
    their errors say."""
    infos = [np.linalg.inv(c) for c in covs]
    cov = np.linalg.inv(sum(infos))
    vec = cov @ sum(w @ v for w, v in zip(infos, vectors, strict=True))
    chi2 = sum(float((v - vec) @ w @ (v - vec)) for v, w in zip(vectors, infos, strict=True))
    birge = math.sqrt(chi2 / (2 * len(vectors) - 2))
    return vec, cov * max(1.0, birge) ** 2, birge


def _ring_cov(fit: HarmonicFit, terms: slice, scale: float) -> np.ndarray:
    """A ring's covariance of two of its harmonic's coefficients times `scale`: the
    sectors' scatter about the harmonics is mostly the beads each sector holds for the
    whole recording, which the time subsets do not see, so it widens the ring's errors by
    its own Birge ratio."""
    return scale**2 * fit.cov[terms, terms] * max(1.0, fit.chi2 / max(fit.dof, 1))


def _ring_vectors(fits: list[HarmonicFit | None], ok: np.ndarray, gain: np.ndarray,
                  terms: slice, sign: float, attenuation: float) -> tuple[list, list]:
    """Each measured ring's harmonic pair `terms` over its window's `attenuation` and its
    `gain` (times `sign`), with its covariance: the rings' estimates of one 2-vector."""
    vectors, covs = [], []
    for k in np.flatnonzero(ok):
        if not abs(gain[k]) > 0:
            continue
        scale = sign / (attenuation * gain[k])
        vectors.append(scale * fits[k].coef[terms])
        covs.append(_ring_cov(fits[k], terms, scale))
    return vectors, covs


def combine_rings(ring_r: np.ndarray, fits: list[HarmonicFit | None], mean_shift: np.ndarray,
                  attenuation: float) -> FlowTilt | None:
    """Each ring's 2 phi harmonic, -eps g (cos 2 phi0, sin 2 phi0) over the window's
    `attenuation` of it, g = s + (r / 2) ds/dr from the rings' mean displacements
    `mean_shift` (per frame, the same units as the fits), taken to eps's components and
    averaged over the rings (rings_mean)."""
    ok = np.isfinite(mean_shift) & np.array([f is not None for f in fits])
    if ok.sum() < 2:
        return None
    g = tilt_gain(ring_r, np.where(ok, mean_shift, np.nan))
    vectors, covs = _ring_vectors(fits, ok, g, slice(3, 5), -1.0, attenuation)
    if len(vectors) < 2:
        return None
    vec, cov, birge = rings_mean(vectors, covs)
    eps = float(np.hypot(*vec))
    # the amplitude's error: along the vector's direction (at 0, the mean of both axes)
    err = (float(math.sqrt(vec @ cov @ vec)) / eps if eps > 0
           else float(math.sqrt(np.trace(cov) / 2)))
    sig = float(math.sqrt(vec @ np.linalg.solve(cov, vec)))
    phase = math.degrees(0.5 * math.atan2(vec[1], vec[0])) % 180.0
    return FlowTilt(eps, err, phase, vec, cov, sig, len(vectors), birge)


@dataclass
class FlowAxis:
    """Where the flow puts the surface's axis: `offset` (px of the recording, x right, y
    down) from the point the rings were drawn about, its covariance (2, 2), the rings that
    carried it and their Birge ratio."""

    offset: np.ndarray
    cov: np.ndarray
    rings: int
    birge: float

    @property
    def err(self) -> np.ndarray:
        """The standard error of each coordinate (px)."""
        return np.sqrt(np.diag(self.cov))


def axis_gain(ring_r_px: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """h = s / r + ds/dr of the rings' displacements `shift` at radii `ring_r_px` (NaN where
    not measured): how much 1 phi displacement a ring shows per px of axis offset."""
    return shift / ring_r_px + ring_slope(ring_r_px, shift)


def combine_axis(ring_r_px: np.ndarray, fits: list[HarmonicFit | None], mean_shift: np.ndarray,
                 attenuation: float, stretch=None) -> FlowAxis | None:
    """Each ring's 1 phi harmonic (c1, s1) over the window's `attenuation` of it and the
    ring's h (axis_gain, radii in px of the plane the rings are drawn in) is the offset
    delta of the rings' centre from the surface's axis (x right, y up); averaged over the
    rings (rings_mean) and taken to the recording's px (y down, through `stretch`, the map
    from that plane to the image, where there is one) as the correction to the centre."""
    ok = np.isfinite(mean_shift) & np.array([f is not None for f in fits])
    if ok.sum() < 2:
        return None
    h = axis_gain(ring_r_px, np.where(ok, mean_shift, np.nan))
    vectors, covs = _ring_vectors(fits, ok, h, slice(1, 3), 1.0, attenuation)
    if len(vectors) < 2:
        return None
    delta, cov, birge = rings_mean(vectors, covs)
    # the centre less delta, in the image: y flipped, then the plane's map
    to_image = np.diag([-1.0, 1.0])
    if stretch is not None:
        to_image = np.asarray(stretch, float) @ to_image
    return FlowAxis(to_image @ delta, to_image @ cov @ to_image.T, len(vectors), birge)


class SectorCorrelation:
    """Per-sector ensemble correlations of each ring at its own lag (`ring_lag`, frames; 0 =
    ring not measured) about its displacement (`ring_shift`, samples per frame), over
    `subsets` contiguous time chunks of the recording (`n_frames` long), fed frame by frame
    with the unwrapped rows (PolarSampler.unwrap). Each sector is correlated over a segment
    of the circle just long enough for its window and the largest shift: the same
    correlation as over the whole circle at those shifts, for a fraction of its cost."""

    def __init__(self, sampler: PolarSampler, ring_lag: np.ndarray, ring_shift: np.ndarray,
                 n_sectors: int, subsets: int, n_frames: int):
        self.sampler = sampler
        n = sampler.n_theta
        self.ring_lag = np.where(np.isfinite(ring_shift), np.asarray(ring_lag, int), 0)
        self.ring_shift = np.where(self.ring_lag > 0, ring_shift, 0.0)
        self.n_sectors = n_sectors
        self.subsets = subsets
        self.n_frames = n_frames
        windows, self.centres = sector_windows(n, n_sectors)
        self.attenuation = window_harmonic(windows[0], self.centres[0], 2)
        self.attenuation_1 = window_harmonic(windows[0], self.centres[0], 1)
        support = int(math.ceil(n / n_sectors * (1 + SECTOR_TAPER))) + 2
        reach = int(math.ceil(np.max(np.abs(self.ring_shift * self.ring_lag), initial=0))) + 4
        self.seg = sfft.next_fast_len(support + 2 * reach, real=True)
        first = np.rint(self.centres * n / (2 * math.pi)).astype(int) - self.seg // 2
        self.index = (first[:, None] + np.arange(self.seg)[None, :]) % n  # (sectors, seg)
        self.window = np.stack([windows[j, self.index[j]] for j in range(n_sectors)])
        # a sector is left out where any sample of its segment is hidden on any ring's row
        self.sector_ok = np.ones((sampler.n_rings, n_sectors), bool)
        if sampler.weight is not None:
            for k in range(sampler.n_rings):
                rows = sampler.weight[sampler.ring_start[k]:sampler.ring_start[k + 1]]
                seen = rows.min(axis=0) >= 0.999
                self.sector_ok[k] = seen[self.index].all(axis=1)
        self.n_modes = self.seg // 2 + 1
        # each ring's band of modes, from the whole circle's to the segment's
        self.mode_lo = np.maximum(1, np.ceil(sampler.mode_lo * self.seg / n)).astype(int)
        self.mode_hi = np.minimum(self.n_modes - 1,
                                  np.floor(sampler.mode_hi * self.seg / n)).astype(int)
        self.rows = np.flatnonzero(np.repeat(self.ring_lag > 0, np.diff(sampler.ring_start)))
        self.row_lag = np.repeat(self.ring_lag, np.diff(sampler.ring_start))[self.rows]
        self.cross = np.zeros((subsets, sampler.n_rings, n_sectors, self.n_modes),
                              np.complex128)
        self.pairs = np.zeros((subsets, sampler.n_rings), np.int64)
        self.history: list[np.ndarray] = []
        self.frames = 0

    def add(self, rows: np.ndarray) -> None:
        s = self.sampler
        rows = rows[self.rows]
        rows = rows - rows.mean(axis=1, keepdims=True)
        segments = rows[:, self.index]  # (rows, sectors, seg)
        now = sfft.rfft(segments, axis=2)
        past_w = sfft.rfft(segments * self.window[None], axis=2)
        t = self.frames
        for lag in np.unique(self.row_lag):
            if lag > t:
                continue
            mine = np.flatnonzero(self.row_lag == lag)
            past = self.history[-lag][mine]
            prod = now[mine] * np.conj(past)  # (rows, sectors, modes)
            rings = np.flatnonzero(self.ring_lag == lag)
            bounds = np.searchsorted(self.rows[mine], s.ring_start[rings])
            sub = min(int(self.subsets * (t - lag / 2) / self.n_frames), self.subsets - 1)
            self.cross[sub, rings] += np.add.reduceat(prod, bounds, axis=0)
            self.pairs[sub, rings] += 1
        self.history.append(past_w)
        if len(self.history) > int(self.ring_lag.max()):
            self.history.pop(0)
        self.frames += 1

    def shifts(self) -> tuple[np.ndarray, np.ndarray]:
        """(shift, err) per (ring, sector), samples per frame: each sector's peak refined
        from its ring's displacement, its error from the subsets (NaN where none)."""
        n_r = self.sampler.n_rings
        shift = np.full((n_r, self.n_sectors), np.nan)
        err = np.full((n_r, self.n_sectors), np.nan)
        for k in np.flatnonzero(self.ring_lag > 0):
            lag = self.ring_lag[k]
            used = np.flatnonzero(self.pairs[:, k] > 0)
            if used.size < 2:
                continue
            band = slice(self.mode_lo[k], self.mode_hi[k] + 1)
            modes = np.arange(self.mode_lo[k], self.mode_hi[k] + 1)
            cross = self.cross[used, k][:, :, band]  # (subsets, sectors, modes)
            peak = refine_peaks(2 * cross.sum(axis=0), modes, self.seg,
                                np.full(self.n_sectors, self.ring_shift[k] * lag))
            subs = refine_peaks(2 * cross, modes, self.seg,
                                np.broadcast_to(peak, cross.shape[:2]))
            good = self.sector_ok[k] & np.isfinite(peak) & np.isfinite(subs).all(axis=0)
            shift[k, good] = peak[good] / lag
            err[k, good] = (np.std(subs[:, good], axis=0, ddof=1) / math.sqrt(used.size)
                            / lag)
        return shift, err

    def ring_fits(self, shift: np.ndarray, err: np.ndarray) -> list[HarmonicFit | None]:
        return [harmonic_fit(self.centres, shift[k], err[k]) for k in range(shift.shape[0])]


@dataclass
class FlowWitness:
    """What the flow witnesses of the geometry it was read in: what is left of a tilt, and
    the surface's axis (either None where too few rings carry it)."""

    tilt: FlowTilt | None
    axis: FlowAxis | None


def flow_witness(source, cal: Calibration, cfg, r_first: float,
                 hidden: np.ndarray | None = None) -> FlowWitness | None:
    """The flow's ellipticity and axis over the first WITNESS_FRAMES frames of `source`,
    unwrapped about `cal` (its stretch, if any, applied: then what is left of a tilt after
    it, and the axis's offset from `cal`'s); None where too few rings move for either."""
    p = cfg.piv
    sampler = PolarSampler.for_profile(source.info.shape, cal, cfg.cell, p, r_first, hidden)
    # the witness's frames are kept unwrapped (float32), with a median of them and the
    # sectors' spectra beside them
    check_memory(3 * WITNESS_FRAMES * 4 * sampler.n_rows * sampler.n_theta,
                 cfg.run.memory_fraction, "use wider rings or fewer piv.samples_per_grain")
    rows = [sampler.unwrap(f) for f in itertools.islice(iter(source), WITNESS_FRAMES)]
    n = len(rows)
    lags = [lag for lag in p.lags if lag <= max(1, n // 3)]
    if n < 6 or not lags:
        return None
    if p.background == "median":  # what does not move is no flow
        sampler.background = np.median(np.stack(rows), axis=0)
        rows = [r - sampler.background for r in rows]
    acc = CorrelationAccumulator(sampler, lags, n, p.subsets, 0, workers=1)
    for r in rows:
        acc.add_spectrum(sampler.rows_spectrum(r, 1))
    est = estimate_all(acc, PeakRules.from_config(p))
    ok = est.flag == 0
    if ok.sum() < 2:
        return None
    sec = SectorCorrelation(sampler, np.where(ok, est.lag, 0), est.shift, WITNESS_SECTORS,
                            p.subsets, n)
    for r in rows:
        sec.add(r)
    fits = sec.ring_fits(*sec.shifts())
    tilt = combine_rings(sampler.ring_r, fits, est.shift, sec.attenuation)
    axis = combine_axis(sampler.ring_r / cal.mm_per_px, fits, est.shift, sec.attenuation_1,
                        cal.stretch)
    return None if tilt is None and axis is None else FlowWitness(tilt, axis)
