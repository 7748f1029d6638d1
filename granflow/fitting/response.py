"""What a PIV ring reads of the flow omega(r): the radial response of granflow piv, built
from what piv.h5 records of its own rings, through which the fit passes the model profile
before comparing it with a measured one.

A ring is the mean of the image rows between its edges (less the rows within the guard of a
wall the sampler drops). A row sees the grains whose discs cover it, each moving rigidly at
omega of its centre; the image is smoothed radially by the working frame's block mean (one
working px wide) and the prefilter's Gaussian (piv.prefilter working px). So the ring reads
omega at the grain centres r' weighted by

    W(r') = Q(hi - r') - Q(lo - r'),  Q the CDF of a bead's footprint convolved with that blur,

the footprint being the share of a disc of radius a at radial offset x, 2 sqrt(a^2 - x^2) /
(pi a^2) (its chord), and the centres confined to [R_i + a, R_o - a]: a bead cannot sit in a
wall, so a ring at the wall reads the flow a bead's radius inside it. The flow between the
model's columns is taken as the renderers and the fit take it, linear between column centres
and held beyond the outermost ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

# the footprint's radius in units of d_bulk / 2, measured against the truth the renderers
# drew (benchmarks/recording_coverage.py): see docs/fit.md, "The PIV's radial response"
FOOTPRINT = 0.0
STEP = 0.02  # mm: the grid of grain centres the response is integrated on


@dataclass(frozen=True)
class RadialResponse:
    """The rings of one measured profile (the rings the profile keeps), as piv.h5 records
    them: edges (mm), the cell's walls, the working pixel (mm), the prefilter (working px),
    and the beads' d_bulk (mm)."""

    r_lo: np.ndarray
    r_hi: np.ndarray
    r_inner: float
    r_outer: float
    working_px: float
    prefilter: float
    d_bulk: float
    footprint: float = FOOTPRINT

    @property
    def blur(self) -> float:
        """rms radial blur of the working frame (mm): a block mean of one working px and
        the prefilter's Gaussian."""
        return self.working_px * np.sqrt(1 / 12 + self.prefilter**2)

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Each ring's extent of rows: its edges, less the guard the sampler keeps from a
        wall (granflow.piv.polar), at least the ring's row farthest from the wall. Without an
        inner cylinder the sampler keeps that guard from where its rings start,
        AXIS_STOP_D beads off the axis, as if from a wall."""
        # imported here: the piv package imports this module (its drive check)
        from granflow.piv.geometry import first_ring_radius

        guard = (2 * self.prefilter + 0.5) * self.working_px
        # first_ring_radius reads a cell's r_inner and d_bulk, which the response carries
        lo = np.maximum(self.r_lo, first_ring_radius(self) + guard)
        hi = np.minimum(self.r_hi, self.r_outer - guard)
        empty = hi <= lo
        mid = 0.5 * (self.r_lo + self.r_hi)
        lo = np.where(empty, mid - 0.5 * self.working_px, lo)
        hi = np.where(empty, mid + 0.5 * self.working_px, hi)
        return lo, hi

    def footprint_cdf(self):
        """Q(x): the CDF of a row's offset from the centre of a bead it sees, the disc's
        chord density convolved with the blur's Gaussian (by quadrature over the disc)."""
        a = max(0.5 * self.footprint * self.d_bulk, STEP)  # a point bead: one step
        s = max(self.blur, STEP / 4)
        u = np.linspace(-a, a, 401)
        chord = np.sqrt(np.maximum(a * a - u * u, 0.0))
        chord /= chord.sum()
        x = np.linspace(-a - 6 * s, a + 6 * s, int(np.ceil((2 * a + 12 * s) / (STEP / 4))) + 1)
        return x, (chord[None, :] * ndtr((x[:, None] - u[None, :]) / s)).sum(axis=1)

    def ring_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """The grain centres r' (mm) and each ring's normalised weight on them, (rings, r')."""
        a = 0.5 * self.footprint * self.d_bulk
        centres = np.arange(self.r_inner + a, self.r_outer - a + STEP / 2, STEP)
        x, cdf = self.footprint_cdf()
        lo, hi = self.rows()
        w = (np.interp(hi[:, None] - centres, x, cdf)
             - np.interp(lo[:, None] - centres, x, cdf))
        return centres, w / w.sum(axis=1, keepdims=True)

    def matrix(self, columns: np.ndarray) -> np.ndarray:
        """(rings, columns): a ring's reading of a profile given by its values on the
        model's column centres, linear between them and held beyond the outermost."""
        centres, w = self.ring_weights()
        basis = np.stack([np.interp(centres, columns, np.eye(columns.size)[j])
                          for j in range(columns.size)], axis=1)
        return w @ basis

    def read(self, r: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """The rings' reading of a profile omega(r) given on a fine grid r (mm): what a
        test compares with the PIV."""
        centres, w = self.ring_weights()
        return w @ np.interp(centres, r, omega)
