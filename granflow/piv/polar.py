"""Unwrapping frames around the cell's axis into (r, theta), with OpenCV's remap.

The recording is first reduced by an integer factor (the mean of each block of factor x
factor pixels; the frame's last rows and columns beyond a whole block are left out) to about
`samples_per_grain` pixels per bead, never enlarged: finer sampling adds cost, not
information. A Gaussian of `prefilter` working pixels then makes the image smooth enough
for bilinear sampling: without it the interpolation error, fixed to the pixel grid, pulls
displacements towards zero (0.0008 Omega in rigid rotation; 0.0001 with it).
Rows are at most 1 working pixel apart in r, the same number in every ring, so that a ring's
rows lie symmetric about its centre (a ring beside a wall, whose rows nearest the wall are
left out, stands at the mean radius of those it keeps); theta is sampled at n_theta points
(counter-clockwise as displayed, at least one sample per working pixel at R_o), so a
rotation by d theta is a shift of d theta * n_theta / (2 pi) samples along each row.

Where part of a ring cannot be seen (beyond the frame's edge, or hidden by a mask: a support
arm, a cable, a ruler), the ring is measured over its visible arc: each row's samples are
weighted by a window that is 1 on the visible arc and falls to 0 over 8 beads at its ends
(a hard edge would be a static pattern, pulling the correlation towards zero shift), after
the row's mean over the visible arc is taken out; the correlation is divided by the
window's overlap at each shift. Rings with less than `min_visible` of the
circle in view are not measured. A fully visible cell takes the plain path, unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import fft as sfft

from granflow.errors import InputError
from granflow.piv import _kernels

# the window's fall at the ends of a visible arc, in beads: over 2 beads a rigid rotation
# read over part of the circle came out 0.5-0.7 % slow, over 8 within 0.06 % (with the
# correlation divided by the window's overlap; 0.1-0.17 % without)
TAPER_BEADS = 8.0


@dataclass
class Calibration:
    """Where the cell is in the recording, in the recording's own pixels."""

    center_px: tuple[float, float]
    mm_per_px: float
    method: str  # the axis: "config", "file" or "auto", "+walls" when refined from them
    scale_method: str = "given"  # "given", "walls" (auto, or replacing the default), "default"
    mm_per_px_walls: float = float("nan")  # what the walls measure, and its standard error
    mm_per_px_walls_err: float = float("nan")
    center_px_err: float = float("nan")  # the walls' axis: standard error per coordinate
    # 2 x 2 map from the cell's plane to the image where the walls are ellipses (a tilted
    # camera, frames stretched by their writer), None where they are circles; mm_per_px is
    # then per px of that plane (the walls' major axis; the minor for a writer's stretch)
    stretch: tuple[tuple[float, float], tuple[float, float]] | None = None
    # the tilt the flow witnesses (granflow.piv.tilt): 1 - minor / major of the recording's
    # view, its standard error and the major axis's angle (degrees, counter-clockwise as
    # displayed); NaN where it was not measured
    flow_eps: float = float("nan")
    flow_eps_err: float = float("nan")
    flow_phase_deg: float = float("nan")
    # which witness the axis is: "walls", "flow" (granflow.piv.tilt: the surface the grains
    # turn on) or "given" (kept as given); the walls' axis (its error is center_px_err) and
    # the flow's with its error per coordinate, NaN where not measured
    center_px_from: str = "walls"
    center_px_walls: tuple[float, float] = (float("nan"), float("nan"))
    center_px_flow: tuple[float, float] = (float("nan"), float("nan"))
    center_px_flow_err: tuple[float, float] = (float("nan"), float("nan"))


def check_axis(frame_shape: tuple[int, int], centre: tuple[float, float]) -> None:
    """The axis must lie in the frame."""
    ny, nx = frame_shape
    cx, cy = centre
    if not (0 <= cx < nx and 0 <= cy < ny):
        raise InputError(f"the axis ({cx:.1f}, {cy:.1f}) px is outside the {nx} x {ny} px "
                         "frame")


def read_mask(path: str, shape: tuple[int, int]) -> np.ndarray | None:
    """piv.mask: True where the view is blocked, or None without one."""
    import cv2

    if not path:
        return None
    if not Path(path).is_file():
        raise InputError(f"piv.mask: no such file: {path}")
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"piv.mask: {path} is not an image OpenCV can read")
    if img.ndim == 3:
        img = img.max(axis=2)
    if img.shape != shape:
        raise InputError(f"piv.mask: {path} is {img.shape[1]} x {img.shape[0]} px, the frames "
                         f"{shape[1]} x {shape[0]} px")
    return img > 0


def working_scale(d_bulk: float, samples_per_grain: float, mm_per_px: float) -> int:
    """The factor the frames are reduced by before they are unwrapped: a bead then spans
    at least `samples_per_grain` working pixels."""
    return max(1, int(d_bulk / (samples_per_grain * mm_per_px)))


def wall_guard_mm(prefilter: float, mm_per_px_work: float) -> float:
    """How far from a wall (mm) a row's prefiltered samples reach its edge: the sampler
    drops the rows nearer than this."""
    return (2 * prefilter + 0.5) * mm_per_px_work


class PolarSampler:
    @classmethod
    def for_profile(cls, frame_shape: tuple[int, int], cal: Calibration, cell, piv,
                    r_first: float, hidden: np.ndarray | None) -> PolarSampler:
        """The profile's rings as [piv] sets them, from `r_first` to the outer wall."""
        return cls(frame_shape, cal, r_inner=r_first, r_outer=cell.r_outer,
                   ring_width=piv.ring_width, margin=piv.margin, d_bulk=cell.d_bulk,
                   samples_per_grain=piv.samples_per_grain, prefilter=piv.prefilter,
                   hidden=hidden, hidden_sectors=piv.mask_sectors,
                   min_visible=piv.min_visible)

    def __init__(self, frame_shape: tuple[int, int], cal: Calibration, *, r_inner: float,
                 r_outer: float, ring_width: float, margin: float, d_bulk: float,
                 samples_per_grain: float, prefilter: float = 1.0,
                 hidden: np.ndarray | None = None,
                 hidden_sectors: Sequence[Sequence[float]] = (), min_visible: float = 0.1):
        """`hidden`: a bool image of the frame's shape, True where the view is blocked;
        `hidden_sectors`: (from, to) angles in degrees, counter-clockwise as displayed from
        the +x axis, blocked at every radius."""
        import cv2

        ny, nx = frame_shape
        self.prefilter = prefilter
        size = int(round(8 * prefilter + 1)) | 1  # as cv2.GaussianBlur chooses for floats
        self.kernel = cv2.getGaussianKernel(size, prefilter, cv2.CV_32F) if prefilter else None
        self.scale = working_scale(d_bulk, samples_per_grain, cal.mm_per_px)
        self.work_shape = (ny // self.scale, nx // self.scale)
        mm_w = cal.mm_per_px * self.scale
        self.mm_per_px_work = mm_w
        cx = (cal.center_px[0] + 0.5) / self.scale - 0.5
        cy = (cal.center_px[1] + 0.5) / self.scale - 0.5
        r_lo, r_hi = r_inner + margin, r_outer - margin
        if r_hi - r_lo < ring_width:
            raise InputError(f"piv.margin = {margin:g} mm leaves no ring between the walls")
        check_axis(frame_shape, cal.center_px)
        if r_lo / cal.mm_per_px > math.hypot(nx, ny):
            raise InputError(f"at {cal.mm_per_px:g} mm/px the rings start "
                             f"{r_lo / cal.mm_per_px:.0f} px from the axis, beyond the "
                             f"{nx} x {ny} px frame; check "
                             "camera.mm_per_px and the cell's radii")
        n_rings = max(1, round((r_hi - r_lo) / ring_width))
        self.ring_edges = np.linspace(r_lo, r_hi, n_rings + 1)
        self.ring_r = 0.5 * (self.ring_edges[:-1] + self.ring_edges[1:])
        # every ring the same whole number of rows, at most 1 working px apart: a ring's rows
        # then lie symmetric about its centre. With rows spread over the gap regardless of
        # the rings (2.28 to a 1 mm ring at 0.44 mm/px) each ring's rows sat up to half a
        # row off its centre: in a steep zone a deterministic error of that offset times
        # the gradient (the camera scenes' median 0.0037 Omega rms, 0.0018 without; docs/piv.md)
        per_ring = max(1, int(math.ceil((r_hi - r_lo) / n_rings / mm_w - 1e-9)))
        n_rows = n_rings * per_ring
        row_r = r_lo + (np.arange(n_rows) + 0.5) * (r_hi - r_lo) / n_rows  # mm
        ring_of_row = np.minimum(np.searchsorted(self.ring_edges, row_r, "right") - 1,
                                 n_rings - 1)
        # Rows whose (prefiltered) samples reach a wall's edge see its static pixel pattern,
        # which pulls the correlation to zero shift. They are dropped, but a ring keeps at
        # least its row farthest from the wall; beads move rigidly, so the ring's other rows
        # see the same beads.
        guard = wall_guard_mm(prefilter, mm_w)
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
        # where a ring measures: its centre, or beside a wall, where the rows nearest the wall
        # are left out, the mean radius of the rows it keeps
        kept = np.diff(self.ring_start)
        centroid = np.add.reduceat(self.row_r, self.ring_start[:-1]) / kept
        self.ring_r = np.where(kept == per_ring, self.ring_r, centroid)
        self.n_theta = sfft.next_fast_len(int(math.ceil(2 * math.pi * r_outer / mm_w)),
                                          real=True)
        if self.n_theta % 2:
            self.n_theta = sfft.next_fast_len(self.n_theta + 1, real=True)
        theta = 2 * math.pi * np.arange(self.n_theta) / self.n_theta
        r_px = self.row_r[:, None] / mm_w
        dx, dy = r_px * np.cos(theta)[None, :], -r_px * np.sin(theta)[None, :]
        if cal.stretch is not None:
            (a, b), (c, d) = cal.stretch
            dx, dy = a * dx + b * dy, c * dx + d * dy
        map_x = (cx + dx).astype(np.float32)
        map_y = (cy + dy).astype(np.float32)
        # float maps: OpenCV 5 interpolates them exactly, and faster (1.6 against 4.1 ms for
        # a 2830^2 frame's rows) than fixed-point maps, which round positions to 1/32 px
        # (as OpenCV 4 does with either)
        self.map_x, self.map_y = map_x, map_y
        self.weight = self._visibility(map_x, map_y, hidden, hidden_sectors, theta, d_bulk)
        ring_of_kept = np.repeat(np.arange(n_rings), np.diff(self.ring_start))
        self.overlap = None  # (n_rings, n_theta): each ring's window overlap A(s) / A(0)
        if self.weight is None:
            self.visible = np.ones(n_rings)
        else:  # the share of each ring's circle in view (mean window power)
            self.visible = np.bincount(ring_of_kept, (self.weight**2).mean(axis=1),
                                       minlength=n_rings) / np.diff(self.ring_start)
            auto = sfft.irfft(np.abs(sfft.rfft(self.weight, axis=1)) ** 2, n=self.n_theta,
                              axis=1)
            sums = np.add.reduceat(auto, self.ring_start[:-1], axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):
                self.overlap = np.where(sums[:, :1] > 0, sums / sums[:, :1], 0.0)
        self.min_visible = min_visible
        self.background: np.ndarray | None = None  # rows to take away (set_background)
        # band of angular modes kept per ring: wavelengths from a third of a bead (the
        # prefilter leaves little below) to 4 beads (above: illumination, not texture)
        circumference = 2 * math.pi * self.ring_r
        self.n_modes = min(self.n_theta // 2 + 1,
                           int(2 * math.pi * r_outer / (d_bulk / 3)) + 2)
        self.mode_lo = np.maximum(1, np.ceil(circumference / (4 * d_bulk))).astype(int)
        self.mode_hi = np.minimum(self.n_modes - 1,
                                  np.floor(circumference / (d_bulk / 3))).astype(int)
        self.grain_samples = d_bulk / circumference * self.n_theta  # a bead, in samples

    def _visibility(self, map_x, map_y, hidden, hidden_sectors, theta, d_bulk):
        """Each sample's window weight (n_rows, n_theta) float32, or None if all is seen."""
        import cv2

        ny, nx = self.work_shape
        # the prefilter reaches about 3 sigma into what lies beyond the frame's edge (OpenCV
        # reflects the border), and bilinear sampling one pixel more
        edge = 3 * self.prefilter + 1
        valid = ((map_x >= edge) & (map_x <= nx - 1 - edge)
                 & (map_y >= edge) & (map_y <= ny - 1 - edge))
        if hidden is not None:
            small = self.reduced(hidden.astype(np.uint8))
            # a bead's reach around anything hidden is hidden too
            reach = max(1, int(math.ceil(0.5 * d_bulk / self.mm_per_px_work + edge)))
            blocked = cv2.dilate((small > 0).astype(np.uint8),
                                 np.ones((2 * reach + 1, 2 * reach + 1), np.uint8)) > 0
            valid &= ~cv2.remap(blocked.astype(np.uint8), map_x, map_y, cv2.INTER_NEAREST,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=1).astype(bool)
        degrees = np.degrees(theta)
        for lo, hi in hidden_sectors:
            inside = (degrees - lo) % 360 <= (hi - lo) % 360
            valid[:, inside] = False
        if valid.all():
            return None
        taper = max(2.0, TAPER_BEADS * d_bulk / self.mm_per_px_work)  # in samples at R_o
        weight = np.zeros(valid.shape, np.float32)
        n = valid.shape[1]
        for i in range(valid.shape[0]):
            bad = np.flatnonzero(~valid[i])
            if bad.size == 0:
                weight[i] = 1.0
                continue
            if bad.size == n:
                continue
            # circular distance (samples) from each sample to the nearest hidden one
            marks = np.concatenate([bad - n, bad, bad + n])
            pos = np.arange(n)
            j = np.searchsorted(marks, pos)
            dist = np.minimum(np.abs(pos - marks[j - 1]), np.abs(marks[j] - pos)) - 0.5
            weight[i] = np.sin(0.5 * np.pi * np.clip(dist / taper, 0, 1)) ** 2
        return weight

    @property
    def n_rings(self) -> int:
        return self.ring_r.size

    @property
    def n_rows(self) -> int:
        return self.row_r.size

    def reduced(self, frame: np.ndarray) -> np.ndarray:
        """The frame at the working scale, float32 (any grey dtype in)."""
        if self.scale == 1:
            return frame.astype(np.float32, copy=False)
        out = np.empty(self.work_shape, np.float32)
        _kernels.block_mean(frame, self.scale, out)
        return out

    def working(self, frame: np.ndarray) -> np.ndarray:
        """The frame reduced to the working scale and prefiltered, float32: what `remap`
        samples; samplers of one calibration, scale and prefilter can share it."""
        import cv2

        if self.scale > 1:
            frame = self.reduced(frame)
        if self.kernel is not None:  # reads 8- or 16-bit frames directly, writes float32
            return cv2.sepFilter2D(frame, cv2.CV_32F, self.kernel, self.kernel)
        return frame.astype(np.float32, copy=False)

    def remap(self, working: np.ndarray) -> np.ndarray:
        """(n_rows, n_theta) float32 samples of a working frame (`working`)."""
        import cv2

        return cv2.remap(working, self.map_x, self.map_y, cv2.INTER_LINEAR)

    def unwrap(self, frame: np.ndarray) -> np.ndarray:
        """(n_rows, n_theta) float32 samples of one frame (any grey dtype)."""
        return self.remap(self.working(frame))

    def spectrum(self, frame: np.ndarray, workers: int) -> np.ndarray:
        """The angular spectrum of every row, modes 0..n_modes-1, complex64: of the row's
        departures from its visible mean, windowed where part of it is hidden, less the
        background where one is set; mode 0 carries the row's mean intensity (times
        n_theta) in every case."""
        return self.rows_spectrum(self.unwrap(frame), workers, self.background)

    def working_spectrum(self, working: np.ndarray, workers: int) -> np.ndarray:
        """`spectrum` of a frame already reduced and prefiltered (`working`)."""
        return self.rows_spectrum(self.remap(working), workers, self.background)

    def rows_spectrum(self, rows: np.ndarray, workers: int,
                      background: np.ndarray | None = None) -> np.ndarray:
        if self.weight is None and background is None:
            spec = sfft.rfft(rows, axis=1, workers=workers)
            return np.ascontiguousarray(spec[:, : self.n_modes], dtype=np.complex64)
        w = self.weight if self.weight is not None else np.ones_like(rows)
        total = w.sum(axis=1)
        mean = np.divide((rows * w).sum(axis=1), total, out=np.zeros(rows.shape[0], np.float32),
                         where=total > 0)
        own = mean
        if background is not None:
            rows = rows - background
            own = np.divide((rows * w).sum(axis=1), total,
                            out=np.zeros(rows.shape[0], np.float32), where=total > 0)
        spec = sfft.rfft((rows - own[:, None]) * w, axis=1, workers=workers)
        spec[:, 0] = mean * self.n_theta
        return np.ascontiguousarray(spec[:, : self.n_modes], dtype=np.complex64)

    def set_background(self, frames) -> None:
        """Take the per-sample median of `frames` (spread over the recording) away from
        every frame: what does not move (marks on a cover glass, and grains at rest)."""
        self.background = np.median(np.stack([self.unwrap(f) for f in frames]), axis=0)

    def band_power(self, spec: np.ndarray) -> np.ndarray:
        """Each ring's band power of one spectrum (as the accumulator counts it)."""
        power = np.abs(spec) ** 2
        return np.array([2 * power[self.ring_start[k]:self.ring_start[k + 1],
                                   self.mode_lo[k]:self.mode_hi[k] + 1].sum()
                         for k in range(self.n_rings)])
