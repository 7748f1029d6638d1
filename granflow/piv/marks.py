"""Static marks over the surface: a sticker, a screw, a reflection that stays while the
grains under it move. Their texture correlates at zero shift at every lag and pulls the
ring's peak towards zero, by the share of the ring they cover.

The mean of the frames' angular spectra keeps only what does not move: the grains'
texture of a ring that travels many beads over the recording averages away, a mark's does
not. Band-limited to each ring's modes and brought back to angles, its energy per angle
over the texture's mean energy per sample is the static share of that angle: a sector
where it stands well above the rest of its ring is a mark.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft
from scipy.ndimage import uniform_filter1d

from granflow.piv.polar import PolarSampler

# a sector is static where its share exceeds both this and SECTOR_OVER times its ring's
# median share (the grains' texture left in the mean); rings whose median share exceeds
# MOVING keep their own texture in the mean (grains that travel few beads over the
# recording: 0.008 after 5 beads on the synthetic scenes, 0.4 after half a bead): not
# looked at. On the clean 700 px scene the grains' residue peaks at 0.14 (17 times its
# median) in the rings that move; a 42 x 18 mm sticker at 0.3 to 0.6 (35 to 70 times)
MIN_SHARE = 0.25
SECTOR_OVER = 25.0
MOVING = 0.02


@dataclass
class StaticSector:
    lo_deg: float  # counter-clockwise as displayed, as piv.mask_sectors takes it
    hi_deg: float
    rings: list[int]


class StaticMarks:
    def __init__(self, sampler: PolarSampler):
        self.sampler = sampler
        self.sum: np.ndarray | None = None
        self.frames = 0

    def add_spectrum(self, spec: np.ndarray) -> None:
        if self.sum is None:  # single precision: a mean good to 1e-3 of the texture's rms
            self.sum = np.zeros(spec.shape, dtype=np.complex64)  # over 10^4 frames
        self.sum += spec
        self.frames += 1

    def static_share(self, k: int, band_power: float) -> np.ndarray:
        """Ring k's static share per angle sample, given its band power per frame
        (CorrelationAccumulator.band_power)."""
        s = self.sampler
        rows = slice(s.ring_start[k], s.ring_start[k + 1])
        band = np.zeros((s.ring_start[k + 1] - s.ring_start[k], self.sum.shape[1]),
                        dtype=np.complex128)
        lo, hi = s.mode_lo[k], s.mode_hi[k] + 1
        band[:, lo:hi] = self.sum[rows, lo:hi] / self.frames
        static = sfft.irfft(band, n=s.n_theta, axis=1)
        energy = uniform_filter1d((static ** 2).mean(axis=0), max(1, round(s.grain_samples[k])),
                                  mode="wrap")
        # the band's mean energy per sample of one frame's row (Parseval)
        per_sample = band_power / (rows.stop - rows.start) / s.n_theta ** 2
        return energy / per_sample if per_sample > 0 else np.zeros_like(energy)

    def sectors(self, shift: np.ndarray, band_power: np.ndarray) -> list[StaticSector]:
        """The static sectors of the rings that move (shift per frame, NaN where none: not
        looked at), merged over rings."""
        s = self.sampler
        if self.sum is None:
            return []
        static = np.zeros(s.n_theta, dtype=bool)
        where: dict[int, list[int]] = {}
        for k in range(s.n_rings):
            if not np.isfinite(shift[k]):
                continue
            share = self.static_share(k, band_power[k])
            rest = float(np.median(share))
            if not rest < MOVING:
                continue
            hit = (share > MIN_SHARE) & (share > SECTOR_OVER * rest)
            if hit.any():
                static |= hit
                for j in np.flatnonzero(hit):
                    where.setdefault(j, []).append(k)
        # widened by two beads either side, which also joins a mark's pieces
        reach = 2 * int(np.ceil(s.grain_samples.max()))
        wide = uniform_filter1d(static.astype(float), 2 * reach + 1, mode="wrap") > 0
        return _runs(wide, where, s.n_theta)


def _runs(static: np.ndarray, where: dict[int, list[int]], n: int) -> list[StaticSector]:
    """Contiguous runs of static samples around the circle, as sectors in degrees."""
    if not static.any():
        return []
    if static.all():
        return [StaticSector(0.0, 360.0, sorted({k for ks in where.values() for k in ks}))]
    start = int(np.flatnonzero(~static)[0])  # walk from a free sample, so runs do not wrap
    out, run = [], []
    for i in range(1, n + 1):
        j = (start + i) % n
        if static[j]:
            run.append(j)
        elif run:
            rings = sorted({k for i2 in run for k in where.get(i2, ())})
            # whole degrees, outwards
            lo, hi = math.floor(360.0 * run[0] / n), math.ceil(360.0 * (run[-1] + 1) / n)
            out.append(StaticSector(float(lo % 360), float(hi % 360), rings))
            run = []
    return out
