"""Unwrapping frames around the cell's axis into (r, theta), with OpenCV's remap.

The recording is first reduced by an integer factor (cv2.INTER_AREA) to about
`samples_per_grain` pixels per bead, never enlarged: finer sampling adds cost, not
information. A Gaussian of `prefilter` working pixels then makes the image smooth enough
for bilinear sampling: without it the interpolation error, fixed to the pixel grid, pulls
displacements towards zero (0.0008 Omega in rigid rotation; 0.0001 with it).
Rows are 1 working pixel apart in r; theta is sampled at n_theta points
(counter-clockwise as displayed, at least one sample per working pixel at R_o), so a
rotation by d theta is a shift of d theta * n_theta / (2 pi) samples along each row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft

from granflow.errors import InputError


@dataclass
class Calibration:
    """Where the cell is in the recording, in the recording's own pixels."""

    center_px: tuple[float, float]
    mm_per_px: float
    method: str  # "config", "file" or "auto"


def check_axis(frame_shape: tuple[int, int], centre: tuple[float, float],
               r_outer_px: float) -> None:
    """The axis must lie in the frame and the outer wall inside it."""
    ny, nx = frame_shape
    cx, cy = centre
    if not (0 <= cx < nx and 0 <= cy < ny):
        raise InputError(f"the axis ({cx:.1f}, {cy:.1f}) px is outside the {nx} x {ny} px "
                         "frame")
    if (cx - r_outer_px < -0.5 or cy - r_outer_px < -0.5 or cx + r_outer_px > nx - 0.5
            or cy + r_outer_px > ny - 0.5):
        raise InputError(f"the outer wall (R_o = {r_outer_px:.0f} px around ({cx:.1f}, "
                         f"{cy:.1f})) leaves the {nx} x {ny} px frame; check "
                         "camera.center_px, camera.mm_per_px and cell.r_outer")


class PolarSampler:
    def __init__(self, frame_shape: tuple[int, int], cal: Calibration, r_inner: float,
                 r_outer: float, ring_width: float, margin: float, d_bulk: float,
                 samples_per_grain: float, prefilter: float = 1.0):
        import cv2

        ny, nx = frame_shape
        self.prefilter = prefilter
        size = int(round(8 * prefilter + 1)) | 1  # as cv2.GaussianBlur chooses for floats
        self.kernel = cv2.getGaussianKernel(size, prefilter, cv2.CV_32F) if prefilter else None
        self.scale = max(1, int(d_bulk / (samples_per_grain * cal.mm_per_px)))
        self.work_shape = (ny // self.scale, nx // self.scale)
        mm_w = cal.mm_per_px * self.scale
        self.mm_per_px_work = mm_w
        cx = (cal.center_px[0] + 0.5) / self.scale - 0.5
        cy = (cal.center_px[1] + 0.5) / self.scale - 0.5
        r_lo, r_hi = r_inner + margin, r_outer - margin
        if r_hi - r_lo < ring_width:
            raise InputError(f"piv.margin = {margin:g} mm leaves no ring between the walls")
        check_axis(frame_shape, cal.center_px, r_outer / cal.mm_per_px)
        n_rings = max(1, round((r_hi - r_lo) / ring_width))
        self.ring_edges = np.linspace(r_lo, r_hi, n_rings + 1)
        self.ring_r = 0.5 * (self.ring_edges[:-1] + self.ring_edges[1:])
        n_rows = max(n_rings, int(math.ceil((r_hi - r_lo) / mm_w)))
        row_r = r_lo + (np.arange(n_rows) + 0.5) * (r_hi - r_lo) / n_rows  # mm
        ring_of_row = np.minimum(np.searchsorted(self.ring_edges, row_r, "right") - 1,
                                 n_rings - 1)
        # Rows whose (prefiltered) samples reach a wall's edge see its static pixel pattern,
        # which pulls the correlation to zero shift. They are dropped, but a ring keeps at
        # least its row farthest from the wall; beads move rigidly, so the ring's other rows
        # see the same beads.
        guard = (2 * prefilter + 0.5) * mm_w
        clearance = np.minimum(row_r - r_inner, r_outer - row_r)
        keep = clearance > guard
        for k in range(n_rings):
            mine = np.flatnonzero(ring_of_row == k)
            if mine.size and not keep[mine].any():
                keep[mine[np.argmax(clearance[mine])]] = True
        self.row_r, ring_of_row = row_r[keep], ring_of_row[keep]
        if np.any(np.bincount(ring_of_row, minlength=n_rings) == 0):
            raise InputError(f"piv.ring_width = {ring_width:g} mm is narrower than a working "
                             f"pixel ({mm_w:.3g} mm); widen the rings")
        self.ring_start = np.searchsorted(ring_of_row, np.arange(n_rings + 1)).astype(np.int64)
        self.n_theta = sfft.next_fast_len(int(math.ceil(2 * math.pi * r_outer / mm_w)),
                                          real=True)
        if self.n_theta % 2:
            self.n_theta = sfft.next_fast_len(self.n_theta + 1, real=True)
        theta = 2 * math.pi * np.arange(self.n_theta) / self.n_theta
        r_px = self.row_r[:, None] / mm_w
        map_x = (cx + r_px * np.cos(theta)[None, :]).astype(np.float32)
        map_y = (cy - r_px * np.sin(theta)[None, :]).astype(np.float32)
        self.map1, self.map2 = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
        # band of angular modes kept per ring: wavelengths from a third of a bead (the
        # prefilter leaves little below) to 4 beads (above: illumination, not texture)
        circumference = 2 * math.pi * self.ring_r
        self.n_modes = min(self.n_theta // 2 + 1,
                           int(2 * math.pi * r_outer / (d_bulk / 3)) + 2)
        self.mode_lo = np.maximum(1, np.ceil(circumference / (4 * d_bulk))).astype(int)
        self.mode_hi = np.minimum(self.n_modes - 1,
                                  np.floor(circumference / (d_bulk / 3))).astype(int)
        self.grain_samples = d_bulk / circumference * self.n_theta  # a bead, in samples

    @property
    def n_rings(self) -> int:
        return self.ring_r.size

    @property
    def n_rows(self) -> int:
        return self.row_r.size

    def unwrap(self, frame: np.ndarray) -> np.ndarray:
        """(n_rows, n_theta) float32 samples of one frame (any grey dtype)."""
        import cv2

        if self.scale > 1:
            frame = cv2.resize(frame.astype(np.float32, copy=False),
                               (self.work_shape[1], self.work_shape[0]),
                               interpolation=cv2.INTER_AREA)
        if self.kernel is not None:  # reads 8- or 16-bit frames directly, writes float32
            frame = cv2.sepFilter2D(frame, cv2.CV_32F, self.kernel, self.kernel)
        else:
            frame = frame.astype(np.float32, copy=False)
        return cv2.remap(frame, self.map1, self.map2, cv2.INTER_LINEAR)

    def spectrum(self, frame: np.ndarray, workers: int) -> np.ndarray:
        """The angular spectrum of every row, modes 0..n_modes-1, complex64."""
        spec = sfft.rfft(self.unwrap(frame), axis=1, workers=workers)
        return np.ascontiguousarray(spec[:, : self.n_modes], dtype=np.complex64)
